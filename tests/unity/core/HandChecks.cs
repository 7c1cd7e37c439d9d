// The hands' topic names (Runtime/Core/HandTopics.cs), Contact.hand and the state label under Mono, one line per
// case: "<case>: <result>". tests/unity/test_unity_core.py compiles this with the package's Core and messages
// and compares the lines with dandelion's contract (src/dandelion/ros/contract.py).
using System;
using Dandelion.Unity;
using Msgs = RosSharp.RosBridgeClient.MessageTypes;

public static class HandChecks
{
    private static string Refused(Func<string> f)
    {
        try { return f(); }
        catch (ArgumentException) { return "refused"; }
    }

    public static int Main(string[] args)
    {
        Console.WriteLine("shared: " + HandTopics.Contact + " " + HandTopics.State + " " + HandTopics.HapticsPlayed);
        foreach (string hand in args)       // "" is passed as "-" (the default hand)
        {
            string h = hand == "-" ? "" : hand;
            Console.WriteLine("topics " + hand + ": " + HandTopics.Pose(h) + " " + HandTopics.Proximity(h));
        }
        Console.WriteLine("bad: " + Refused(() => HandTopics.Pose("le ft")) + " " + Refused(() => HandTopics.Proximity("a/b")));
        Console.WriteLine("override: " + HandTopics.Or("", "/x") + " " + HandTopics.Or("/mine", "/x"));
        var begin = new ContactChange(ContactKind.Begin, "sponge");
        var utc = new DateTime(2026, 1, 1, 0, 0, 0, DateTimeKind.Utc);
        Msgs.Dandelion.Contact left = ContactMessages.Build(begin, 0, 0, 0, new string[0], " left ", utc);
        Msgs.Dandelion.Contact old = ContactMessages.Build(begin, 0, 0, 0, new string[0], utc);
        Console.WriteLine("contact hand: [" + left.hand + "] [" + old.hand + "]");
        var s = new Msgs.Dandelion.SwarmState { state = "FOLLOW" };
        string one = StateText.Of(s);
        s.hands = new[] { new Msgs.Dandelion.HandState { name = "right", state = "FOLLOW" },
                          new Msgs.Dandelion.HandState { name = "left", state = "IDLE" } };
        Console.WriteLine("label: [" + one + "] [" + StateText.Of(s) + "]");
        return 0;
    }
}
