// Put on any GameObject: subscribes to /dandelion/state (dandelion/SwarmState) once the connection is up
// (again after a reconnect) and moves one marker per drone; shows the state name (each hand's, with two hands:
// StateText). Messages arrive on
// ROS#'s socket thread, so they are only stored there and applied in Update().
using System.Collections.Generic;
using RosSharp;
using RosSharp.RosBridgeClient;
using UnityEngine;
using Msgs = RosSharp.RosBridgeClient.MessageTypes.Dandelion;

namespace Dandelion.Unity
{
    public class SwarmStateView : MonoBehaviour
    {
        public RosConnector Connector;                     // empty: found (RosLink.Find)
        public string Topic = "/dandelion/state";
        public GameObject DronePrefab;                    // e.g. a small sphere; empty: a 10 cm sphere
        public TextMesh StateLabel;                       // optional
        private RosLink link;
        private string subscriptionId;
        private RosSocket subscribedOn;                   // ROS# throws on an id another socket made
        private Msgs.SwarmState latest;
        private readonly object gate = new object();
        private readonly Dictionary<string, GameObject> drones = new Dictionary<string, GameObject>();

        private void Start()
        {
            link = new RosLink(this, Connector);
        }

        private void Receive(Msgs.SwarmState message)
        {
            lock (gate) latest = message;
        }

        private void Update()
        {
            if (link != null && link.Poll() == LinkChange.Up)
            {
                if (subscriptionId != null && ReferenceEquals(subscribedOn, link.Socket)) link.Socket.Unsubscribe(subscriptionId);
                subscribedOn = link.Socket;
                subscriptionId = link.Socket.Subscribe<Msgs.SwarmState>(Topic, Receive);
            }
            Msgs.SwarmState s;
            lock (gate) { s = latest; latest = null; }
            if (s == null) return;
            if (StateLabel != null) StateLabel.text = StateText.Of(s);
            foreach (Msgs.DroneState d in s.drones)
            {
                if (!drones.TryGetValue(d.name, out GameObject go))
                {
                    go = DronePrefab != null ? Instantiate(DronePrefab) : GameObject.CreatePrimitive(PrimitiveType.Sphere);
                    go.name = d.name;
                    if (DronePrefab == null) go.transform.localScale = Vector3.one * 0.1f;
                    drones[d.name] = go;
                }
                var p = new Vector3((float)d.position.x, (float)d.position.y, (float)d.position.z);
                go.transform.position = p.Ros2Unity();
            }
        }
    }
}
