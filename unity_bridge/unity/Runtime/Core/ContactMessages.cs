// The dandelion/Contact message for a contact change, and the topic type names for either ROS# build.
// Pure C#, no UnityEngine: the behaviour harness runs it under Mono.
using System;
using Msgs = RosSharp.RosBridgeClient.MessageTypes;

namespace Dandelion.Unity
{
    public static class ContactMessages
    {
#if ROS2
        public const string BoolType = "std_msgs/msg/Bool";
        public const string PoseStampedType = "geometry_msgs/msg/PoseStamped";
#else
        public const string BoolType = "std_msgs/Bool";
        public const string PoseStampedType = "geometry_msgs/PoseStamped";
#endif

        /// <summary>BEGIN/END for a Begin/End change (a Begin's TimeToContactS as time_to_contact_s, refused
        /// unless finite and >= 0); velocity in the ROS world frame (m/s); empty
        /// direction (the haptics node derives it from the velocity); stamped with <paramref name="utc"/>.</summary>
        public static Msgs.Dandelion.Contact Build(ContactChange change, double vx, double vy, double vz,
                                                   string[] fingers, DateTime utc)
        {
            return Build(change, vx, vy, vz, fingers, "", utc);
        }

        /// <summary>The same for the hand <paramref name="hand"/> (Contact.hand; "" = the default hand).</summary>
        public static Msgs.Dandelion.Contact Build(ContactChange change, double vx, double vy, double vz,
                                                   string[] fingers, string hand, DateTime utc)
        {
            if (change.Kind != ContactKind.Begin && change.Kind != ContactKind.End)
                throw new ArgumentException("a contact message is for Begin or End, not " + change.Kind);
            float ttc = change.Kind == ContactKind.Begin ? change.TimeToContactS : 0f;
            if (float.IsNaN(ttc) || float.IsInfinity(ttc) || ttc < 0)
                throw new ArgumentException("time_to_contact_s must be finite and >= 0, not " + ttc);
            var msg = new Msgs.Dandelion.Contact
            {
                @event = change.Kind == ContactKind.Begin ? Msgs.Dandelion.Contact.BEGIN : Msgs.Dandelion.Contact.END,
                surface = change.Surface ?? "",
                direction = "",
                hand_velocity = new Msgs.Geometry.Vector3(vx, vy, vz),
                fingers = fingers ?? new string[0],
                hand = HandTopics.Name(hand),
                time_to_contact_s = ttc,
            };
            Stamps.Set(msg.header, utc);
            return msg;
        }
    }
}
