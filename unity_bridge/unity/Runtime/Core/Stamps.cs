// Header stamps for both ROS# builds: ROS 1 (std_msgs/Time {secs, nsecs}) and ROS 2 (-define:ROS2,
// builtin_interfaces/Time {sec, nanosec}). The bridge sends each client the form its subscription's type
// names (pkg/msg/Type: ROS 2) and reads both forms inbound.
// The stamps Unity writes are the Unity machine's clock and are not used for timing on the ROS side: the
// bridge's receive time is (docs/bridge.md "Clocks").
using System;
using RosSharp.RosBridgeClient.MessageTypes.Std;

namespace Dandelion.Unity
{
    public static class Stamps
    {
        private static readonly DateTime Epoch = new DateTime(1970, 1, 1, 0, 0, 0, DateTimeKind.Utc);

        /// <summary>Seconds since the Unix epoch of a header's stamp, either build.</summary>
        public static double ToSeconds(Header header)
        {
            if (header == null || header.stamp == null) return 0.0;
#if ROS2
            return header.stamp.sec + header.stamp.nanosec * 1e-9;
#else
            return header.stamp.secs + header.stamp.nsecs * 1e-9;
#endif
        }

        /// <summary>Sets a header's stamp to a UTC time (this machine's clock), either build.</summary>
        public static void Set(Header header, DateTime utc)
        {
            long ticks = (utc.ToUniversalTime() - Epoch).Ticks;  // 100 ns
            if (ticks < 0) ticks = 0;
            long secs = ticks / TimeSpan.TicksPerSecond;
            long nsecs = (ticks % TimeSpan.TicksPerSecond) * 100;
#if ROS2
            header.stamp = new RosSharp.RosBridgeClient.MessageTypes.BuiltinInterfaces.Time((int)secs, (uint)nsecs);
#else
            header.stamp = new Time((uint)secs, (uint)nsecs);
#endif
        }

        public static void SetNow(Header header) => Set(header, DateTime.UtcNow);
    }
}
