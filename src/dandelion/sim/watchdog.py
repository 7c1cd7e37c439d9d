"""The firmware's setpoint watchdog as a pure rule, for models that do not speak CRTP (dandelion.faults).

The software Crazyflie (dandelion.sim.firmware) applies the same rule to its streamed setpoints; the
thresholds are its constants (crazyflie-firmware's COMMANDER_WDT_TIMEOUT_STABILIZE and _SHUTDOWN):

- a streamed setpoint younger than STABILIZE_TIMEOUT_S is tracked;
- older than that the drone levels out: no horizontal thrust (light drag only), the height loop keeps the
  setpoint's height;
- older than SHUTDOWN_TIMEOUT_S the motors stop, and a drone that was flying is locked until reboot.

The high-level commander (takeoff, land, go_to, and the hover at a plan's end) has no such watchdog: a drone
that lost its link while the high-level commander flies it hovers at its last goal.
"""
from enum import Enum

from dandelion.sim.commander import SHUTDOWN_TIMEOUT_S, STABILIZE_TIMEOUT_S

LEVEL_OUT_DRAG_1_S = 0.3      # the horizontal drag the firmware model applies while levelled out (a = −0.3 v)


class StreamWatch(str, Enum):
    TRACK = "track"          # the setpoint is fresh: the controller tracks it
    LEVEL_OUT = "level_out"  # too old to track: level out, keep the height
    SHUTDOWN = "shutdown"    # far too old: motors off (locked if it was flying)


def stream_watch(age_s: float) -> StreamWatch:
    """What the firmware does with a streamed setpoint received age_s seconds ago."""
    if age_s > SHUTDOWN_TIMEOUT_S:
        return StreamWatch.SHUTDOWN
    if age_s > STABILIZE_TIMEOUT_S:
        return StreamWatch.LEVEL_OUT
    return StreamWatch.TRACK
