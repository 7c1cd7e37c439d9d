// Signature-only stand-ins for the ROS# (siemens/ros-sharp, com.siemens.ros-sharp 2.x) API the dandelion
// Unity package uses, written from ROS#'s documented public signatures so that Mono's mcs can type-check the
// package here for both builds (ROS 1 and -define:ROS2). Message classes carry the fields ROS# generates,
// and their parameterless constructors initialise as ROS#'s generated ones do (strings "", nested messages
// new, arrays empty): the behaviour harness serializes them.
using System;
using System.Threading;

namespace RosSharp.RosBridgeClient
{
    public abstract class Message { }

    public delegate void SubscriptionHandler<T>(T message) where T : Message;

    public enum RosVersion { ROS1 = 0, ROS2 = 1 }

    public class RosSocket
    {
        public enum SerializerEnum { Microsoft, Newtonsoft_JSON }
        public string Advertise<T>(string topic) where T : Message { return topic; }
        public void Publish(string id, Message message) { }
        public void Unadvertise(string id) { }
        public string Subscribe<T>(string topic, SubscriptionHandler<T> subscriptionHandler, int throttle_rate = 0,
            int queue_length = 1, int fragment_size = int.MaxValue, string compression = "none",
            bool ensureThreadSafety = false) where T : Message { return topic; }
        public void Unsubscribe(string id) { }
        public void Close(int millisecondsWait = 0) { }
    }

    public class RosConnector : UnityEngine.MonoBehaviour
    {
        public RosVersion selectedRosVersion = RosVersion.ROS2;
        public int SecondsTimeout = 10;
        public RosSocket RosSocket { get; private set; }
        public RosSocket.SerializerEnum Serializer;
        public string RosBridgeServerUrl = "ws://localhost:9090";
        public ManualResetEvent IsConnected { get; private set; }
    }
}

namespace RosSharp
{
    public static class TransformExtensions
    {
        public static UnityEngine.Vector3 Ros2Unity(this UnityEngine.Vector3 v) { return v; }
        public static UnityEngine.Vector3 Unity2Ros(this UnityEngine.Vector3 v) { return v; }
        public static UnityEngine.Quaternion Ros2Unity(this UnityEngine.Quaternion q) { return q; }
        public static UnityEngine.Quaternion Unity2Ros(this UnityEngine.Quaternion q) { return q; }
    }
}

#if ROS2
namespace RosSharp.RosBridgeClient.MessageTypes.BuiltinInterfaces
{
    public class Time : Message
    {
        public int sec { get; set; }
        public uint nanosec { get; set; }
        public Time() { }
        public Time(int sec, uint nanosec) { this.sec = sec; this.nanosec = nanosec; }
    }
}
#endif

namespace RosSharp.RosBridgeClient.MessageTypes.Std
{
#if !ROS2
    public class Time : Message
    {
        public uint secs { get; set; }
        public uint nsecs { get; set; }
        public Time() { }
        public Time(uint secs, uint nsecs) { this.secs = secs; this.nsecs = nsecs; }
    }
#endif

    public class Header : Message
    {
#if ROS2
        public BuiltinInterfaces.Time stamp { get; set; }
#else
        public uint seq { get; set; }
        public Time stamp { get; set; }
#endif
        public string frame_id { get; set; }

        public Header()
        {
#if ROS2
            stamp = new BuiltinInterfaces.Time();
#else
            stamp = new Time();
#endif
            frame_id = "";
        }
    }

    public class Bool : Message
    {
        public bool data { get; set; }
        public Bool() { }
        public Bool(bool data) { this.data = data; }
    }
}

namespace RosSharp.RosBridgeClient.MessageTypes.Geometry
{
    public class Point : Message
    {
        public double x { get; set; }
        public double y { get; set; }
        public double z { get; set; }
        public Point() { }
        public Point(double x, double y, double z) { this.x = x; this.y = y; this.z = z; }
    }

    public class Vector3 : Message
    {
        public double x { get; set; }
        public double y { get; set; }
        public double z { get; set; }
        public Vector3() { }
        public Vector3(double x, double y, double z) { this.x = x; this.y = y; this.z = z; }
    }

    public class Quaternion : Message
    {
        public double x { get; set; }
        public double y { get; set; }
        public double z { get; set; }
        public double w { get; set; }
        public Quaternion() { }
        public Quaternion(double x, double y, double z, double w) { this.x = x; this.y = y; this.z = z; this.w = w; }
    }

    public class Pose : Message
    {
        public Point position { get; set; }
        public Quaternion orientation { get; set; }
        public Pose() { position = new Point(); orientation = new Quaternion(); }
    }

    public class PoseStamped : Message
    {
        public Std.Header header { get; set; }
        public Pose pose { get; set; }
        public PoseStamped() { header = new Std.Header(); pose = new Pose(); }
    }
}
