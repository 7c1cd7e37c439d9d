// One component's view of the scene's ROS# RosConnector: finds it, and tells the component when the
// connection is up (advertise/subscribe then) and when it is up again after a drop or a new socket
// (advertise/subscribe again). ROS#'s RosConnector connects on its own thread and sets RosSocket there, so
// Start() may meet a null socket or a socket that is not open yet; a send before it is open is dropped by
// WebSocketSharp, so nothing may be sent before Poll() has said Up.
using RosSharp.RosBridgeClient;
using UnityEngine;

namespace Dandelion.Unity
{
    public sealed class RosLink
    {
        private readonly LinkWatch watch = new LinkWatch();
        private RosSocket socketSeen;

        public RosConnector Connector { get; private set; }
        public RosSocket Socket => socketSeen;
        public bool IsUp => watch.IsUp;

        /// <summary>The connector to use: the one assigned, else one on this GameObject or a parent, else
        /// the only one in the scene. Null (with a warning naming the component) if none or several.</summary>
        public static RosConnector Find(Component owner, RosConnector assigned)
        {
            if (assigned != null) return assigned;
            RosConnector c = owner.GetComponentInParent<RosConnector>();
            if (c != null) return c;
            RosConnector[] all = Object.FindObjectsOfType<RosConnector>();
            if (all.Length == 1) return all[0];
            Debug.LogWarning(owner.name + " (" + owner.GetType().Name + "): " + (all.Length == 0
                ? "no RosConnector in the scene; add one (docs: unity_bridge/unity/README.md)"
                : all.Length + " RosConnectors in the scene; assign one to the Connector field"));
            return null;
        }

        public RosLink(Component owner, RosConnector assigned)
        {
            Connector = Find(owner, assigned);
        }

        /// <summary>Call once per frame. Up: (re-)advertise and (re-)subscribe now; Down: stop sending.</summary>
        public LinkChange Poll()
        {
            RosSocket socket = Connector != null ? Connector.RosSocket : null;
            bool open = socket != null && Connector.IsConnected != null && Connector.IsConnected.WaitOne(0);
            if (open && socketSeen != null && !ReferenceEquals(socket, socketSeen) && watch.IsUp)
                watch.Poll(false);  // a new socket: count it as a new connection
            if (open) socketSeen = socket;
            LinkChange change = watch.Poll(open);
            if (change == LinkChange.Up && watch.Generation > 1)
                Debug.Log("dandelion: connection to " + Connector.RosBridgeServerUrl + " is up again; re-advertising");
            return change;
        }
    }
}
