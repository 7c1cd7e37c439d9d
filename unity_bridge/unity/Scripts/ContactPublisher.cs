// Put on the hand's collider. Trigger volumes around interactive objects give /dandelion/proximity
// (std_msgs/Bool); touching a collider gives /dandelion/contact (dandelion/Contact, BEGIN/END) with the
// surface taken from the touched object's tag (mapped to a texture in config/haptics.yaml).
// Predictions: while the hand is inside a proximity trigger and moving toward its collider, a cast of the hand's
// collider along its velocity gives the time to contact; once it drops below PredictAheadS a BEGIN with
// time_to_contact_s > 0 goes out (once per approach), so the haptics node can start the motors early enough for
// the felt onset to land on the seen contact. The real collision then sends the BEGIN with 0, which corrects it;
// leaving the trigger without touching sends END (cancel).
using UnityEngine;

namespace RosSharp.RosBridgeClient.Dandelion
{
    [RequireComponent(typeof(Rigidbody))]
    public class ContactPublisher : MonoBehaviour
    {
        public RosConnector Connector;
        public string ProximityTopic = "/dandelion/proximity";
        public string ContactTopic = "/dandelion/contact";
        public string[] Fingers = new string[0];          // empty: all fingers
        public float PredictAheadS = 0.15f;                // predict when the contact is this close in time; 0: never
        public float MinApproachSpeed = 0.05f;             // m/s toward the collider, below which nothing is predicted
        private string proximityId, contactId;
        private Collider nearCollider;                     // the object whose proximity trigger the hand is in
        private bool predicted, touching;
        private Vector3 lastPosition;
        private Vector3 velocity;                          // Unity frame, m/s

        private void Start()
        {
            if (Connector == null) Connector = GetComponentInParent<RosConnector>();
            proximityId = Connector.RosSocket.Advertise<MessageTypes.Std.Bool>(ProximityTopic);
            contactId = Connector.RosSocket.Advertise<MessageTypes.Dandelion.Contact>(ContactTopic);
            lastPosition = transform.position;
        }

        private void FixedUpdate()
        {
            velocity = (transform.position - lastPosition) / Time.fixedDeltaTime;
            lastPosition = transform.position;
            if (PredictAheadS <= 0 || nearCollider == null || predicted || touching) return;
            float speed = velocity.magnitude;
            if (speed < MinApproachSpeed) return;
            // Sweep the hand's own rigidbody along its velocity: the first hit on the near object is the contact.
            RaycastHit hit;
            var body = GetComponent<Rigidbody>();
            if (body.SweepTest(velocity / speed, out hit, speed * PredictAheadS) && hit.collider == nearCollider)
            {
                predicted = true;
                Contact(MessageTypes.Dandelion.Contact.BEGIN, nearCollider.gameObject.tag, hit.distance / speed);
            }
        }

        private void OnTriggerEnter(Collider other)
        {
            Proximity(true);
            // The proximity trigger is a child of the touchable object; the object's own collider is the surface.
            nearCollider = other.transform.parent != null ? other.transform.parent.GetComponent<Collider>() : null;
            predicted = false;
        }

        private void OnTriggerExit(Collider other)
        {
            Proximity(false);
            if (predicted && !touching && nearCollider != null)
                Contact(MessageTypes.Dandelion.Contact.END, nearCollider.gameObject.tag);   // never touched: cancel
            nearCollider = null;
            predicted = false;
        }

        private void OnCollisionEnter(Collision c)
        {
            touching = true;
            Contact(MessageTypes.Dandelion.Contact.BEGIN, c.gameObject.tag);
        }

        private void OnCollisionExit(Collision c)
        {
            touching = false;
            predicted = false;
            Contact(MessageTypes.Dandelion.Contact.END, c.gameObject.tag);
        }

        private void Proximity(bool near)
        {
            Connector.RosSocket.Publish(proximityId, new MessageTypes.Std.Bool(near));
        }

        private void Contact(byte ev, string surface, float timeToContactS = 0f)
        {
            Vector3 v = velocity.Unity2Ros();
            var msg = new MessageTypes.Dandelion.Contact
            {
                @event = ev,
                surface = surface,
                direction = "",                            // the haptics node derives it from hand_velocity
                hand_velocity = new MessageTypes.Geometry.Vector3(v.x, v.y, v.z),
                fingers = Fingers,
                time_to_contact_s = timeToContactS,
            };
            msg.header.Update();
            Connector.RosSocket.Publish(contactId, msg);
        }
    }
}
