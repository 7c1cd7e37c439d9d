// dandelion/HandState (msg/HandState.msg) as a ROS# message class; keep it in step with the .msg file (ROS#'s
// "Generate Messages" makes the same). Compiled against stubs for both ROS# builds by tests/unity/test_unity_compile.py.
namespace RosSharp.RosBridgeClient.MessageTypes.Dandelion
{
    public class HandState : Message
    {
#if ROS2
        public const string RosMessageName = "dandelion/msg/HandState";
#else
        public const string RosMessageName = "dandelion/HandState";
#endif

        public string name { get; set; }                  // config/hands.yaml name
        public string state { get; set; }                 // IDLE TAKEOFF APPROACH FOLLOW LAND HOLD EMERGENCY
        public float state_age_s { get; set; }
        public string topology { get; set; }
        public string last_event { get; set; }
        public bool hand_valid { get; set; }
        public Geometry.Pose hand { get; set; }
        public Geometry.Vector3 hand_velocity { get; set; }
        public string[] drones { get; set; }              // Crazyswarm names of this hand's drones
        public float min_hand_separation_m { get; set; }

        public HandState()
        {
            name = ""; state = ""; topology = ""; last_event = "";
            hand = new Geometry.Pose(); hand_velocity = new Geometry.Vector3();
            drones = new string[0];
        }
    }
}
