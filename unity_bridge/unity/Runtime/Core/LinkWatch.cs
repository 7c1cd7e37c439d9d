// When to (re-)advertise and (re-)subscribe: tells a component, from a connection state polled every frame,
// that the link has just come up (the first time or again after a drop) or has just gone down.
// Pure C#, no UnityEngine: the behaviour harness runs it under Mono.
namespace Dandelion.Unity
{
    public enum LinkChange { None, Up, Down }

    public sealed class LinkWatch
    {
        private bool up;

        /// <summary>How many times the link has come up; 0 before the first connection.</summary>
        public int Generation { get; private set; }

        public bool IsUp => up;

        /// <summary>Feed the current state; returns Up once per connection and Down once per drop.</summary>
        public LinkChange Poll(bool connectedNow)
        {
            if (connectedNow == up) return LinkChange.None;
            up = connectedNow;
            if (!up) return LinkChange.Down;
            Generation++;
            return LinkChange.Up;
        }
    }
}
