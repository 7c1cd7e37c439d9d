// Put on the tracked hand (a kinematic Rigidbody with trigger colliders at the fingertips, or the whole hand).
// Entering a trigger volume around an interactive object gives /dandelion/proximity (std_msgs/Bool);
// entering a solid collider gives /dandelion/contact (dandelion/Contact BEGIN/END), the surface named by the
// touched collider's tag (mapped to a texture in config/haptics.yaml). Rules: ContactTracker.
using RosSharp;
using RosSharp.RosBridgeClient;
using UnityEngine;
using Msgs = RosSharp.RosBridgeClient.MessageTypes;

namespace Dandelion.Unity
{
    [RequireComponent(typeof(Rigidbody))]
    public class ContactPublisher : MonoBehaviour
    {
        public RosConnector Connector;                     // empty: found (RosLink.Find)
        public string ProximityTopic = "/dandelion/proximity";
        public string ContactTopic = "/dandelion/contact";
        public string[] Fingers = new string[0];          // empty: all fingers
        private RosLink link;
        private string proximityId, contactId;
        private readonly ContactTracker tracker = new ContactTracker();
        private Vector3 lastPosition;
        private Vector3 velocity;                          // Unity frame, m/s

        private void Start()
        {
            link = new RosLink(this, Connector);
            lastPosition = transform.position;
            Rigidbody body = GetComponent<Rigidbody>();
            if (!body.isKinematic)
                Debug.LogWarning(name + " (ContactPublisher): the hand's Rigidbody should be kinematic (it follows tracking)");
        }

        private void FixedUpdate()
        {
            velocity = (transform.position - lastPosition) / Time.fixedDeltaTime;
            lastPosition = transform.position;
            if (link == null) return;
            if (link.Poll() == LinkChange.Up)
            {
                proximityId = link.Socket.Advertise<Msgs.Std.Bool>(ProximityTopic);
                contactId = link.Socket.Advertise<Msgs.Dandelion.Contact>(ContactTopic);
            }
        }

        private void OnTriggerEnter(Collider other) => Send(tracker.Enter(other.GetInstanceID(), other.isTrigger, other.tag));
        private void OnTriggerExit(Collider other) => Send(tracker.Exit(other.GetInstanceID()));

        private void OnDisable()
        {
            foreach (ContactChange c in tracker.Clear()) Send(c);
        }

        private void Send(ContactChange change)
        {
            if (change.Kind == ContactKind.None) return;
            if (link == null || !link.IsUp || contactId == null)
            {
                Debug.LogWarning("dandelion: not connected; " + change.Kind + " " + change.Surface + " not sent");
                return;
            }
            if (change.Kind == ContactKind.ProximityOn || change.Kind == ContactKind.ProximityOff)
            {
                link.Socket.Publish(proximityId, new Msgs.Std.Bool(change.Kind == ContactKind.ProximityOn));
                return;
            }
            Vector3 v = velocity.Unity2Ros();
            var msg = ContactMessages.Build(change, v.x, v.y, v.z, Fingers, System.DateTime.UtcNow);
            link.Socket.Publish(contactId, msg);
        }
    }
}
