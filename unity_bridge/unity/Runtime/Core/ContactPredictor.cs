// Predicted contacts: when to send a BEGIN ahead of the touch (Contact.time_to_contact_s > 0), so the haptics
// node can start the motors early enough for the felt onset to land on the seen contact.
// - The hand is near an object while inside that object's proximity volume (a trigger whose parent carries the
//   object's own collider, the target). Entering a volume starts an approach.
// - Each physics step the component asks WantsSweep(speed): only near a target, not predicted yet in this
//   approach, not touching the target's surface, PredictAheadS > 0 and speed >= MinApproachSpeed (m/s).
//   It then sweeps the hand along its velocity over SweepDistanceM(speed) and reports the first hit (Swept).
// - A hit on the target at distance d > 0 with d / speed < PredictAheadS gives one BEGIN with
//   time_to_contact_s = d / speed: one per approach.
// - The real contact is the tracker's BEGIN (time 0), which corrects the prediction; Observe it here.
// - Leaving the volume (or entering another one) after a prediction without having touched gives END: cancel.
// Pure C#, no UnityEngine: the behaviour harness runs it under Mono.
using System.Collections.Generic;

namespace Dandelion.Unity
{
    public sealed class ContactPredictor
    {
        public const int NoTarget = 0;

        public float PredictAheadS;     // predict when the contact is this close in time; 0: never
        public float MinApproachSpeed;  // m/s along the velocity, below which nothing is predicted

        private int volume, target = NoTarget;
        private string surface = "";
        private bool predicted, touchedSincePrediction;
        private readonly HashSet<string> touching = new HashSet<string>();

        public ContactPredictor(float predictAheadS = 0.15f, float minApproachSpeed = 0.05f)
        {
            PredictAheadS = predictAheadS;
            MinApproachSpeed = minApproachSpeed;
        }

        public bool Predicted => predicted;
        public int Target => target;

        private static bool Finite(float x) => !float.IsNaN(x) && !float.IsInfinity(x);

        /// <summary>The hand entered proximity volume <paramref name="volumeId"/> of the object whose collider is
        /// <paramref name="targetId"/> (NoTarget: the volume has no touchable parent; nothing is predicted there),
        /// tagged <paramref name="tag"/>. A pending prediction for another target is cancelled.</summary>
        public ContactChange Near(int volumeId, int targetId, string tag)
        {
            ContactChange cancel = Cancel();
            volume = volumeId;
            target = targetId;
            surface = ContactTracker.SurfaceName(tag);
            return cancel;
        }

        /// <summary>The hand left proximity volume <paramref name="volumeId"/>: END if a prediction was never
        /// followed by the touch.</summary>
        public ContactChange Far(int volumeId)
        {
            if (volumeId != volume || target == NoTarget) return default(ContactChange);
            ContactChange cancel = Cancel();
            target = NoTarget;
            surface = "";
            return cancel;
        }

        /// <summary>Forgets everything (the hand was disabled): END if a prediction is pending.</summary>
        public ContactChange Clear()
        {
            ContactChange cancel = Cancel();
            target = NoTarget;
            surface = "";
            touching.Clear();
            return cancel;
        }

        private ContactChange Cancel()
        {
            bool pending = predicted && !touchedSincePrediction && target != NoTarget;
            predicted = false;
            touchedSincePrediction = false;
            return pending ? new ContactChange(ContactKind.End, surface) : default(ContactChange);
        }

        /// <summary>A change the tracker sent (real BEGIN/END of a surface); a predicted BEGIN (time to contact
        /// > 0) is no touch and is ignored.</summary>
        public void Observe(ContactChange change)
        {
            if (change.Kind == ContactKind.Begin && change.TimeToContactS > 0) return;
            if (change.Kind == ContactKind.Begin)
            {
                touching.Add(change.Surface);
                if (predicted && change.Surface == surface) touchedSincePrediction = true;
            }
            else if (change.Kind == ContactKind.End)
            {
                touching.Remove(change.Surface);
                // the touch is over: the next approach within the same volume may be predicted again
                if (change.Surface == surface && touchedSincePrediction)
                {
                    predicted = false;
                    touchedSincePrediction = false;
                }
            }
        }

        public bool WantsSweep(float speedMps) =>
            Finite(PredictAheadS) && PredictAheadS > 0 && target != NoTarget && !predicted &&
            !touching.Contains(surface) && Finite(speedMps) && speedMps >= MinApproachSpeed && speedMps > 0;

        /// <summary>How far along the velocity to sweep (m).</summary>
        public float SweepDistanceM(float speedMps) => speedMps * PredictAheadS;

        /// <summary>The sweep's result: <paramref name="hitId"/> the first collider hit (NoTarget: none) at
        /// <paramref name="distanceM"/>. BEGIN with the time to contact, once per approach.</summary>
        public ContactChange Swept(float speedMps, int hitId, float distanceM)
        {
            if (!WantsSweep(speedMps) || hitId == NoTarget || hitId != target) return default(ContactChange);
            if (!Finite(distanceM) || distanceM <= 0) return default(ContactChange);  // 0: already overlapping
            float t = distanceM / speedMps;
            if (!(t < PredictAheadS)) return default(ContactChange);
            predicted = true;
            touchedSincePrediction = false;
            return new ContactChange(ContactKind.Begin, surface, t);
        }
    }
}
