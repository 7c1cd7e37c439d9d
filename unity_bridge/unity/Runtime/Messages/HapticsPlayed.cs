// dandelion/HapticsPlayed (msg/HapticsPlayed.msg) as a ROS# message class; keep it in step with the .msg file (ROS#'s
// "Generate Messages" makes the same). Compiled against stubs for both ROS# builds by tests/unity/test_unity_compile.py.
namespace RosSharp.RosBridgeClient.MessageTypes.Dandelion
{
    public class HapticsPlayed : Message
    {
#if ROS2
        public const string RosMessageName = "dandelion/msg/HapticsPlayed";
#else
        public const string RosMessageName = "dandelion/HapticsPlayed";
#endif

        public Std.Header header { get; set; }
        public string pattern { get; set; }               // texture + direction letters, "" if refused
        public string surface { get; set; }
        public string texture { get; set; }
        public string direction { get; set; }
        public float freq_hz { get; set; }
        public string actuator_mode { get; set; }
        public string hand { get; set; }                  // the hand whose drones played it (hands.yaml name)
        public string[] fingers { get; set; }
        public string[] drones { get; set; }
        public double[] planned_onset_s { get; set; }     // s after header.stamp
        public double[] sent_onset_s { get; set; }

        public HapticsPlayed()
        {
            header = new Std.Header();
            pattern = ""; surface = ""; texture = ""; direction = ""; actuator_mode = ""; hand = "";
            fingers = new string[0]; drones = new string[0];
            planned_onset_s = new double[0]; sent_onset_s = new double[0];
        }
    }
}
