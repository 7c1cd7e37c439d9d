// dandelion/SwarmState (msg/SwarmState.msg) as a ROS# message class; keep it in step with the .msg file (ROS#'s
// "Generate Messages" makes the same). Compiled against stubs for both ROS# builds by tests/unity/test_unity_compile.py.
namespace RosSharp.RosBridgeClient.MessageTypes.Dandelion
{
    public class SwarmState : Message
    {
#if ROS2
        public const string RosMessageName = "dandelion/msg/SwarmState";
#else
        public const string RosMessageName = "dandelion/SwarmState";
#endif

        public Std.Header header { get; set; }
        public string state { get; set; }                 // IDLE TAKEOFF APPROACH FOLLOW LAND HOLD EMERGENCY
        public float state_age_s { get; set; }
        public string topology { get; set; }
        public string last_event { get; set; }
        public bool hand_valid { get; set; }
        public Geometry.Pose hand { get; set; }
        public Geometry.Vector3 hand_velocity { get; set; }
        public DroneState[] drones { get; set; }
        public float min_drone_separation_m { get; set; }
        public float min_hand_separation_m { get; set; }
        public HandState[] hands { get; set; }            // every hand's session, the default hand first

        public SwarmState()
        {
            header = new Std.Header();
            state = ""; topology = ""; last_event = "";
            hand = new Geometry.Pose(); hand_velocity = new Geometry.Vector3();
            drones = new DroneState[0];
            hands = new HandState[0];
        }
    }
}
