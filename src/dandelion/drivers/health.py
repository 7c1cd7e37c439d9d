"""Per-drone health bookkeeping, pure and time-injected: the link watchdog and the battery/supervisor state.

cflib reports a lost radio link (connection_lost) but over UDP a hung or black-holed drone is never
detected (docs/crtp.md "Link loss"): the watchdog here declares the link dead when no packet (log data,
ping echoes) arrived for link_timeout_s. Every method takes `now_s` so tests drive time directly.
"""
from typing import List, Optional, Tuple

from dandelion.drivers.base import BatteryState, HealthEventKind, LinkState

PM_LOW_POWER, PM_SHUTDOWN = 3, 4          # firmware pm.state values (pm.h: PMStates)
SUPERVISOR_BITS = {5: "tumbled", 6: "locked", 7: "crashed"}  # supervisor.info (crtp.md: 4 flying, 6 locked, 7 crashed)

Change = Tuple[HealthEventKind, str]


class HealthMonitor:
    """Link and battery state of one drone.

    Battery: a sample below a threshold counts only after `confirm_samples` consecutive ones (a motor-load
    dip is not a low battery), and the state only escalates: a flying battery does not recover, so LOW or
    CRITICAL stays until reset() (reconnect).
    """

    def __init__(self, link_timeout_s: float, battery_low_v: float, battery_critical_v: float,
                 confirm_samples: int = 3):
        self.link_timeout_s = link_timeout_s
        self.battery_low_v = battery_low_v
        self.battery_critical_v = battery_critical_v
        self.confirm_samples = max(1, int(confirm_samples))
        self.reset()

    def reset(self):
        self.link_state = LinkState.DISCONNECTED
        self.last_packet_s: Optional[float] = None
        self.battery_v = float("nan")
        self.battery_state = BatteryState.OK
        self.pm_state = -1
        self.supervisor_info = -1
        self._below = {BatteryState.LOW: 0, BatteryState.CRITICAL: 0}

    def link_up(self, now_s: float) -> List[Change]:
        self.link_state = LinkState.UP
        self.last_packet_s = now_s
        return []

    def packet_age_s(self, now_s: float) -> Optional[float]:
        return None if self.last_packet_s is None else max(0.0, now_s - self.last_packet_s)

    def packet(self, now_s: float) -> List[Change]:
        """A packet arrived (any port). Called from cflib's receive thread: keep it cheap."""
        self.last_packet_s = now_s
        if self.link_state is LinkState.DEAD:
            self.link_state = LinkState.UP
            return [(HealthEventKind.LINK_RESTORED, "packets arrive again")]
        return []

    def check(self, now_s: float) -> List[Change]:
        """The watchdog tick: an UP link silent for longer than link_timeout_s becomes DEAD."""
        age = self.packet_age_s(now_s)
        if self.link_state is LinkState.UP and age is not None and age > self.link_timeout_s:
            self.link_state = LinkState.DEAD
            return [(HealthEventKind.LINK_DEAD, f"no packet for {age:.2f} s (watchdog {self.link_timeout_s:.2f} s)")]
        return []

    def lost(self, message: str) -> List[Change]:
        """cflib's connection_lost: final, cflib does not reconnect."""
        if self.link_state is LinkState.LOST:
            return []
        self.link_state = LinkState.LOST
        return [(HealthEventKind.LINK_LOST, message.strip().splitlines()[0] if message else "connection lost")]

    def battery(self, vbat_v: float, pm_state: int, now_s: float) -> List[Change]:
        self.battery_v, self.pm_state = float(vbat_v), int(pm_state)
        crit = vbat_v < self.battery_critical_v or pm_state == PM_SHUTDOWN
        low = crit or vbat_v < self.battery_low_v or pm_state == PM_LOW_POWER
        self._below[BatteryState.CRITICAL] = self._below[BatteryState.CRITICAL] + 1 if crit else 0
        self._below[BatteryState.LOW] = self._below[BatteryState.LOW] + 1 if low else 0
        new = self.battery_state
        if self._below[BatteryState.CRITICAL] >= self.confirm_samples:
            new = BatteryState.CRITICAL
        elif self._below[BatteryState.LOW] >= self.confirm_samples:
            new = max(new, BatteryState.LOW)
        if new > self.battery_state:
            self.battery_state = new
            kind = HealthEventKind.BATTERY_CRITICAL if new is BatteryState.CRITICAL else HealthEventKind.BATTERY_LOW
            limit = self.battery_critical_v if new is BatteryState.CRITICAL else self.battery_low_v
            return [(kind, f"battery {vbat_v:.2f} V (threshold {limit:.2f} V, pm.state {pm_state})")]
        return []

    def supervisor(self, info: int, now_s: float) -> List[Change]:
        old = self.supervisor_info if self.supervisor_info >= 0 else 0
        self.supervisor_info = int(info)
        appeared = [name for bit, name in SUPERVISOR_BITS.items() if info & (1 << bit) and not old & (1 << bit)]
        return [(HealthEventKind.SUPERVISOR, f"supervisor reports {', '.join(appeared)} (info 0x{info:04X})")] \
            if appeared else []
