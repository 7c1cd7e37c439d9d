// dandelion/Contact (msg/Contact.msg) as a ROS# message class; keep it in step with the .msg file (ROS#'s
// "Generate Messages" makes the same). Compiled against stubs for both ROS# builds by tests/unity/test_unity_compile.py.
namespace RosSharp.RosBridgeClient.MessageTypes.Dandelion
{
    public class Contact : Message
    {
#if ROS2
        public const string RosMessageName = "dandelion/msg/Contact";
#else
        public const string RosMessageName = "dandelion/Contact";
#endif

        public const byte BEGIN = 0;
        public const byte END = 1;

        public Std.Header header { get; set; }
        public byte @event { get; set; }                  // BEGIN or END
        public string surface { get; set; }               // surface name, mapped in config/haptics.yaml
        public string direction { get; set; }             // forward | backward | right | left | "" (from velocity)
        public Geometry.Vector3 hand_velocity { get; set; } // m/s, world (ROS) frame; used when direction is ""
        public string[] fingers { get; set; }             // empty = all fingers
        public string hand { get; set; }                  // config/hands.yaml name; "" = the default (first) hand
        public float time_to_contact_s { get; set; }      // BEGIN: > 0 predicts the contact this many s ahead; 0 = now

        public Contact()
        {
            header = new Std.Header();
            surface = "";
            direction = "";
            hand_velocity = new Geometry.Vector3();
            fingers = new string[0];
            hand = "";
        }
    }
}
