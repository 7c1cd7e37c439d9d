// Put on the tracked hand: publishes its pose as geometry_msgs/PoseStamped at the physics rate (50-90 Hz, what
// the swarm's follower expects), once the connection is up. One per hand: Hand "" (the default hand) publishes
// on /dandelion/hand, Hand "left" on /dandelion/left/hand (HandTopics; Topic, if set, wins).
using RosSharp;
using RosSharp.RosBridgeClient;
using UnityEngine;
using Geometry = RosSharp.RosBridgeClient.MessageTypes.Geometry;
using Std = RosSharp.RosBridgeClient.MessageTypes.Std;

namespace Dandelion.Unity
{
    public class HandPosePublisher : MonoBehaviour
    {
        public RosConnector Connector;                     // empty: found (RosLink.Find)
        public string Hand = "";                           // config/hands.yaml name; "" = the default (first) hand
        public string Topic = "";                          // empty: the hand's topic (HandTopics.Pose)
        public string FrameId = "world";
        private RosLink link;
        private string publicationId;
        private Geometry.PoseStamped message;

        private void Start()
        {
            link = new RosLink(this, Connector);
            try
            {
                Topic = HandTopics.Or(Topic, HandTopics.Pose(Hand));
            }
            catch (System.ArgumentException e)
            {
                Debug.LogWarning(name + " (HandPosePublisher): " + e.Message + "; nothing is published");
                link = null;
            }
            message = new Geometry.PoseStamped { header = new Std.Header { frame_id = FrameId } };
        }

        private void FixedUpdate()
        {
            if (link == null) return;
            LinkChange change = link.Poll();
            if (change == LinkChange.Up)
                publicationId = link.Socket.Advertise<Geometry.PoseStamped>(Topic);
            if (!link.IsUp || publicationId == null) return;
            Stamps.SetNow(message.header);
            Vector3 p = transform.position.Unity2Ros();
            Quaternion q = transform.rotation.Unity2Ros();
            message.pose.position = new Geometry.Point(p.x, p.y, p.z);
            message.pose.orientation = new Geometry.Quaternion(q.x, q.y, q.z, q.w);
            link.Socket.Publish(publicationId, message);
        }
    }
}
