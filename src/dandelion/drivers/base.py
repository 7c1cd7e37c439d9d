"""The drone-link interface (one drone, one swarm) and the health and event types the nodes see.

One interface for real and simulated drones alike (the simulation runs the real stack; only the drones are
software): the cflib implementation (cflib_swarm.py, cflib_drone.py) talks radio:// to real Crazyflies and
udp:// to the software Crazyflies with the same code.
Frames and units: positions in m in the mocap/world frame, velocities in m/s, accelerations in m/s²,
quaternions as (x, y, z, w), yaw in degrees where named _deg, times in s on the monotonic clock.
"""
import abc
import enum
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, Optional, Sequence, Tuple

from dandelion.core.setpoint import SetpointMode


class LinkState(str, enum.Enum):
    DISCONNECTED = "disconnected"  # not connected yet, or closed by us
    CONNECTING = "connecting"
    UP = "up"
    DEAD = "dead"                  # our watchdog: no packet for link_timeout_s (cflib never notices over UDP)
    LOST = "lost"                  # cflib's connection_lost: the link is closed, cflib does not reconnect
    FAILED = "failed"              # the connect did not complete within its timeout


# The link states in which nothing reaches the drone, and those in which cflib's link is open (packets may
# flow: DEAD is our watchdog's verdict on an open link). Tuples of members, so a state or its value (a str from
# a DroneHealth message) tests alike with `in` (a str-Enum member hashes unlike its value: no sets here).
LINK_DOWN = (LinkState.DEAD, LinkState.LOST, LinkState.FAILED)
LINK_OPEN = (LinkState.UP, LinkState.DEAD)


class BatteryState(enum.IntEnum):
    """Same values as dandelion/DroneState.BATTERY_*."""
    OK = 0
    LOW = 1
    CRITICAL = 2


class FlightMode(str, enum.Enum):
    """What the driver last told the drone to do."""
    IDLE = "idle"            # on the ground (or unknown), nothing commanded
    TAKEOFF = "takeoff"      # high-level commander takeoff running
    HOVER = "hover"          # high-level commander holding its last target
    STREAMING = "streaming"  # streamed setpoints (position or full state) in control
    HOLD = "hold"            # streaming stopped arriving: the HL commander holds the last setpoint
    LANDING = "landing"
    STOPPED = "stopped"      # emergency stop: motors off


class HealthEventKind(str, enum.Enum):
    CONNECTED = "connected"
    CONNECT_FAILED = "connect_failed"
    LINK_DEAD = "link_dead"
    LINK_RESTORED = "link_restored"
    LINK_LOST = "link_lost"
    BATTERY_LOW = "battery_low"
    BATTERY_CRITICAL = "battery_critical"
    SETPOINT_TIMEOUT = "setpoint_timeout"
    AUTO_LAND = "auto_land"
    LAND_TAKEN_BACK = "land_taken_back"  # a stream issued after a land took the drone back from it
    EMERGENCY_STOP = "emergency_stop"
    SUPERVISOR = "supervisor"          # crashed / locked / tumbled bits appeared
    COMMAND_FAILED = "command_failed"  # a param write or command could not be sent


SEVERITY = {HealthEventKind.CONNECTED: "info", HealthEventKind.LINK_RESTORED: "info",
            HealthEventKind.BATTERY_LOW: "warn", HealthEventKind.SETPOINT_TIMEOUT: "warn",
            HealthEventKind.AUTO_LAND: "warn", HealthEventKind.COMMAND_FAILED: "warn",
            HealthEventKind.LAND_TAKEN_BACK: "warn"}


@dataclass(frozen=True)
class HealthEvent:
    """A change in a drone's health. t_s is on the driver's monotonic clock."""
    drone: str
    kind: HealthEventKind
    t_s: float
    message: str

    @property
    def severity(self) -> str:
        return SEVERITY.get(self.kind, "error")

    def __str__(self):
        return f"{self.drone}: {self.kind.value}: {self.message}"


@dataclass(frozen=True)
class DronePose:
    """The drone's own state estimate (from its log block). position_m world frame, quaternion (x, y, z, w)."""
    position_m: Tuple[float, float, float]
    quaternion: Tuple[float, float, float, float]
    t_s: float


@dataclass(frozen=True)
class CommandResult:
    """What a flight command did: ok (sent, or ignored as the firmware would: not in the group mask) and a
    message saying what happened or why it was refused. Truthy when ok, so ``if drone.takeoff(...)`` reads."""
    ok: bool
    message: str = ""
    ignored: bool = False      # ok, but the group mask did not select this drone: nothing was sent

    def __bool__(self) -> bool:
        return self.ok


