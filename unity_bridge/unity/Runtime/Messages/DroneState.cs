// dandelion/DroneState (msg/DroneState.msg) as a ROS# message class; keep it in step with the .msg file (ROS#'s
// "Generate Messages" makes the same). Compiled against stubs for both ROS# builds by tests/unity/test_unity_compile.py.
namespace RosSharp.RosBridgeClient.MessageTypes.Dandelion
{
    public class DroneState : Message
    {
#if ROS2
        public const string RosMessageName = "dandelion/msg/DroneState";
#else
        public const string RosMessageName = "dandelion/DroneState";
#endif

        public const byte BATTERY_OK = 0;
        public const byte BATTERY_LOW = 1;
        public const byte BATTERY_CRITICAL = 2;

        public string name { get; set; }                  // Crazyswarm name, cf<id>
        public byte id { get; set; }
        public string finger { get; set; }
        public string hand { get; set; }                  // the hand it serves (config/hands.yaml name)
        public Geometry.Point position { get; set; }      // m, world (ROS) frame
        public Geometry.Vector3 velocity { get; set; }    // m/s
        public Geometry.Point setpoint { get; set; }
        public Geometry.Vector3 setpoint_velocity { get; set; }
        public Geometry.Vector3 error { get; set; }
        public bool link_up { get; set; }
        public float last_packet_age_s { get; set; }
        public float mocap_age_s { get; set; }
        public float battery_v { get; set; }
        public byte battery_state { get; set; }
        public string health { get; set; }
        public bool vibrating { get; set; }
        public float vibration_freq_hz { get; set; }

        public DroneState()
        {
            name = ""; finger = ""; hand = ""; health = "";
            position = new Geometry.Point(); velocity = new Geometry.Vector3();
            setpoint = new Geometry.Point(); setpoint_velocity = new Geometry.Vector3();
            error = new Geometry.Vector3();
        }
    }
}
