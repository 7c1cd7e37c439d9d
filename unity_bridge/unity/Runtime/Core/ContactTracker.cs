// The contact rules for a kinematic tracked hand, from trigger events only (Unity sends no collision events
// between a kinematic Rigidbody and static colliders under default contact-pair settings; triggers fire).
// - A trigger collider entered (another trigger) is a proximity volume: near while inside at least one.
// - A solid collider entered is a touched surface, named by that collider's own tag ("" if Untagged):
//   BEGIN when the first collider of that surface is entered, END when the last one is left.
// - The same collider entering twice, or leaving without having entered, changes nothing.
// Pure C#, no UnityEngine: the behaviour harness runs it under Mono.
using System.Collections.Generic;

namespace Dandelion.Unity
{
    public enum ContactKind { None, ProximityOn, ProximityOff, Begin, End }

    public struct ContactChange
    {
        public ContactKind Kind;
        public string Surface;  // for Begin/End
        public float TimeToContactS;  // Begin: > 0 = predicted this many s ahead (ContactPredictor); 0 = now

        public ContactChange(ContactKind kind, string surface, float timeToContactS = 0f)
        {
            Kind = kind;
            Surface = surface;
            TimeToContactS = timeToContactS;
        }
    }

    public sealed class ContactTracker
    {
        public const string UntaggedTag = "Untagged";

        private readonly HashSet<int> proximity = new HashSet<int>();
        private readonly Dictionary<int, string> touching = new Dictionary<int, string>();
        private readonly Dictionary<string, int> perSurface = new Dictionary<string, int>();

        public bool Near => proximity.Count > 0;
        public bool Touches(string surface) => perSurface.ContainsKey(surface ?? "");

        public static string SurfaceName(string tag) => string.IsNullOrEmpty(tag) || tag == UntaggedTag ? "" : tag;

        public ContactChange Enter(int colliderId, bool isTrigger, string tag)
        {
            if (isTrigger)
            {
                bool wasNear = Near;
                if (!proximity.Add(colliderId) || wasNear) return default(ContactChange);
                return new ContactChange(ContactKind.ProximityOn, "");
            }
            if (touching.ContainsKey(colliderId)) return default(ContactChange);
            string surface = SurfaceName(tag);
            touching[colliderId] = surface;
            perSurface.TryGetValue(surface, out int n);
            perSurface[surface] = n + 1;
            return n == 0 ? new ContactChange(ContactKind.Begin, surface) : default(ContactChange);
        }

        public ContactChange Exit(int colliderId)
        {
            if (proximity.Remove(colliderId))
                return Near ? default(ContactChange) : new ContactChange(ContactKind.ProximityOff, "");
            if (!touching.TryGetValue(colliderId, out string surface)) return default(ContactChange);
            touching.Remove(colliderId);
            int n = perSurface[surface] - 1;
            if (n > 0)
            {
                perSurface[surface] = n;
                return default(ContactChange);
            }
            perSurface.Remove(surface);
            return new ContactChange(ContactKind.End, surface);
        }

        /// <summary>Ends everything (the hand was disabled: Unity sends no exit events then).</summary>
        public List<ContactChange> Clear()
        {
            var changes = new List<ContactChange>();
            foreach (string surface in perSurface.Keys) changes.Add(new ContactChange(ContactKind.End, surface));
            if (Near) changes.Add(new ContactChange(ContactKind.ProximityOff, ""));
            proximity.Clear();
            touching.Clear();
            perSurface.Clear();
            return changes;
        }
    }
}
