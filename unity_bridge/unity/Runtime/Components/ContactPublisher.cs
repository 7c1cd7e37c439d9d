// Put on the tracked hand (a kinematic Rigidbody with trigger colliders at the fingertips, or the whole hand).
// Entering a trigger volume around an interactive object gives the hand's proximity topic (std_msgs/Bool);
// entering a solid collider gives /dandelion/contact (dandelion/Contact BEGIN/END), the surface named by the
// touched collider's tag (mapped to a texture in config/haptics.yaml). Rules: ContactTracker.
// One per hand: Hand "" (the default hand) uses /dandelion/proximity and sends Contact.hand ""; Hand "left" uses
// /dandelion/left/proximity and sends Contact.hand "left" (HandTopics; ProximityTopic, if set, wins).
// Predictions (rules: ContactPredictor): inside an object's proximity volume (a trigger that is a child of the
// object's collider), a sweep of the hand's Rigidbody along its velocity that hits that collider sooner than
// PredictAheadS sends one BEGIN with time_to_contact_s > 0 per approach; the touch then sends the BEGIN with 0,
// and leaving the volume untouched sends END (cancel).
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
        public string Hand = "";                           // config/hands.yaml name; "" = the default (first) hand
        public string ProximityTopic = "";                 // empty: the hand's topic (HandTopics.Proximity)
        public string ContactTopic = HandTopics.Contact;   // shared by all hands
        public string[] Fingers = new string[0];          // empty: all fingers
        public float PredictAheadS = 0.15f;                // predict a contact this close in time (s); 0: never
        public float MinApproachSpeed = 0.05f;             // m/s along the velocity, below which nothing is predicted
        private RosLink link;
        private Rigidbody body;
        private string proximityId, contactId;
        private readonly ContactTracker tracker = new ContactTracker();
        private readonly ContactPredictor predictor = new ContactPredictor();
        private Vector3 lastPosition;
        private Vector3 velocity;                          // Unity frame, m/s

        private void Start()
        {
            link = new RosLink(this, Connector);
            try
            {
                Hand = HandTopics.Name(Hand);
                ProximityTopic = HandTopics.Or(ProximityTopic, HandTopics.Proximity(Hand));
            }
            catch (System.ArgumentException e)
            {
                Debug.LogWarning(name + " (ContactPublisher): " + e.Message + "; nothing is sent");
                link = null;
            }
            lastPosition = transform.position;
            body = GetComponent<Rigidbody>();
            if (!body.isKinematic)
                Debug.LogWarning(name + " (ContactPublisher): the hand's Rigidbody should be kinematic (it follows tracking)");
            if (float.IsNaN(PredictAheadS) || PredictAheadS < 0)
            {
                Debug.LogWarning(name + " (ContactPublisher): PredictAheadS " + PredictAheadS + " must be >= 0; predictions off");
                PredictAheadS = 0;
            }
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
            Predict();
        }

        private void Predict()
        {
            predictor.PredictAheadS = PredictAheadS;
            predictor.MinApproachSpeed = MinApproachSpeed;
            float speed = velocity.magnitude;
            if (!predictor.WantsSweep(speed)) return;
            int hitId = ContactPredictor.NoTarget;
            float distance = 0;
            // The hand's own colliders swept along its velocity; proximity volumes (triggers) are not surfaces.
            if (body.SweepTest(velocity / speed, out RaycastHit hit, predictor.SweepDistanceM(speed),
                               QueryTriggerInteraction.Ignore) && hit.collider != null)
            {
                hitId = hit.collider.GetInstanceID();
                distance = hit.distance;
            }
            Send(predictor.Swept(speed, hitId, distance));
        }

        private void OnTriggerEnter(Collider other)
        {
            ContactChange c = tracker.Enter(other.GetInstanceID(), other.isTrigger, other.tag);
            predictor.Observe(c);
            Send(c);
            if (!other.isTrigger) return;
            // The proximity volume is a child of the touchable object; the object's own collider is the surface.
            Collider target = other.transform.parent != null ? other.transform.parent.GetComponent<Collider>() : null;
            Send(target != null ? predictor.Near(other.GetInstanceID(), target.GetInstanceID(), target.tag)
                                : predictor.Near(other.GetInstanceID(), ContactPredictor.NoTarget, ""));
        }

        private void OnTriggerExit(Collider other)
        {
            ContactChange c = tracker.Exit(other.GetInstanceID());
            predictor.Observe(c);
            Send(c);
            Send(predictor.Far(other.GetInstanceID()));
        }

        private void OnDisable()
        {
            foreach (ContactChange c in tracker.Clear()) Send(c);
            Send(predictor.Clear());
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
            var msg = ContactMessages.Build(change, v.x, v.y, v.z, Fingers, Hand, System.DateTime.UtcNow);
            link.Socket.Publish(contactId, msg);
        }
    }
}
