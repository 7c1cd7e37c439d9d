// The swarm state as one line of text for a label: the state name with one hand ("FOLLOW"), each hand's state
// with several ("right FOLLOW  left IDLE", from SwarmState.hands, default hand first). Pure C#: tested under Mono.
using System.Text;
using Msgs = RosSharp.RosBridgeClient.MessageTypes.Dandelion;

namespace Dandelion.Unity
{
    public static class StateText
    {
        public static string Of(Msgs.SwarmState s)
        {
            if (s == null) return "";
            if (s.hands == null || s.hands.Length <= 1) return s.state ?? "";
            var b = new StringBuilder();
            foreach (Msgs.HandState h in s.hands)
            {
                if (h == null) continue;
                if (b.Length > 0) b.Append("  ");
                b.Append(h.name).Append(' ').Append(h.state);
            }
            return b.ToString();
        }
    }
}
