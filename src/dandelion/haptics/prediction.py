"""Predicted contacts: put each finger's felt onset on the contact the eye will see (docs/haptics.md "Predicted").

A Contact BEGIN with ``time_to_contact_s`` T > 0 says the hand will touch the surface T seconds after it is
received. What the finger feels lags the command by the drone's felt latency L (the pipeline to the drone plus the
motor's spin-up to the felt threshold), so each finger's command goes out at
    t_contact + aim_s + D + onset_f - L_drone
where D >= 0 is the smallest common delay that keeps every command at or after now, onset_f is the pattern's own direction delay for that finger and aim_s a small deliberate lag (touch that
lags the seen contact is tolerated far more than touch that leads it).

``LatencyModel`` keeps L per drone and vibration frequency (without overdrive the motor's spin-up depends on the
texture's switching: 54 ms at 3.3 and 8 Hz, 214 ms at 100 Hz on the default motor): a prior, updated from
measurement. Each command sent to a drone opens a sample;
the first felt onset reported for that drone closes it (felt time - send time); the estimate is the median of the
last few samples. Samples outside (0, max_sample_s) are dropped (no felt onset belongs to that command).

Pure (no rospy); times are seconds on one clock the caller provides.
"""
from dataclasses import replace
import math
import threading
from typing import Dict, Optional

from dandelion.haptics.model import PatternPlan


class LatencyModel:
    """Felt latency (s) per drone and frequency: prior_s until measured, then the median of the last ``window``
    samples (one stall of the machine or the link must not move every later schedule)."""

    def __init__(self, prior_s: float = 0.040, window: int = 7, max_sample_s: float = 0.5):
        for name, v, ok in (("prior_s", prior_s, prior_s >= 0), ("window", window, window >= 1),
                            ("max_sample_s", max_sample_s, max_sample_s > 0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and ok):
                raise ValueError(f"LatencyModel: bad {name} {v!r}")
        self.prior_s = float(prior_s)
        self.window = int(window)
        self.max_sample_s = float(max_sample_s)
        self._est: Dict[tuple, float] = {}     # (drone, freq_hz) -> estimate
        self._open: Dict[str, tuple] = {}      # drone -> (send time, freq_hz) of the command awaiting its onset
        self.samples: Dict[tuple, int] = {}
        self._recent: Dict[tuple, list] = {}
        self._lock = threading.Lock()          # commands come from the player's thread, felt edges from another

    def latency(self, drone: str, freq_hz: float = None) -> float:
        with self._lock:
            return self._est.get((drone, freq_hz), self.prior_s)

    def command_sent(self, drone: str, t_s: float, freq_hz: float = None):
        """A switch-on at freq_hz went out to the drone at t_s; a motor already spinning keeps its open sample."""
        with self._lock:
            if drone not in self._open:
                self._open[drone] = (float(t_s), freq_hz)

    def felt_onset(self, drone: str, t_s: float) -> Optional[float]:
        """The drone's motor was felt starting at t_s; returns the sample taken, or None."""
        with self._lock:
            opened = self._open.pop(drone, None)
            if opened is None:
                return None
            t0, key = opened
            sample = float(t_s) - t0
            if not (0.0 < sample < self.max_sample_s):
                return None
            recent = self._recent.setdefault((drone, key), [])
            recent.append(sample)
            del recent[:-self.window]
            ordered = sorted(recent)
            m = len(ordered)
            self._est[(drone, key)] = ordered[m // 2] if m % 2 else 0.5 * (ordered[m // 2 - 1] + ordered[m // 2])
            self.samples[(drone, key)] = self.samples.get((drone, key), 0) + 1
            return sample

    def felt_offset(self, drone: str):
        """The motor was felt stopping: a command still open belongs to no onset (it was refused or cut)."""
        with self._lock:
            self._open.pop(drone, None)


def lead_onsets(plan: PatternPlan, time_to_contact_s: float, latency: LatencyModel, aim_s: float = 0.0) -> dict:
    """finger -> command time (s after the message) so that its felt onset lands on T + aim + D + its onset.
    D >= 0 is the one common delay that keeps every command at or after 0 (a command cannot go out before the
    message came): with a prediction too short for the latency, every finger is felt D late together, so the
    pattern's direction delays survive in the felt onsets."""
    base = time_to_contact_s + aim_s
    lat = {o.drone: latency.latency(o.drone, plan.freq_hz) for o in plan.onsets}
    late = max([0.0] + [lat[o.drone] - base - o.onset_s for o in plan.onsets])
    return {o.finger: max(0.0, base + late + o.onset_s - lat[o.drone]) for o in plan.onsets}


def lead_plan(plan: PatternPlan, time_to_contact_s: float, latency: LatencyModel, aim_s: float = 0.0) -> PatternPlan:
    """The plan with each finger's onset replaced by its command time from ``lead_onsets``."""
    t = lead_onsets(plan, time_to_contact_s, latency, aim_s)
    return replace(plan, onsets=tuple(replace(o, onset_s=t[o.finger]) for o in plan.onsets))
