// Behaviour harness: the Unity package's non-Unity logic (LinkWatch, ContactTracker, ContactPredictor,
// ContactMessages, Stamps, the message classes) run under Mono against a live bridge, with Mono's System.Net.WebSockets
// client and Newtonsoft.Json (one of ROS#'s two serializers), framing as ROS# does (ASCII JSON in binary
// messages of 1024-byte frames). It prints one line per observation; the test reads them.
//   mono Harness.exe <ws url> <seconds to watch /dandelion/state>
using System;
using System.IO;
using System.Net.WebSockets;
using System.Text;
using System.Threading;
using Dandelion.Unity;
using Newtonsoft.Json;
using Newtonsoft.Json.Linq;
using Msgs = RosSharp.RosBridgeClient.MessageTypes;

public static class Harness
{
    private static ClientWebSocket ws;
    private static readonly object sendGate = new object();

    private static void Send(object frame)
    {
        byte[] data = Encoding.ASCII.GetBytes(JsonConvert.SerializeObject(frame));
        lock (sendGate)
        {
            for (int off = 0; off < data.Length; off += 1024)
            {
                int n = Math.Min(1024, data.Length - off);
                ws.SendAsync(new ArraySegment<byte>(data, off, n), WebSocketMessageType.Binary,
                             off + n == data.Length, CancellationToken.None).Wait();
            }
        }
    }

    private static string Receive(int timeoutMs)
    {
        var buffer = new byte[4096];
        var text = new MemoryStream();
        var cts = new CancellationTokenSource(timeoutMs);
        WebSocketReceiveResult r;
        do
        {
            r = ws.ReceiveAsync(new ArraySegment<byte>(buffer), cts.Token).Result;
            text.Write(buffer, 0, r.Count);
        } while (!r.EndOfMessage);
        return Encoding.UTF8.GetString(text.ToArray());
    }

    private static void Publish(string topic, object msg)
    {
        Send(new { op = "publish", id = (string)null, topic = topic, msg = msg });
    }

    // One contact change to the live bridge, as ContactPublisher.Send does, told to the predictor as the
    // component does; printed as PREDICT <kind> <surface> <time_to_contact_s>.
    private static void Step(ContactChange c, ContactPredictor predictor)
    {
        predictor.Observe(c);
        Console.WriteLine(string.Format(System.Globalization.CultureInfo.InvariantCulture,
            "PREDICT {0} {1} {2:F3}", c.Kind, c.Surface, c.TimeToContactS));
        if (c.Kind == ContactKind.ProximityOn || c.Kind == ContactKind.ProximityOff)
            Publish("/dandelion/proximity", new Msgs.Std.Bool(c.Kind == ContactKind.ProximityOn));
        else if (c.Kind == ContactKind.Begin || c.Kind == ContactKind.End)
            Publish("/dandelion/contact", ContactMessages.Build(c, 0.3, 0.0, 0.0, new string[0], DateTime.UtcNow));
        if (c.Kind != ContactKind.None) Thread.Sleep(300);  // a hand's pace, not a test threshold
    }

