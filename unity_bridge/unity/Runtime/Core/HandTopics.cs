// The ROS topics of one hand, as dandelion's contract names them (src/dandelion/ros/contract.py hand_topics):
// the default hand (config/hands.yaml's first; Hand "" here) keeps the one-hand names, any other hand <name>
// has /dandelion/<name>/hand and /dandelion/<name>/proximity. Contacts of every hand share /dandelion/contact,
// their Contact.hand naming the hand. Pure C#, no UnityEngine: tests/unity runs it under Mono against contract.py.
using System;

namespace Dandelion.Unity
{
    public static class HandTopics
    {
        public const string Namespace = "/dandelion";
        public const string DefaultPose = Namespace + "/hand";
        public const string DefaultProximity = Namespace + "/proximity";
        public const string Contact = Namespace + "/contact";
        public const string State = Namespace + "/state";
        public const string HapticsPlayed = Namespace + "/haptics/played";

        /// <summary>The hand's name as Contact.hand carries it: "" for the default hand, else the trimmed name;
        /// a name that is not one ROS name segment (a '/' or a blank inside) is refused.</summary>
        public static string Name(string hand)
        {
            string h = (hand ?? "").Trim();
            if (h.IndexOf('/') >= 0 || h.IndexOf(' ') >= 0)
                throw new ArgumentException("a hand name is one ROS name segment (no '/' or blanks), not '" + hand + "'");
            return h;
        }

        /// <summary>Unity's hand pose topic (geometry_msgs/PoseStamped) of the hand ("" = the default hand).</summary>
        public static string Pose(string hand)
        {
            string h = Name(hand);
            return h.Length == 0 ? DefaultPose : Namespace + "/" + h + "/hand";
        }

        /// <summary>The hand's "near an object" topic (std_msgs/Bool) ("" = the default hand).</summary>
        public static string Proximity(string hand)
        {
            string h = Name(hand);
            return h.Length == 0 ? DefaultProximity : Namespace + "/" + h + "/proximity";
        }

        /// <summary>The topic a component uses: its own setting if not empty, else the hand's by the contract.</summary>
        public static string Or(string configured, string derived)
        {
            return string.IsNullOrEmpty(configured) ? derived : configured;
        }
    }
}