@dataclass(frozen=True)
class HealthSnapshot:
    """A snapshot of one drone's link, battery and control state; ages are None before the first sample.
    The crazyflie node publishes it as the dandelion/DroneHealth message."""
    name: str
    link_state: LinkState
    last_packet_age_s: Optional[float]
    battery_v: float
    battery_state: BatteryState
    pm_state: int                 # firmware pm.state: 0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown
    supervisor_info: int          # firmware supervisor.info bitfield (bit 4 flying, 6 locked, 7 crashed); -1 unknown
    flight_mode: FlightMode
    setpoint_age_s: Optional[float]
    extpos_age_s: Optional[float]
    vibration_mode: str           # modified | firmware | gated | off | unavailable
    vibration_freq_hz: float
    last_event: str
    # The interface found at connect: modified (the dandelion firmware's vibro.freq renders every frequency)
    # | stock (buzzer deck sound.*: firmware tone >= 5 Hz, host gating below) | none | "" (not connected yet)
    vibration_actuator: str = ""

    @property
    def link_up(self) -> bool:
        return self.link_state is LinkState.UP

    @property
    def flying(self) -> bool:
        if self.supervisor_info >= 0:
            return bool(self.supervisor_info & (1 << 4))
        return self.flight_mode not in (FlightMode.IDLE, FlightMode.STOPPED)

    @property
    def summary(self) -> str:
        """One word for dandelion/DroneState.health: the worst problem, or ok."""
        if self.link_state in LINK_DOWN:
            return "link_" + self.link_state.value
        if self.flight_mode is FlightMode.STOPPED:
            return "stopped"
        if self.battery_state is BatteryState.CRITICAL:
            return "battery_critical"
        if self.battery_state is BatteryState.LOW:
            return "battery_low"
        if self.link_state is not LinkState.UP:
            return self.link_state.value
        return "ok"


class DroneLink(abc.ABC):
    """One drone. No method raises on a dead link or bad input: it returns False / logs an event."""

    name: str
    uri: str

    @abc.abstractmethod
    def connect(self) -> bool:
        """Open the link, download (or load cached) TOCs, set up params and log blocks; bounded by timeouts."""

    @abc.abstractmethod
    def close(self) -> None:
        """Switch the vibromotor off and close the link (cflib sends motors-off on close)."""

    @abc.abstractmethod
    def takeoff(self, height_m: float, duration_s: float, yaw_deg: Optional[float] = None,
                group_mask: int = 0) -> "CommandResult":
        """High-level commander takeoff to height_m (absolute) over duration_s; yaw None keeps the current yaw.
        Ignored (ok) when group_mask (0 = all) does not select this drone."""

    @abc.abstractmethod
    def land(self, duration_s: float, height_m: float = 0.0, yaw_deg: Optional[float] = None,
             group_mask: int = 0, retakable: bool = False) -> "CommandResult":
        """High-level commander land; the motors stop when it ends. yaw None keeps the current yaw.
        retakable: a stream issued after this land may take the drone back from it (send_setpoint)."""

    @abc.abstractmethod
    def send_setpoint(self, position_m: Sequence[float], velocity_m_s: Optional[Sequence[float]] = None,
                      acceleration_m_s2: Optional[Sequence[float]] = None, yaw_deg: float = 0.0,
                      mode: SetpointMode = SetpointMode.POSITION, issued_s: Optional[float] = None) -> bool:
        """Stream one setpoint (world frame); the driver keeps re-sending the latest at setpoint_rate_hz.
        issued_s: when the caller issued it, on the driver's clock (None: unknown); only a setpoint issued
        after a retakable land (docs/driver.md "Taking a drone back from its land") streams to a landing drone."""

    @abc.abstractmethod
    def send_extpose(self, position_m: Sequence[float], quaternion: Sequence[float]) -> bool:
        """Forward a mocap pose (world frame, quaternion x, y, z, w) to the drone's estimator, rate-limited."""

    @abc.abstractmethod
    def set_vibration(self, on: bool, freq_hz: float = 0.0, duration_s: float = 0.0) -> str:
        """Switch the vibromotor; returns the mode used: modified (the modified firmware's vibro.freq) |
        firmware (stock sound.* tone) | gated (stock, host-side gating) | off | unavailable | refused."""

    @abc.abstractmethod
    def emergency_stop(self) -> None:
        """Motors off now (supervisor emergency stop, stop setpoint, HL stop)."""

    @abc.abstractmethod
    def health(self) -> HealthSnapshot:
        ...

    @abc.abstractmethod
    def pose(self) -> Optional[DronePose]:
        """The latest logged state estimate, or None before the first one."""


EventListener = Callable[[HealthEvent], None]


class DroneSwarm(abc.ABC):
    """All drones of one crazyflies.yaml. Health changes arrive as events (listeners and a queue)."""

    drones: Dict[str, DroneLink]

    @abc.abstractmethod
    def connect(self) -> Dict[str, bool]:
        """Connect all drones in parallel; the result says which ones came up. Never raises for one drone."""

    @abc.abstractmethod
    def close(self) -> None:
        ...

    @abc.abstractmethod
    def add_listener(self, listener: EventListener) -> None:
        """listener(event) is called from a driver thread; it must not block."""

    def takeoff(self, height_m: float, duration_s: float, names: Optional[Iterable[str]] = None,
                group_mask: int = 0) -> Dict[str, "CommandResult"]:
        return {n: self.drones[n].takeoff(height_m, duration_s, group_mask=group_mask) for n in self._select(names)}

    def land(self, duration_s: float, names: Optional[Iterable[str]] = None, height_m: float = 0.0,
             group_mask: int = 0, retakable: bool = False) -> Dict[str, "CommandResult"]:
        return {n: self.drones[n].land(duration_s, height_m, group_mask=group_mask, retakable=retakable)
                for n in self._select(names)}

    def emergency_stop(self, names: Optional[Iterable[str]] = None) -> None:
        for n in self._select(names):
            self.drones[n].emergency_stop()

    def health(self) -> Dict[str, HealthSnapshot]:
        return {n: d.health() for n, d in self.drones.items()}

    def _select(self, names):
        if names is None:
            return list(self.drones)
        names = list(names)
        unknown = [n for n in names if n not in self.drones]
        if unknown:
            raise KeyError(f"unknown drone(s) {unknown}: known {list(self.drones)}")
        return names
