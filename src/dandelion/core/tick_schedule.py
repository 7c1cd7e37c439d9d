"""When the swarm's next control tick runs: on the clock, or as soon as the hands' new samples are in.

On the clock (``timer``, the paper's loop) a tick runs every period whatever the mocap does, so a hand sample
waits for the next tick: between 0 and one period (10 ms at 100 Hz) of the mocap → setpoint delay is the
loop's phase. On the hand (``hand``) a tick runs once every live hand has a sample newer than the last tick's
start, so the setpoints leave as soon as the pose they answer is known.

Bounds that keep ``hand`` a control loop whatever the mocap does:
- never two ticks closer than ``min_gap_frac`` of a period (a tracker faster than the loop, or a stream
  flooding the topic, cannot make the loop run faster than 1/min_gap);
- never a gap longer than ``max_gap_frac`` of a period (a dropped or late sample costs at most that much;
  a hand slower than the loop gets ticks in between);
- a hand with no sample for ``live_periods`` periods no longer gates the loop (a stale or lost hand: the
  loop runs on the clock, so the watchdogs and the land still run at rate).

Pure: times are plain floats of one clock; the ROS node waits on it (dandelion.ros.swarm_node).
"""
import math
from typing import Dict, Hashable

TRIGGERS = ("timer", "hand")


def parse_trigger(v) -> str:
    """'timer' or 'hand' from a config value (case and spaces ignored); ValueError naming the choices."""
    k = str(v).strip().lower()
    if k not in TRIGGERS:
        raise ValueError(f"unknown loop trigger {v!r}: expected one of {list(TRIGGERS)}")
    return k


class TickSchedule:
    """The next tick's due time from the last tick's start and the hands' sample arrivals.

    ``sample(hand, t)`` records that a sample of ``hand`` arrived at t; ``due(last_tick_s, now_s)`` is when the
    tick after the one that started at ``last_tick_s`` should start (≤ now_s: at once)."""

    def __init__(self, rate_hz: float, trigger: str = "hand", min_gap_frac: float = 0.8,
                 max_gap_frac: float = 1.25, live_periods: float = 3.0):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        if not 0.0 < min_gap_frac <= 1.0 <= max_gap_frac:
            raise ValueError(f"need 0 < min_gap_frac <= 1 <= max_gap_frac, got {min_gap_frac}, {max_gap_frac}")
        self.trigger = parse_trigger(trigger)
        self.period_s = 1.0 / rate_hz
        self.min_gap_s = min_gap_frac * self.period_s
        self.max_gap_s = max_gap_frac * self.period_s
        self.live_s = live_periods * self.period_s
        self._arrived: Dict[Hashable, float] = {}
        self.hand_ticks = 0          # ticks started because every live hand had a new sample
        self.clock_ticks = 0         # ticks started by the clock (no live hand, or a sample missed max_gap)

    def sample(self, hand: Hashable, t_s: float):
        self._arrived[hand] = t_s

    def _live(self, now_s):
        return [t for t in self._arrived.values() if now_s - t <= self.live_s]

    def fresh(self, last_tick_s: float, now_s: float) -> bool:
        """Every live hand has a sample newer than the last tick's start (False when no hand is live)."""
        live = self._live(now_s)
        return bool(live) and all(t > last_tick_s for t in live)

    def due(self, last_tick_s: float, now_s: float) -> float:
        live = [] if self.trigger == "timer" else self._live(now_s)
        if not live:
            return last_tick_s + self.period_s
        if all(t > last_tick_s for t in live):           # fresh
            return max(last_tick_s + self.min_gap_s, now_s)
        return last_tick_s + self.max_gap_s

    def started(self, last_tick_s: float, now_s: float):
        """Count why the tick starting at now_s (after the one at last_tick_s) runs; call before it runs."""
        if self.trigger == "hand" and self.fresh(last_tick_s, now_s):
            self.hand_ticks += 1
        else:
            self.clock_ticks += 1