    public static int Main(string[] args)
    {
        string url = args[0];
        double watchS = double.Parse(args[1], System.Globalization.CultureInfo.InvariantCulture);
        var watch = new LinkWatch();
        ws = new ClientWebSocket();
        var connecting = ws.ConnectAsync(new Uri(url), CancellationToken.None);
        int pollsBefore = 0;
        while (watch.Poll(ws.State == WebSocketState.Open) != LinkChange.Up)
        {
            if (connecting.IsFaulted) { Console.WriteLine("LINK failed " + connecting.Exception.InnerException.Message); return 2; }
            pollsBefore++;
            Thread.Sleep(5);
        }
        Console.WriteLine("LINK up generation=" + watch.Generation + " polls_before=" + pollsBefore);

        // Once up: subscribe and advertise, as the components do.
        Send(new { op = "subscribe", id = (string)null, topic = "/dandelion/state",
                   type = Msgs.Dandelion.SwarmState.RosMessageName, throttle_rate = 0, queue_length = 1,
                   fragment_size = int.MaxValue, compression = "none" });
        Send(new { op = "advertise", id = (string)null, topic = "/dandelion/proximity", type = ContactMessages.BoolType });
        Send(new { op = "advertise", id = (string)null, topic = "/dandelion/contact", type = Msgs.Dandelion.Contact.RosMessageName });

        // A hand entering a proximity volume, then two colliders of one surface, leaving them.
        var tracker = new ContactTracker();
        var steps = new[] {
            tracker.Enter(1, true, ""), tracker.Enter(2, false, "sponge"), tracker.Enter(3, false, "sponge"),
            tracker.Exit(2), tracker.Exit(3), tracker.Exit(1), tracker.Exit(9) };
        foreach (ContactChange c in steps)
        {
            Console.WriteLine("TRACK " + c.Kind + " " + c.Surface);
            if (c.Kind == ContactKind.ProximityOn || c.Kind == ContactKind.ProximityOff)
                Publish("/dandelion/proximity", new Msgs.Std.Bool(c.Kind == ContactKind.ProximityOn));
            else if (c.Kind == ContactKind.Begin || c.Kind == ContactKind.End)
                Publish("/dandelion/contact", ContactMessages.Build(c, 0.3, 0.0, 0.0, new string[0], DateTime.UtcNow));
            if (c.Kind != ContactKind.None) Thread.Sleep(300);  // a hand's pace, not a test threshold
        }

        // The connection drops and comes back (a new socket): the watch says Down, then Up with generation 2,
        // and the topics are advertised again before anything is sent on them.
        ws.CloseAsync(WebSocketCloseStatus.NormalClosure, "", CancellationToken.None).Wait(2000);
        Console.WriteLine("LINK " + watch.Poll(ws.State == WebSocketState.Open));
        ws = new ClientWebSocket();
        connecting = ws.ConnectAsync(new Uri(url), CancellationToken.None);
        while (watch.Poll(ws.State == WebSocketState.Open) != LinkChange.Up)
        {
            if (connecting.IsFaulted) { Console.WriteLine("LINK failed " + connecting.Exception.InnerException.Message); return 2; }
            Thread.Sleep(5);
        }
        Console.WriteLine("LINK up generation=" + watch.Generation);
        Send(new { op = "subscribe", id = (string)null, topic = "/dandelion/state",
                   type = Msgs.Dandelion.SwarmState.RosMessageName, throttle_rate = 0, queue_length = 1,
                   fragment_size = int.MaxValue, compression = "none" });
        Send(new { op = "advertise", id = (string)null, topic = "/dandelion/proximity", type = ContactMessages.BoolType });
        Send(new { op = "advertise", id = (string)null, topic = "/dandelion/contact", type = Msgs.Dandelion.Contact.RosMessageName });
        foreach (ContactChange c in new[] { tracker.Enter(4, false, "wood"), tracker.Exit(4) })
        {
            Console.WriteLine("TRACK " + c.Kind + " " + c.Surface);
            Publish("/dandelion/contact", ContactMessages.Build(c, 0.3, 0.0, 0.0, new string[0], DateTime.UtcNow));
            Thread.Sleep(300);
        }

        // Predicted contacts, as ContactPublisher drives ContactPredictor (a sweep result stands in for
        // Rigidbody.SweepTest): volume 5 around the sponge's collider 6, the hand at 0.4 m/s.
        // Approach 1: predicted 0.75 s ahead (0.3 m), once; the touch comes, then leaves: no cancel.
        // Approach 2: predicted 2.5 s ahead (1.0 m), the hand turns away and leaves the volume: END = cancel.
        var predictor = new ContactPredictor(3.0f, 0.05f);
        foreach (double distanceM in new[] { 0.3, 1.0 })
        {
            Step(tracker.Enter(5, true, ""), predictor);
            Step(predictor.Near(5, 6, "sponge"), predictor);
            Step(predictor.Swept(0.4f, 6, (float)distanceM), predictor);
            Step(predictor.Swept(0.4f, 6, (float)distanceM * 0.5f), predictor);  // once per approach: None
            if (distanceM < 0.5)
            {
                Step(tracker.Enter(6, false, "sponge"), predictor);
                Step(tracker.Exit(6), predictor);
            }
            Step(tracker.Exit(5), predictor);
            Step(predictor.Far(5), predictor);
        }

        // Watch /dandelion/state: each frame deserialized into the package's class as ROS# would.
        DateTime until = DateTime.UtcNow.AddSeconds(watchS);
        int states = 0, failures = 0;
        while (DateTime.UtcNow < until)
        {
            string text;
            try { text = Receive(1000); }
            catch (AggregateException) { continue; }  // nothing within a second
            JObject frame = JObject.Parse(text);
            if ((string)frame["op"] == "status") Console.WriteLine("STATUS " + (string)frame["level"] + " " + (string)frame["msg"]);
            if ((string)frame["op"] != "publish" || (string)frame["topic"] != "/dandelion/state") continue;
            try
            {
                var s = frame["msg"].ToObject<Msgs.Dandelion.SwarmState>();
                states++;
                if (states <= 3 || states % 50 == 0)
                {
                    Console.WriteLine(string.Format(System.Globalization.CultureInfo.InvariantCulture,
                        "STATE n={0} state={1} stamp_s={2:F3} drones={3} hand_valid={4} min_hand_m={5} battery_v={6} packet_age_s={7}",
                        states, s.state, Stamps.ToSeconds(s.header), s.drones.Length, s.hand_valid,
                        s.min_hand_separation_m, s.drones.Length > 0 ? s.drones[0].battery_v : 0f,
                        s.drones.Length > 0 ? s.drones[0].last_packet_age_s : 0f));
                }
            }
            catch (JsonException e)
            {
                failures++;
                if (failures <= 3) Console.WriteLine("DESERIALIZE failed " + e.GetType().Name + ": " + e.Message.Split('\n')[0]);
            }
        }
        Console.WriteLine("DONE states=" + states + " failures=" + failures);
        ws.CloseAsync(WebSocketCloseStatus.NormalClosure, "", CancellationToken.None).Wait(2000);
        return 0;
    }
}
