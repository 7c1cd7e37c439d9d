"""Fault injection for the simulated swarm: link faults, battery state, and the text commands that set them.

``set_link_fault`` checks and applies loss, latency and hang to one drone's ``UdpLink``; ``set_charge``
puts a battery at a state of charge. ``parse_fault_command`` reads the one-line commands the sim node takes
from ``/sim/fault`` ("<drone> <action> [value]") into a ``FaultCommand``, and ``apply_fault_command`` carries
one out through the server's public fault methods (``set_fault``, ``kill``, ``reboot``, ``set_battery``, ...).
Bad values raise ValueError naming the problem; nothing here touches the server's insides.
"""
from dataclasses import dataclass
import math

from .battery import PM_SHUTDOWN

MAX_LATENCY_S = 10.0
LOW_BATTERY_SOC = 0.09        # low power after ~5 s of flight, shutdown after ~20 s
REVIVE_SOC = 0.1              # a shut-down battery set above this comes back
ACTIONS = ("drop", "latency", "hang", "unhang", "die", "reboot", "battery", "low_battery", "clear")
_WITH_VALUE = ("drop", "latency", "battery")
_ALIASES = {"kill": "die"}


def set_link_fault(link, *, drop: float = None, latency_s: float = None, hang: bool = None):
    """drop: fraction of packets lost each way (0..1); latency_s: one-way delay added each way (0..10 s);
    hang: the link goes silent (datagrams read and discarded, nothing sent) but the port stays open.
    None leaves that fault as it is."""
    if drop is not None:
        if not (0.0 <= float(drop) <= 1.0):
            raise ValueError(f"drop must be a fraction in [0, 1], got {drop!r}")
    if latency_s is not None:
        if not (math.isfinite(latency_s) and 0.0 <= latency_s <= MAX_LATENCY_S):
            raise ValueError(f"latency_s must be in [0, {MAX_LATENCY_S:g}] s, got {latency_s!r}")
    if drop is not None:
        link.drop = float(drop)
    if latency_s is not None:
        link.latency_s = float(latency_s)
    if hang is not None:
        link.hung = bool(hang)


def set_charge(battery, soc: float, charging: bool = None):
    """Put a firmware battery model at state of charge soc (0..1), its voltage the open-circuit one."""
    if not (0.0 <= float(soc) <= 1.0):
        raise ValueError(f"soc must be in [0, 1], got {soc!r}")
    battery.soc = float(soc)
    battery.vbat = battery.ocv()
    if charging is not None:
        battery.charging = bool(charging)
    if battery.state == PM_SHUTDOWN and soc > REVIVE_SOC:
        battery.state = 0


@dataclass(frozen=True)
class FaultCommand:
    drone: object                 # a name ("cf3") or an id (3)
    action: str                   # one of ACTIONS
    value: float = None           # for drop, latency, battery

    def describe(self) -> str:
        name = self.drone if isinstance(self.drone, str) else str(self.drone)
        return f"{name}: {self.action}" + ("" if self.value is None else f" {self.value:g}")


def parse_fault_command(text: str) -> FaultCommand:
    """ "<drone> <action> [value]", action drop <fraction> | latency <s> | hang | unhang | die (or kill) |
    reboot | battery <soc> | low_battery | clear. Raises ValueError naming the problem."""
    parts = text.split()
    if len(parts) < 2:
        raise ValueError(f"fault command {text!r}: expected '<drone> <action> [value]'")
    drone, action, args = parts[0], parts[1].lower(), parts[2:]
    action = _ALIASES.get(action, action)
    if action not in ACTIONS:
        raise ValueError(f"fault command {text!r}: unknown action {parts[1].lower()!r} ({', '.join(ACTIONS)})")
    key = int(drone) if drone.isdigit() else drone
    if action not in _WITH_VALUE:
        return FaultCommand(key, action)
    if not args:
        raise ValueError(f"fault command {text!r}: {action} needs a value")
    try:
        value = float(args[0])
    except ValueError:
        raise ValueError(f"fault command {text!r}: {args[0]!r} is not a number") from None
    return FaultCommand(key, action, value)


def apply_fault_command(sim, text: str) -> str:
    """Parse one fault command and carry it out on ``sim`` (a SimServer); returns what was done. Raises
    ValueError naming the problem (bad syntax, unknown drone or action, value out of range)."""
    cmd = parse_fault_command(text)
    try:
        sim.index(cmd.drone)
    except KeyError as exc:
        raise ValueError(f"fault command {text!r}: {exc.args[0]}") from None
    d, a = cmd.drone, cmd.action
    if a == "drop":
        sim.set_fault(d, drop=cmd.value)
    elif a == "latency":
        sim.set_fault(d, latency_s=cmd.value)
    elif a in ("hang", "unhang"):
        sim.set_fault(d, hang=(a == "hang"))
    elif a == "die":
        sim.kill(d)
    elif a == "reboot":
        sim.reboot(d)
    elif a == "battery":
        sim.set_battery(d, cmd.value)
    elif a == "low_battery":
        sim.low_battery(d)
    else:
        sim.clear_faults(d)
    return cmd.describe()
