"""The swarm's control loop without ROS: mocap in, state machine, controllers, safety, setpoints out.

The swarm node (dandelion.ros.swarm_node) is a thin ROS shell around ``Supervisor``: it stores the latest
mocap sample per subject (with the receive time on its clock), forwards Unity and service events, calls
``tick(now_s)`` at ``rate_hz`` and carries out the ``DriverAction``s (takeoff, land, emergency stop through
the crazyflie node) and publishes what the tick returns. Everything here takes ``now_s``, so a test drives
the whole loop against the drone model faster than real time.

Per state (docs/swarm.md "What the node does per state"):
- IDLE, LAND, EMERGENCY: no setpoints are streamed (on the ground, or the drones' high-level commander lands).
- TAKEOFF: the crazyflie node's takeoff (the drones' high-level commander); done when every active drone is
  above ``takeoff.done_height_m`` and slower than ``takeoff.settle_speed_m_s``.
- APPROACH: the APF approach (docs/control.md "Potential field") from where the drones are to the points
  above the fingers, with the other drones and the hand as obstacles; done when every active drone is
  within ``approach.arrive_tol_m`` of its point.
- FOLLOW: the follow controller of the current topology (docs/control.md "Impedance link", "Cascade rule"),
  switchable at run time.
- HOLD: the positions at the moment mocap went stale, zero velocity.
Every streamed setpoint goes through the safety filter (geofence, separation, speed).
"""
from dataclasses import dataclass, field, fields
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dandelion.config import ConfigError, number, renamed_keys, unknown_keys
from dandelion.core.params import _mapping as _section_mapping
from dandelion.core.setpoint import SetpointMode, Setpoints
from dandelion.core.state_machine import (
    DRONE_EVENTS, LINK_LOSS_POLICIES, TIMER_FIELDS, Action, ActionKind, Event, EventKind, FLYING,
    FLYING_AFTER_TAKEOFF, Machine, MachineParams, SwarmState,
    step as machine_step)

# ---------------------------------------------------------------------------------------------- parameters

SWARM_KEYS = ("hand_subject", "topology", "mocap", "machine", "takeoff", "approach", "land", "driver", "markers",
              "hands")
CONTROL_KEYS = ("impedance", "apf", "safety", "formation", "graphs", "follow")   # dandelion.core.params


def _swarm_field(key: str, default, parse=None, **rules):
    """A SwarmParams field read from ``key`` of swarm.yaml ("section.name", or a top-level name): its default
    (a callable: a factory for a fresh mutable default) and how a given value is validated, stated together."""
    meta = {"key": key, "parse": parse or (lambda source, k, v: number(source, k, v, **rules))}
    if callable(default):
        return field(default_factory=default, metadata=meta)
    return field(default=default, metadata=meta)


def _topology(source, key, v):
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(source, key, f"must be a controller or graph name, got {v!r}")
    return v.strip()


def _subject(source, key, v):
    if not isinstance(v, str) or not v or "/" in v:
        raise ConfigError(source, key, f"must be a vicon subject name, got {v!r}")
    return v


def _boolean(source, key, v):
    if not isinstance(v, bool):
        raise ConfigError(source, key, f"must be true or false, got {v!r}")
    return v


def _machine(source, key, v):
    m = _section_mapping(source, key, v)
    unknown_keys(source, key, m, tuple(MachineParams.__dataclass_fields__))
    base = MachineParams()
    link_loss = m.get("link_loss", base.link_loss)
    if link_loss not in LINK_LOSS_POLICIES:
        raise ConfigError(source, f"{key}.link_loss", f"must be one of {', '.join(LINK_LOSS_POLICIES)}, "
                                                      f"got {link_loss!r}")
    return MachineParams(link_loss=link_loss, **{k: number(source, f"{key}.{k}", m.get(k, getattr(base, k)),
                                                           positive=True) for k in TIMER_FIELDS})


def _driver(source, key, v):
    m = _section_mapping(source, key, v)
    if "drone_health_topic" in m:
        raise ConfigError(source, f"{key}.drone_health_topic", "is no longer configurable: every node uses the "
                          "drones' health topics of the ROS contract (dandelion.ros.contract); delete the key")
    unknown_keys(source, key, m, DRIVER_KEYS)
    for k, name in m.items():
        if not isinstance(name, str) or not name.startswith("/"):
            raise ConfigError(source, f"{key}.{k}", f"must be an absolute ROS name, got {name!r}")
    return dict(m)


def _markers(source, key, v):
    m = _section_mapping(source, key, v)
    unknown_keys(source, key, m, tuple(MARKER_DEFAULTS))
    return {**MARKER_DEFAULTS, **{k: number(source, f"{key}.{k}", x, positive=True) for k, x in m.items()}}


def _hand_sections(source, key, v):
    return _section_mapping(source, key, v, "a mapping of hand name -> settings")


# Old spellings of swarm.yaml keys, still read (with a DeprecationWarning naming the new key).
SWARM_RENAMES = {"takeoff": {"settle_speed_mps": "settle_speed_m_s"}, "land": {"clear_speed_mps": "clear_speed_m_s"}}


@dataclass(frozen=True)
class SwarmParams:
    """swarm.yaml, typed: the swarm node's sections, and the control core's (``control``, a
    dandelion.core.params.ControlParams built from impedance, apf, safety, formation, graphs, follow).
    Each field states the key it is read from, its default and its check; the loop rate is the control core's
    follow.loop_rate_hz, the velocity window its follow.velocity_window_s. Times in s, distances in m,
    speeds in m/s."""
    control: object
    source: str = "(defaults)"
    hand_subject: str = _swarm_field("hand_subject", "hand", _subject)
    topology: str = _swarm_field("topology", "star", _topology)
    mocap_timeout_s: float = _swarm_field("mocap.timeout_s", 0.25, positive=True)
    mocap_ground_jump_m: float = _swarm_field("mocap.ground_jump_m", 0.05, positive=True)
    mocap_repeated_hand_pose_is_stale: bool = _swarm_field("mocap.repeated_hand_pose_is_stale", False, _boolean)
    mocap_hand_max_speed_m_s: float = _swarm_field("mocap.hand_max_speed_m_s", 3.0, nonneg=True)
    mocap_hand_reacquire_s: float = _swarm_field("mocap.hand_reacquire_s", 1.0, nonneg=True)
    machine: MachineParams = _swarm_field("machine", MachineParams(), _machine)
    takeoff_done_height_m: float = _swarm_field("takeoff.done_height_m", 0.35, positive=True)
    takeoff_settle_speed_m_s: float = _swarm_field("takeoff.settle_speed_m_s", 0.15, positive=True)
    approach_arrive_tol_m: float = _swarm_field("approach.arrive_tol_m", 0.05, positive=True)
    landed_height_m: float = _swarm_field("land.landed_height_m", 0.05, positive=True)
    land_clear_radius_m: float = _swarm_field("land.clear_radius_m", 0.35, nonneg=True)
    land_clear_timeout_s: float = _swarm_field("land.clear_timeout_s", 3.0, nonneg=True)
    land_clear_speed_m_s: float = _swarm_field("land.clear_speed_m_s", 0.5, positive=True)
    land_duration_s: float = _swarm_field("land.duration_s", 3.0, positive=True)
    # overrides of the ROS contract's driver services
    driver: Dict[str, str] = _swarm_field("driver", dict, _driver)
    markers: Dict[str, float] = _swarm_field("markers", lambda: dict(MARKER_DEFAULTS), _markers)
    # hands: {hand name: {topology, formation}} as written; checked against config/hands.yaml by
    # dandelion.core.hands_supervisor.parse_hand_sections (the hands are known only there)
    hand_sections: Dict[str, dict] = _swarm_field("hands", dict, _hand_sections)

    @property
    def rate_hz(self) -> float:
        return self.control.follow.loop_rate_hz

    @property
    def velocity_window_s(self) -> float:
        return self.control.follow.velocity_window_s

    @classmethod
    def from_dict(cls, d: dict, source: str) -> "SwarmParams":
        """Validate once; every error is a ConfigError naming ``source`` and the key."""
        from dandelion.core.params import ControlParams
        d = {} if d is None else d
        if not isinstance(d, dict):
            raise ConfigError(source, "(top level)", f"must be a mapping, got {type(d).__name__}")
        unknown_keys(source, "", d, SWARM_KEYS + CONTROL_KEYS)
        control = ControlParams.from_dict({k: v for k, v in d.items() if k in CONTROL_KEYS}, source)
        top, sections = {}, {}
        for f in fields(cls):
            if "key" in f.metadata:
                section, _, name = f.metadata["key"].rpartition(".")
                (sections.setdefault(section, {}) if section else top)[name] = f
        values = {f.name: f.metadata["parse"](source, key, d[key]) for key, f in top.items() if key in d}
        for section, by_key in sections.items():
            given = renamed_keys(source, section, _section_mapping(source, section, d.get(section)),
                                 SWARM_RENAMES.get(section, {}))
            unknown_keys(source, section, given, by_key)
            values.update({by_key[k].name: by_key[k].metadata["parse"](source, f"{section}.{k}", v)
                           for k, v in given.items()})
        p = cls(control=control, source=source, **values)
        if p.mocap_timeout_s < 2.0 / p.rate_hz:
            raise ConfigError(source, "mocap.timeout_s", f"must cover at least two control periods "
                                                         f"({2.0 / p.rate_hz:.3f} s), got {p.mocap_timeout_s}")
        return p


# The crazyflie node's services (std_srvs/Trigger) the swarm node calls; {name} in drone_land_service and
# drone_takeoff_service (the others take off one by one when a drone sits a session out) is the
# drone's Crazyswarm name. The names themselves are the ROS contract's (the swarm node fills in what is unset).
DRIVER_KEYS = ("takeoff_service", "land_service", "emergency_service", "drone_land_service",
               "drone_takeoff_service")
MARKER_DEFAULTS = {"drone_diameter_m": 0.1, "hand_diameter_m": 0.08, "rate_hz": 20.0}
CLEAR_DONE_M = 0.04             # a drone this close to its clearing target (horizontally) is there
LAND_SPACING_MARGIN_M = 2 * CLEAR_DONE_M   # landing drones' spacing beyond the drone separation: two drones
                                           # each "there" are still that far apart
LAND_SPACING_SWEEPS = 4
HAND_GATE_SLACK_M = 0.03        # the hand-jump gate's allowance beyond hand_max_speed_m_s × Δt (noise, latency)
BLIND_SETTLE_S = 1.0            # a blind drone's clearing is done this long after its setpoint got there
LAND_WATCH_HYSTERESIS_M = 0.05  # the land watch takes a drone back this far inside land.clear_radius_m
LAND_WATCH_MAX_RETAKES = 2      # per drone and land


# ----------------------------------------------------------------------------------------------- the loop

@dataclass(frozen=True)
class MocapSample:
    """One mocap pose of a subject: position (3,) m world frame, received at t_s on the caller's clock."""
    position: np.ndarray
    t_s: float


def _sample(last: Optional[MocapSample], p: np.ndarray, t_s: float, repeats_stale: bool) -> MocapSample:
    """The hand's sample after a pose p received at t_s. A live tracker never reports the same pose twice
    (its noise alone moves the last digits: Vicon's is ~0.1 mm), so with repeats_stale a pose equal to the
    last one bit for bit is the last one again (a frozen stream: a relay or bridge repeating what it last
    had) and keeps its time: the hand goes stale after mocap.timeout_s as if nothing had arrived. Not the
    drones': the crazyflie node forwards a drone's stream to it as its position, so a drone holding on a
    frozen stream stays where that stream says, and the core would only lose it (landing it blind)."""
    if repeats_stale and last is not None and np.array_equal(last.position, p):
        return last
    return MocapSample(p, float(t_s))


class DriverKind:
    TAKEOFF = "takeoff"
    TAKEOFF_DRONE = "takeoff_drone"
    LAND = "land"
    LAND_DRONE = "land_drone"
    EMERGENCY_STOP = "emergency_stop"
    EMERGENCY_DRONE = "emergency_drone"   # one drone's motors off (several hands: one hand's land timed out)


@dataclass(frozen=True)
class DriverAction:
    """What the ROS shell must ask the crazyflie node to do. drone: index, for TAKEOFF_DRONE, LAND_DRONE and
    EMERGENCY_DRONE."""
    kind: str
    reason: str
    drone: Optional[int] = None


@dataclass
class TickResult:
    now_s: float
    state: SwarmState
    state_age_s: float
    last_event: str
    hand_valid: bool
    hand_pos: np.ndarray              # (3,) last known (nan before the first sample)
    hand_vel: np.ndarray              # (3,)
    drone_pos: np.ndarray             # (N, 3) last known
    drone_vel: np.ndarray             # (N, 3)
    mocap_age_s: np.ndarray           # (N,) drone mocap ages (inf before the first sample)
    hand_age_s: float
    setpoints: Optional[Setpoints]    # None: stream nothing this tick
    commanded: np.ndarray             # (N,) bool: which drones get ``setpoints`` this tick
    error: np.ndarray                 # (N, 3) drone − (hand + offset)
    min_drone_separation_m: float
    min_hand_separation_m: float
    transitions: List[Tuple[SwarmState, SwarmState, str]]
    driver_actions: List[DriverAction]
    log: List[str]
    violations: List[str]
    on_hand: Optional[np.ndarray] = None   # (N,) bool: the row is the follow controller's (measured hand + offset)


class Supervisor:
    """State machine + controllers for N drones (params.control is the control core's ControlParams);
    ``factory`` builds the control objects (default: the control core's)."""

    def __init__(self, params: SwarmParams, n_drones: int, now_s: float = 0.0,
                 offsets: Optional[np.ndarray] = None, factory: Optional["ControlFactory"] = None,
                 names: Optional[Sequence[str]] = None):
        self.params = params
        self.n = int(n_drones)
        self.names = list(names) if names is not None else [f"drone {i}" for i in range(self.n)]
        self.control = control = params.control
        self.factory = factory or ControlFactory()
        self.offsets = (np.asarray(offsets, float).reshape(self.n, 3) if offsets is not None
                        else self.factory.offsets(self.n, control))
        self.machine = Machine.initial(self.n, now_s)
        self.topology = params.topology
        self.follow = self.factory.follow(self.topology, control, self.offsets)   # refuses an unknown name
        self.approach = None
        self.safety = self.factory.safety(control)
        self.hand: Optional[MocapSample] = None
        self.drones: List[Optional[MocapSample]] = [None] * self.n
        self._hand_vel = self.factory.velocity_estimator(params.velocity_window_s)
        self._drone_vel = [self.factory.velocity_estimator(params.velocity_window_s) for _ in range(self.n)]
        self._hand_v = np.zeros(3)
        self._drone_v = np.zeros((self.n, 3))
        self._last_fed = [None] * (self.n + 1)
        self._hover: Optional[np.ndarray] = None
        self._last_tick_s: Optional[float] = None
        self._pending: List[Tuple[Event, float]] = []
        self.mocap_ok = True
        self.stale_subjects: List[str] = []
        self._clearing = None       # (t0, targets (N, 3), reason) while moving clear of the hand before a land
        self._drone_clearing = {}   # drone -> (t0, target (3,), reason, setpoint (3,)): the same, one drone alone
        self._no_link = set()       # drones whose link was reported lost (nothing can be streamed to them)
        self._lost_in_flight = set()  # drones whose link was lost while the swarm flew or landed (see tick)
        self._clear_sp = None
        self._rest: List[Optional[np.ndarray]] = [None] * self.n   # IDLE: where each drone rests on the ground
        self._landing: Dict[int, float] = {}    # drone -> when its land went to the high-level commander
        self._retaken: Dict[int, int] = {}      # drone -> how often the land watch took it back (this land)
        self._blind_at: Dict[int, float] = {}   # blind drone -> when its clearing setpoint reached its target
        self._hand_raw = None                   # (position, t_s) of the last hand pose received (gated or not)
        self._raw_vel = self.factory.velocity_estimator(params.velocity_window_s)   # the held-back stream's
        self._raw_v = np.zeros(3)               # its velocity since it last jumped (while the stream is suspect)
        self._hand_suspect_since = None         # the hand stream jumped at this time: its poses are held back
        self.gate_log: List[str] = []           # what the gate decided since the last tick (into its log)
        self._jumped: Dict[int, float] = {}     # drone -> how far (m) its pose jumped from where it rests
        self._under_hand: Dict[int, float] = {}  # resting drone -> how far (m, horizontally) the hand is from it

    @property
    def hand_suspect(self) -> bool:
        """The hand's stream jumped and its poses are held back: the latest pose and the velocity estimate
        are not of the same hand."""
        return self._hand_suspect_since is not None

    # -- inputs ----------------------------------------------------------------------------------------
    def set_hand(self, position, t_s: float) -> bool:
        """A hand pose (m, world) received at t_s. Non-finite poses are refused (returns False). With
        mocap.repeated_hand_pose_is_stale a pose equal to the last one, bit for bit, is no new measurement
        (_sample). A pose that jumped from the one before it faster than a hand moves is held back (_gate)."""
        p = np.asarray(position, float).reshape(3)
        if not np.all(np.isfinite(p)):
            return False
        if not self._gate(p, float(t_s)):
            if self._hand_suspect_since is not None:
                self._raw_v = np.asarray(self._raw_vel.update(float(t_s), p), float).reshape(3)
            return False
        self.hand = _sample(self.hand, p, t_s, self.params.mocap_repeated_hand_pose_is_stale)
        return True

    def _gate(self, p: np.ndarray, t_s: float) -> bool:
        """Whether the hand pose p received at t_s is taken as the hand. A pose further from the one received
        before it than mocap.hand_max_speed_m_s allows in the time between (plus HAND_GATE_SLACK_M) is a jump no
        hand makes: a marker swap, or the tracker's fit snapping to another object (or back). Following it
        would sweep the drones, at the safety filter's full speed, through where the hand may really be. The
        stream is then suspect: its poses are held back (the hand goes stale after mocap.timeout_s: HOLD)
        until it has been continuous for mocap.hand_reacquire_s, or until it is back where the hand was last
        taken (the jump is over). 0 switches the gate off."""
        pr = self.params
        last_raw, self._hand_raw = self._hand_raw, (p, t_s)
        if pr.mocap_hand_max_speed_m_s <= 0 or last_raw is None:
            return True

        def reach(since):
            return pr.mocap_hand_max_speed_m_s * max(0.0, t_s - since) + HAND_GATE_SLACK_M
        if float(np.linalg.norm(p - last_raw[0])) > reach(last_raw[1]):
            back = self.hand is not None and float(np.linalg.norm(p - self.hand.position)) <= reach(self.hand.t_s)
            if self._hand_suspect_since is not None and back:
                self._hand_suspect_since = None
                self.gate_log.append(f"{pr.hand_subject}: its pose is back where the hand was")
                return True
            if self._hand_suspect_since is None:
                self.gate_log.append(f"{pr.hand_subject}: its pose jumped {np.linalg.norm(p - last_raw[0]):.2f} m "
                                     f"in {t_s - last_raw[1]:.3f} s (a marker swap?): held back until it has been "
                                     f"continuous for {pr.mocap_hand_reacquire_s:g} s")
            self._hand_suspect_since = t_s
            self._raw_vel.reset()                   # a new stream from here: its velocity starts afresh
            self._raw_v = np.zeros(3)
            return False
        if self._hand_suspect_since is None:
            return True
        if t_s - self._hand_suspect_since < pr.mocap_hand_reacquire_s:
            return False
        self._hand_suspect_since = None
        self.gate_log.append(f"{pr.hand_subject}: its pose has been continuous for {pr.mocap_hand_reacquire_s:g} s: "
                             "taken as the hand")
        return True

    def set_drone(self, index: int, position, t_s: float) -> bool:
        p = np.asarray(position, float).reshape(3)
        if not (0 <= index < self.n) or not np.all(np.isfinite(p)):
            return False
        self.drones[index] = MocapSample(p, float(t_s))
        return True

    def post(self, event: Event, now_s: float) -> None:
        """Queue an external event (proximity, service, drone health) for the next tick."""
        self._pending.append((event, float(now_s)))

    def _fire_pending(self, now_s: float, out: TickResult, drone_events_only: bool = False) -> None:
        """Fire the queued events, each drone's health (link, battery) before the rest: events that reach the
        same tick happened together, and a takeoff decided in it must already leave out a drone whose battery
        went critical or whose link went down. The order within each group is the order they came in.
        drone_events_only: fire the health events and keep the rest queued (a service call fires now)."""
        health = [e for e, _ in self._pending if e.kind in DRONE_EVENTS]
        rest = [(e, t) for e, t in self._pending if e.kind not in DRONE_EVENTS]
        self._pending = rest if drone_events_only else []
        for ev in health + ([] if drone_events_only else [e for e, _ in rest]):
            self._fire(ev, now_s, out)

    def set_topology(self, name: str, now_s: float) -> Tuple[bool, str]:
        """Switch the follow controller; in FOLLOW the new one starts from where the drones are now."""
        try:
            new = self.factory.follow(name, self.control, self.offsets)
        except (ValueError, KeyError) as exc:
            return False, f"unknown or invalid topology {name!r}: {exc}"
        self.follow, self.topology = new, name
        if self.machine.state is SwarmState.FOLLOW and self.hand is not None and all(self.drones):
            self.follow.reset(now_s, self.hand.position, self._follow_start())
        return True, f"follow controller is now {name}"

    # -- a drone's pose on the ground ------------------------------------------------------------------
    def _watch_ground(self, now_s: float, out: TickResult) -> None:
        """In IDLE the drones rest on the ground and do not move: a drone's pose that jumps more than
        mocap.ground_jump_m from where the drone rests is a marker swap (or the drone was carried off while
        mocap did not see it). The crazyflie node forwards that pose to the drone as its position, so a takeoff
        would fly it to correct an estimate that is wrong. Such a drone's mocap counts as stale (no takeoff)
        until its pose is back where it rests. Small moves (a drone pushed on its pad) are followed."""
        if self.machine.state is not SwarmState.IDLE:
            self._rest, self._jumped, self._under_hand = [None] * self.n, {}, {}
            return
        self._watch_hand_over_pads(now_s, out)
        tol = self.params.mocap_ground_jump_m
        for i, d in enumerate(self.drones):
            if d is None or not self._fresh(i, now_s):
                continue
            rest = self._rest[i]
            jump = math.inf if rest is None else float(np.linalg.norm(d.position - rest))
            if rest is None or jump <= tol:
                self._rest[i] = d.position
                if self._jumped.pop(i, None) is not None:
                    out.log.append(f"{self.names[i]}: its pose is back where the drone rests")
            else:
                if i not in self._jumped:
                    out.log.append(f"{self.names[i]}: its pose jumped {jump:.2f} m while on the ground (a marker "
                                   f"swap?): no takeoff until it is back where the drone rests")
                self._jumped[i] = jump

    def _land_lost_drones_back(self, now_s: float, pos: np.ndarray, out: TickResult) -> None:
        """A drone whose link was lost in flight may still be in the air when the session is over: the
        high-level commander hovers it (it has no watchdog), and its pose may have said it was down (a frozen
        stream) when the swarm counted as landed. In IDLE, once its link is back and its fresh pose shows it
        above land.landed_height_m, it gets its own land; a fresh pose on the ground settles it."""
        if self.machine.state is not SwarmState.IDLE:
            if self.machine.state is SwarmState.EMERGENCY:
                self._lost_in_flight.clear()                     # every motor is stopped (and the stop resent)
            return
        for i in sorted(self._lost_in_flight):
            if i in self._no_link or not self._fresh(i, now_s) or not np.isfinite(pos[i, 2]):
                continue
            self._lost_in_flight.discard(i)
            if pos[i, 2] > self.params.landed_height_m:
                why = (f"{self.names[i]}: its link was lost in flight and is back, and it is still in the air "
                       f"({pos[i, 2]:.2f} m): landing it")
                out.driver_actions.append(DriverAction(DriverKind.LAND_DRONE, why, i))
                out.log.append(why)

    def _watch_hand_over_pads(self, now_s: float, out: TickResult) -> None:
        """The high-level commander takes a drone straight up: a hand over a resting drone (within
        land.clear_radius_m − LAND_WATCH_HYSTERESIS_M of its column, the radius at which the land watch takes a
        landing drone back) would have it fly up into the fingers. Such a drone's mocap counts as stale (no
        takeoff; proximity stays armed) until the hand has moved off, as a drone whose pose jumped on the
        ground. While the hand's stream is suspect, both of its poses count."""
        p = self.params
        r = p.land_clear_radius_m - LAND_WATCH_HYSTERESIS_M
        hand_fresh = self.hand is not None and now_s - self.hand.t_s <= p.mocap_timeout_s
        hands = self._possible_hands() if (hand_fresh or self._hand_suspect_since is not None) else []
        hands = [h for h in hands if np.all(np.isfinite(h))]
        if hands and r > 0:            # every drone against every hand at once (this runs every tick)
            h = np.asarray(hands, float).reshape(-1, 3)
            pos = self._positions()     # a drone never seen: NaN, so never under the hand
            off = pos[:, None, :2] - h[None, :, :2]
            near = np.sqrt((off * off).sum(axis=2)).min(axis=1)
            under = (near < r) & (pos[:, 2] < h[:, 2].min())
        else:
            near, under = np.full(self.n, math.inf), np.zeros(self.n, bool)
        for i in np.flatnonzero(under):
            if i not in self._under_hand:
                out.log.append(f"{self.names[i]}: the hand is over it ({near[i]:.2f} m off its column): no "
                               f"takeoff until the hand moves off")
            self._under_hand[int(i)] = float(near[i])
        for i in [i for i in self._under_hand if not under[i]]:
            del self._under_hand[i]
            out.log.append(f"{self.names[i]}: the hand moved off its column")

    # -- landing clear of the hand ---------------------------------------------------------------------
    def _clear_targets(self, now_s: float, drones=None, targets=None, setpoints=None) -> Optional[np.ndarray]:
        """Where each drone (default: the active ones) goes before landing, at its height; None when no drone
        needs to move. The high-level commander lands straight down, so
        - a drone above (or level with) the last known hand and within land.clear_radius_m of it horizontally
          moves radially out to that radius; a drone whose own mocap is stale too, from where it was last seen:
          it flies on its onboard estimate, which holds a short sideways move far better than the fingers under
          it would take its coming straight down;
        - drones closer than the drone separation horizontally (one above the other) would meet on the floor:
          they are spread apart to it (plus LAND_SPACING_MARGIN_M), and kept off the airborne drones out of the
          swarm, which come down where they are.
        targets: the ones chosen earlier (the hand may have moved since, or its pose been corrected: a marker
        swap that ended); each is kept while it is outside the column of the hand where it is now, else that
        drone gets a new one. While the hand's stream is suspect (_gate) the hand may be at either pose: the
        columns of both are cleared. setpoints (N, 3): the clearing's current setpoints; a drone whose mocap is
        stale is taken to be at its own (it flies on its onboard estimate, which the setpoints have moved since
        it was last seen), not where it was last seen."""
        p = self.params
        if self.hand is None or p.land_clear_radius_m <= 0 or p.land_clear_timeout_s <= 0:
            return None
        pos = self._positions()
        if setpoints is not None:
            for i in range(self.n):
                if not self._fresh(i, now_s) and np.all(np.isfinite(setpoints[i])):
                    pos[i] = setpoints[i]
        ok = np.all(np.isfinite(pos), axis=1)
        members = [i for i in sorted(self.machine.active if drones is None else drones) if ok[i]]
        hands = self._possible_hands()
        earlier = targets
        targets = pos.copy() if earlier is None else earlier.copy()
        need = False
        r = p.land_clear_radius_m
        free = []
        for i in members:
            if earlier is not None and all(np.linalg.norm(earlier[i, :2] - h[:2]) >= r for h in hands):
                continue                # the target chosen earlier still clears the hand: keep it
            free.append(i)
            if self._in_column(pos[i], hands, r):
                targets[i, :2] = self._out_of_column(pos[i], hands, r)
                need = True
        if drones is None or earlier is None:
            need |= self._spread(targets, members, free if earlier is not None else members, pos, hands, r)
        return targets if need else None

    def _possible_hands(self) -> List[np.ndarray]:
        """Where the hand may be: its last pose taken, and while its stream is suspect the pose it jumped to."""
        hands = [self.hand.position] if self.hand is not None else []
        if self._hand_suspect_since is not None and self._hand_raw is not None:
            hands.append(self._hand_raw[0])
        return hands

    def _in_column(self, q, hands, r) -> bool:
        """q (3,) is above (or level with) one of the hands and within r of it horizontally."""
        low = self.params.landed_height_m
        return any(q[2] > max(h[2] - 0.1, low) and np.linalg.norm(q[:2] - h[:2]) < r for h in hands)

    def _out_of_column(self, q, hands, r):
        """q's (3,) horizontal position moved radially out of the column of each hand it is in (r + 0.02)."""
        xy = np.array(q[:2], float)
        for _ in range(4):
            moved = False
            for h in hands:
                if self._in_column(np.array([*xy, q[2]]), [h], r):
                    d = xy - h[:2]
                    dist = float(np.linalg.norm(d))
                    u = d / dist if dist > 1e-6 else np.array([1.0, 0.0])
                    xy = h[:2] + u * (r + 0.02)
                    moved = True
            if not moved:
                break
        return xy

    def _spread(self, targets, members, movable, pos, hands, r) -> bool:
        """Push the movable members' targets apart horizontally (in place) to the drone separation plus
        LAND_SPACING_MARGIN_M from every other member's target and from the airborne drones out of the swarm
        (at their measured positions), keeping them out of the hand's column. True when one moved."""
        sep = self.control.safety.min_drone_separation_m + LAND_SPACING_MARGIN_M
        low = self.params.landed_height_m
        up = [i for i in members if pos[i, 2] > low]
        others = [j for j in range(self.n) if j not in members and np.all(np.isfinite(pos[j])) and pos[j, 2] > low]
        movable = [i for i in movable if i in up]
        moved = False
        for _ in range(LAND_SPACING_SWEEPS):
            changed = False
            for a, i in enumerate(up):
                for j in up[a + 1:] + others:
                    d = targets[i, :2] - (targets[j, :2] if j in up else pos[j, :2])
                    dn = float(np.linalg.norm(d))
                    if dn >= sep * (1 - 1e-9):
                        continue
                    mi, mj = i in movable, j in movable and j in up
                    if not (mi or mj):
                        continue
                    u = d / dn if dn > 1e-9 else np.array([0.0, 1.0])
                    push = (sep - dn) / (2 if mi and mj else 1)
                    if mi:
                        targets[i, :2] += u * push
                    if mj:
                        targets[j, :2] -= u * push
                    changed = True
            for i in movable:
                q = np.array([*targets[i, :2], pos[i, 2]])
                if self._in_column(q, hands, r):
                    targets[i, :2] = self._out_of_column(q, hands, r)
            moved |= changed
            if not changed:
                break
        return moved

    def _cleared(self, i: int, now_s: float, q, sp_i, target) -> bool:
        """Drone i is where its clearing took it: its clearing setpoint at the target and the drone measured
        within CLEAR_DONE_M of it horizontally (the safety filter may have pushed the drone there sooner, off a
        hand coming at it: the clearing goes on while the hand does); a blind drone (its mocap stale: nothing
        measures it) once its setpoint has been at the target for BLIND_SETTLE_S (it lags its setpoint)."""
        if self._fresh(i, now_s):
            self._blind_at.pop(i, None)
            at = not np.all(np.isfinite(sp_i)) or float(np.linalg.norm(sp_i[:2] - target[:2])) <= 1e-3
            return at and float(np.linalg.norm(q[:2] - target[:2])) < CLEAR_DONE_M
        if not np.all(np.isfinite(sp_i)) or float(np.linalg.norm(sp_i[:2] - target[:2])) > 1e-3:
            self._blind_at.pop(i, None)
            return False
        return now_s - self._blind_at.setdefault(i, now_s) >= BLIND_SETTLE_S

    def _fresh(self, i: int, now_s: float) -> bool:
        d = self.drones[i]
        return d is not None and now_s - d.t_s <= self.params.mocap_timeout_s

    def _clear_step(self, now_s: float, dt: float, out: TickResult) -> Optional[Setpoints]:
        t0, targets, reason = self._clearing
        # Against the hand as it is now, not as it was when the land began (a marker swap of the hand that
        # ended since: the drones were cleared of a hand that was not there).
        moved = self._clear_targets(now_s, targets=targets, setpoints=self._clear_sp)
        if moved is not None:
            targets = moved
            self._clearing = (t0, targets, reason)
        pos = self._positions()
        members = [i for i in sorted(self.machine.active) if np.all(np.isfinite(pos[i]))]
        done = all([self._cleared(i, now_s, pos[i], self._clear_sp[i], targets[i]) for i in members])
        if done or now_s - t0 >= self.params.land_clear_timeout_s:
            self._clearing = None
            self._blind_at.clear()
            out.driver_actions.append(DriverAction(DriverKind.LAND, reason + (
                "" if done else f"; not clear of the hand after {self.params.land_clear_timeout_s:g} s")))
            return None
        step = self.params.land_clear_speed_m_s * dt
        delta = targets - self._clear_sp
        dist = np.linalg.norm(delta, axis=1, keepdims=True)
        self._clear_sp = self._clear_sp + delta * np.minimum(1.0, step / np.maximum(dist, 1e-9))
        return Setpoints(self._clear_sp.copy(), mode=SetpointMode.POSITION)

    # -- the tick --------------------------------------------------------------------------------------
    def _positions(self) -> np.ndarray:
        return np.array([d.position if d is not None else [np.nan] * 3 for d in self.drones])

    def _update_velocities(self):
        samples = [self.hand] + self.drones
        for k, s in enumerate(samples):
            if s is None or self._last_fed[k] == s.t_s:
                continue
            self._last_fed[k] = s.t_s
            est = self._hand_vel if k == 0 else self._drone_vel[k - 1]
            v = np.asarray(est.update(s.t_s, s.position), float).reshape(3)
            if k == 0:
                self._hand_v = v
            else:
                self._drone_v[k - 1] = v

    def _fire(self, event: Event, now_s: float, out: TickResult) -> None:
        before = self.machine.state
        if isinstance(event, Event) and event.kind in (EventKind.LINK_LOST, EventKind.LINK_UP) \
                and isinstance(event.drone, int) and 0 <= event.drone < self.n:
            (self._no_link.add if event.kind is EventKind.LINK_LOST else self._no_link.discard)(event.drone)
            if event.kind is EventKind.LINK_LOST and (before in FLYING or before is SwarmState.LAND):
                self._lost_in_flight.add(event.drone)
            elif event.kind is EventKind.LINK_UP and before is not SwarmState.IDLE:
                self._lost_in_flight.discard(event.drone)      # the machine lands it (out of the swarm, LAND)
        self.machine, actions = machine_step(self.machine, event, now_s, self.params.machine)
        if self.machine.state is not before:
            out.transitions.append((before, self.machine.state, str(event)))
        for a in actions:
            self._apply(a, now_s, out)

    def _apply(self, a: Action, now_s: float, out: TickResult) -> None:
        k = a.kind
        if k is ActionKind.LOG:
            out.log.append(a.reason)
        elif k is ActionKind.TAKEOFF:
            active = sorted(self.machine.active)
            if len(active) == self.n:
                out.driver_actions.append(DriverAction(DriverKind.TAKEOFF, a.reason))
            else:
                # The crazyflie node's takeoff service takes off every drone it flies: one drone sitting the
                # session out (spent battery) would go up too. Its per-drone takeoff for each active one.
                out.driver_actions.extend(DriverAction(DriverKind.TAKEOFF_DRONE, a.reason, i) for i in active)
        elif k is ActionKind.LAND:
            targets = self._clear_targets(now_s)
            if targets is None:
                out.driver_actions.append(DriverAction(DriverKind.LAND, a.reason))
            else:
                # The high-level commander lands straight down, and the drones hover over the fingers: move
                # them out of the hand's column first (land.clear_radius_m), then land.
                self._clearing = (now_s, targets, a.reason)
                self._clear_sp = self._positions()
                self.safety.reset()
                out.log.append(f"moving clear of the hand before landing ({a.reason})")
        elif k is ActionKind.LAND_DRONE:
            targets = (self._clear_targets(now_s, [a.drone])
                       if self.machine.state in (SwarmState.APPROACH, SwarmState.FOLLOW, SwarmState.HOLD)
                       and a.drone not in self._no_link else None)
            if targets is None:
                out.driver_actions.append(DriverAction(DriverKind.LAND_DRONE, a.reason, a.drone))
            else:
                # Landing alone is straight down too: out of the hand's column first, streamed with the others.
                self._drone_clearing[a.drone] = (now_s, targets[a.drone], a.reason, self._positions()[a.drone])
                out.log.append(f"moving {self.names[a.drone]} clear of the hand before it lands ({a.reason})")
        elif k is ActionKind.EMERGENCY_STOP:
            out.driver_actions.append(DriverAction(DriverKind.EMERGENCY_STOP, a.reason))
        elif k is ActionKind.HOVER:
            self._hover = self._positions()
            self.safety.reset()
        elif k is ActionKind.START_APPROACH:
            # Streaming starts (again) from where the drones are: the safety filter's rate limit must not
            # measure the jump from a setpoint of an earlier phase.
            self.approach = self.factory.approach(self.control)
            self.approach.reset(self._positions())
            self.safety.reset()
        elif k is ActionKind.START_FOLLOW:
            hand = self.hand.position if self.hand is not None else np.full(3, np.nan)
            self.follow.reset(now_s, hand, self._follow_start())

    def _follow_start(self) -> np.ndarray:
        """Where the follow controller's references start: the drones of the swarm where they are; a drone out
        of it (sitting the session out on the ground, lost, landing alone) as not there (NaN: the controller
        starts it at its formation point). Its reference is still a link of the topology (a tree's hub, a
        ring's neighbour): started where that drone really is, it would pull the others' references toward
        the floor or wherever it drifts."""
        pos = self._positions().copy()
        if self.hand is None:
            return pos                  # no formation point without a hand: where they are
        out = np.ones(self.n, bool)
        out[sorted(self.machine.active)] = False
        pos[out] = np.nan
        return pos

    def _drone_clear_step(self, now_s, dt, sp, pos, out):
        """Advance the drones moving clear of the hand before landing alone: their rows of the setpoints step
        toward their targets at land.clear_speed_m_s; once there (or after land.clear_timeout_s, or when
        nothing streams any more) their land goes to the driver. Returns (setpoints, drones still moving)."""
        if not self._drone_clearing:
            return sp, []
        p = self.params
        moving = []
        if sp is not None:
            sp = Setpoints(sp.position.copy(), sp.velocity.copy(), sp.acceleration.copy(), sp.mode, sp.yaw_deg)
        for i, (t0, target, reason, spi) in list(self._drone_clearing.items()):
            targets = np.tile(target, (self.n, 1))
            where = np.full((self.n, 3), np.nan)
            where[i] = spi
            moved = self._clear_targets(now_s, [i], targets, where)   # the hand as it is now (see _clear_step)
            target = moved[i] if moved is not None else target
            done = self._cleared(i, now_s, pos[i], spi, target)
            timeout = now_s - t0 >= p.land_clear_timeout_s
            if sp is None or done or timeout:
                del self._drone_clearing[i]
                self._blind_at.pop(i, None)
                if self.machine.state is not SwarmState.EMERGENCY:
                    out.driver_actions.append(DriverAction(DriverKind.LAND_DRONE, reason + (
                        "" if done or sp is None else f"; not clear of the hand after {p.land_clear_timeout_s:g} s"),
                        i))
                continue
            delta = target - spi
            dist = float(np.linalg.norm(delta))
            spi = spi + delta * min(1.0, p.land_clear_speed_m_s * dt / max(dist, 1e-9))
            self._drone_clearing[i] = (t0, target, reason, spi)
            sp.position[i], sp.velocity[i], sp.acceleration[i] = spi, 0.0, 0.0
            moving.append(i)
        return sp, moving

    def _with_obstacles(self, sp: Setpoints, pos: np.ndarray, active: np.ndarray):
        """Drones out of the swarm that are still in the air (landing alone, or lost and drifting) are
        obstacles at their measured positions: the safety filter keeps the others' setpoints clear of them.
        Returns (setpoints, fixed mask or None)."""
        if len(active) == self.n:
            return sp, None
        fixed = np.ones(self.n, bool)
        fixed[active] = False
        fixed &= np.all(np.isfinite(pos), axis=1)
        fixed[fixed] = pos[fixed, 2] > self.params.landed_height_m
        if not fixed.any():
            return sp, None
        position = sp.position.copy()
        position[fixed] = pos[fixed]
        return Setpoints(position, sp.velocity, sp.acceleration, sp.mode, sp.yaw_deg), fixed

    def handle(self, event: Event, now_s: float) -> TickResult:
        """Fire one external event now (a service call: the caller wants the answer at once). The result
        carries only transitions, driver actions and log lines; the next tick carries the rest."""
        out = self._empty(now_s)
        self._fire_pending(now_s, out, drone_events_only=True)     # a service acts on the health already known
        self._fire(event, now_s, out)
        out.state, out.last_event = self.machine.state, self.machine.last_event
        self._track_landing(out, now_s)
        return out

    def _empty(self, now_s: float) -> TickResult:
        n = self.n
        nan3 = np.full(3, np.nan)
        return TickResult(now_s, self.machine.state, now_s - self.machine.since_s, self.machine.last_event, False,
                          nan3, np.zeros(3), np.full((n, 3), np.nan), np.zeros((n, 3)), np.full(n, math.inf),
                          math.inf, None, np.zeros(n, bool), np.full((n, 3), np.nan), math.nan, math.nan,
                          [], [], [], [])

    def tick(self, now_s: float) -> TickResult:
        p = self.params
        dt = 1.0 / p.rate_hz if self._last_tick_s is None else max(1e-4, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        self._update_velocities()
        n = self.n
        pos = self._positions()
        hand_pos = self.hand.position if self.hand is not None else np.full(3, np.nan)
        hand_age = now_s - self.hand.t_s if self.hand is not None else math.inf
        ages = np.array([now_s - d.t_s if d is not None else math.inf for d in self.drones])
        out = self._empty(now_s)
        out.hand_pos, out.hand_vel, out.drone_pos, out.drone_vel = hand_pos, self._hand_v.copy(), pos, \
            self._drone_v.copy()
        out.mocap_age_s, out.hand_age_s = ages, hand_age

        if self.gate_log:
            out.log.extend(self.gate_log)
            self.gate_log = []
        self._fire_pending(now_s, out)
        self._land_lost_drones_back(now_s, pos, out)

        # Mocap freshness: the hand and every drone still in the swarm (edge-triggered events); in IDLE also
        # a drone whose pose jumped on the ground, or with the hand over it (no takeoff on it).
        self._watch_ground(now_s, out)
        stale = [] if hand_age <= p.mocap_timeout_s else [p.hand_subject]
        stale += [self.names[i] for i in sorted(self.machine.active)
                  if ages[i] > p.mocap_timeout_s
                  or ((i in self._jumped or i in self._under_hand) and i not in self.machine.down)]
        hand_valid = hand_age <= p.mocap_timeout_s
        if stale and self.mocap_ok:
            self.mocap_ok = False
            jumped = [f"{self.names[i]} jumped on the ground" for i in sorted(self._jumped)
                      if self.names[i] in stale]
            jumped += [f"the hand is over {self.names[i]}" for i in sorted(self._under_hand)
                       if self.names[i] in stale and i not in self._jumped]
            self._fire(Event(EventKind.MOCAP_STALE, detail="; ".join(["stale: " + ", ".join(stale)] + jumped)),
                       now_s, out)
        elif not stale and not self.mocap_ok:
            self.mocap_ok = True
            self._fire(Event(EventKind.MOCAP_FRESH), now_s, out)
        self.stale_subjects = stale

        # Phase completion, from the measured state.
        active = np.array(sorted(self.machine.active), dtype=int)
        speed = np.linalg.norm(self._drone_v, axis=1)
        s = self.machine.state
        goals = self.factory.targets(hand_pos, self.offsets) if hand_valid else None
        if s is SwarmState.TAKEOFF and self.mocap_ok and np.all(pos[active, 2] >= p.takeoff_done_height_m) \
                and np.all(speed[active] <= p.takeoff_settle_speed_m_s):
            self._fire(Event(EventKind.TAKEOFF_DONE), now_s, out)
        elif s is SwarmState.APPROACH and self.mocap_ok and self.approach is not None:
            arrived = np.asarray(self.approach.arrived(pos, goals, p.approach_arrive_tol_m), bool)
            if np.all(arrived[active]):
                self._fire(Event(EventKind.APPROACH_DONE), now_s, out)
        elif s is SwarmState.LAND and np.all(np.isfinite(pos[:, 2])) and np.all(pos[:, 2] <= p.landed_height_m) \
                and np.all(speed <= p.takeoff_settle_speed_m_s):
            self._fire(Event(EventKind.LANDED), now_s, out)
        self._fire(Event(EventKind.TICK), now_s, out)

        # Setpoints for this state.
        s = self.machine.state
        sp = None
        on_hand = np.zeros(n, bool)      # rows built on the measured hand (the follow controller's)
        if s is SwarmState.APPROACH and self.mocap_ok:
            sp = self.approach.step(now_s, pos, goals, hand_pos, dt)
        elif s is SwarmState.FOLLOW and self.mocap_ok:
            sp = self.follow.step(now_s, hand_pos, self._hand_v, pos, self._drone_v)
            on_hand = np.full(n, bool(getattr(self.follow, "builds_on_hand", False)))
        elif s is SwarmState.HOLD or (s in (SwarmState.APPROACH, SwarmState.FOLLOW) and not self.mocap_ok):
            hover = self._hover if self._hover is not None else pos
            hover = np.where(np.isfinite(hover), hover, pos)
            sp = Setpoints(hover, mode=SetpointMode.POSITION)
        elif s is SwarmState.LAND and self._clearing is not None:
            sp = self._clear_step(now_s, dt, out)
        if s is not SwarmState.LAND:
            self._clearing = None
        # The rows the state streams; in LAND after the high-level commander took over, none but the drones
        # the land watch took back (their rows are streamed alone, the other drones are obstacles).
        streamed = active if sp is not None else np.array([], dtype=int)
        self._watch_landing(now_s, pos, hand_valid, out)
        if sp is None and self._drone_clearing and s is SwarmState.LAND:
            sp = Setpoints(pos.copy(), mode=SetpointMode.POSITION)
        sp, clearing = self._drone_clear_step(now_s, dt, sp, pos, out)
        on_hand[list(clearing)] = False
        active = np.array(sorted(set(streamed.tolist()) | set(clearing)), dtype=int)
        if sp is not None and not len(active):
            sp = None
        if sp is not None:
            obstacle_hand = hand_pos if hand_valid else None
            lead_vel = None
            if self._hand_suspect_since is not None and self._hand_raw is not None:
                # The hand's stream jumped: until it is taken (or back), the hand may be at either pose. The
                # pose last taken does not move (nothing new is taken); the held-back one moves as its stream.
                both = [(h, v) for h, v in ((hand_pos, np.zeros(3)), (self._hand_raw[0], self._raw_v))
                        if np.all(np.isfinite(h))]
                obstacle_hand = np.array([h for h, _ in both]) if len(both) > 1 else both[0][0]
                lead_vel = np.array([v for _, v in both]) if len(both) > 1 else both[0][1]
            sp, fixed = self._with_obstacles(sp, pos, active)
            one_hand = obstacle_hand is not None and np.size(obstacle_hand) == 3
            sp, violations = self.safety.apply(sp, pos, obstacle_hand, dt, fixed,
                                               hand_vel=self._hand_v if one_hand and lead_vel is None else None,
                                               hand_rows=np.where(on_hand, 0, -1) if one_hand else None,
                                               lead_vel=lead_vel)
            out.on_hand = on_hand & np.isin(np.arange(n), active)
            out.violations = list(violations)
            commanded = np.zeros(n, bool)
            commanded[active] = True
            commanded &= np.all(np.isfinite(sp.position), axis=1)
            out.setpoints, out.commanded = sp, commanded

        out.state = s
        out.state_age_s = now_s - self.machine.since_s
        out.last_event = self.machine.last_event
        out.hand_valid = bool(hand_valid and self.hand is not None)
        if self.hand is not None:
            out.error = pos - (hand_pos + self.offsets)
        out.min_drone_separation_m = min_pairwise(pos)
        out.min_hand_separation_m = (float(np.nanmin(np.linalg.norm(pos - hand_pos, axis=1)))
                                     if self.hand is not None and np.any(np.isfinite(pos)) else math.nan)
        self._track_landing(out, now_s)
        return out

    # -- the land watch ----------------------------------------------------------------------------------
    def _track_landing(self, out: TickResult, now_s: float) -> None:
        """Which drones the high-level commander is landing (the land watch's drones), from the driver actions
        of a tick or a service call."""
        for a in out.driver_actions:
            if a.kind == DriverKind.LAND:
                self._landing.update({i: now_s for i in range(self.n)
                                      if i not in self._no_link and i not in self._drone_clearing})
            elif a.kind == DriverKind.LAND_DRONE:
                self._landing[a.drone] = now_s
            elif a.kind == DriverKind.TAKEOFF_DRONE:
                self._landing.pop(a.drone, None)
                self._retaken.pop(a.drone, None)
            elif a.kind in (DriverKind.TAKEOFF, DriverKind.EMERGENCY_STOP):
                self._landing.clear()
                self._retaken.clear()
        if self.machine.state in (SwarmState.IDLE, SwarmState.EMERGENCY, SwarmState.TAKEOFF):
            self._landing.clear()
            self._retaken.clear()

    def _watch_landing(self, now_s: float, pos: np.ndarray, hand_valid: bool, out: TickResult) -> None:
        """The high-level commander lands straight down and sees nothing: a hand that comes into the column of
        a landing drone (it moved on after the drones were cleared of it, or it was not seen when the land
        began) would have that drone come down on the fingers. Such a drone (its link and mocap working) is
        taken back: streamed, it stops where it is, moves out of the hand's column (as before a land) and
        lands again. At most LAND_WATCH_MAX_RETAKES times per drone and land, and in LAND only while there is
        time for that clearing and a land (land.duration_s) before machine.land_timeout_s stops the motors."""
        p = self.params
        s = self.machine.state
        if (not self._landing or not (hand_valid or self._hand_suspect_since is not None) or self.hand is None
                or p.land_clear_radius_m <= 0
                or p.land_clear_timeout_s <= 0 or s not in (SwarmState.LAND,) + tuple(FLYING_AFTER_TAKEOFF)):
            return
        if s is SwarmState.LAND and (now_s - self.machine.since_s + p.land_clear_timeout_s + p.land_duration_s
                                     > p.machine.land_timeout_s):
            return
        hands = self._possible_hands()
        for i in sorted(self._landing):
            if (i in self._no_link or i in self._drone_clearing or not self._fresh(i, now_s)
                    or self._retaken.get(i, 0) >= LAND_WATCH_MAX_RETAKES
                    or not self._in_column(pos[i], hands, p.land_clear_radius_m - LAND_WATCH_HYSTERESIS_M)):
                continue
            targets = self._clear_targets(now_s, [i])
            if targets is None:
                continue
            del self._landing[i]
            self._retaken[i] = self._retaken.get(i, 0) + 1
            why = f"the hand came under {self.names[i]} while it landed"
            self._drone_clearing[i] = (now_s, targets[i], why, pos[i].copy())
            self._forget_last_setpoint(i)
            out.log.append(f"taking {self.names[i]} back from its land: {why}")

    def _forget_last_setpoint(self, i: int) -> None:
        """The safety filter's rate limit must not measure drone i's next setpoint from an old one."""
        last = getattr(self.safety, "last_output", None)
        lp, lv = last() if last is not None else (None, None)
        if lp is None or lp.shape[0] != self.n:
            self.safety.reset()
            return
        lp[i], lv[i] = np.nan, np.nan
        self.safety.set_last_output(lp, lv)


def min_pairwise(pos: np.ndarray) -> float:
    """Smallest distance (m) between two rows of pos (N, 3); nan for fewer than two finite rows."""
    ok = pos[np.all(np.isfinite(pos), axis=1)]
    if len(ok) < 2:
        return math.nan
    d = np.linalg.norm(ok[:, None, :] - ok[None, :, :], axis=2)
    d[np.diag_indices(len(ok))] = np.inf
    return float(d.min())


class ControlFactory:
    """Builds the control core's objects (dandelion.core's public interface, docs/control.md "Using it")."""

    def offsets(self, n, control):
        from dandelion.core.formation import formation_offsets
        from dandelion.core.params import FormationParams
        spec = control.formation
        if spec == FormationParams() and n != len(spec.offsets_m):
            spec = None    # the default three fingertips: the core spreads other counts on the same arc
        return np.asarray(formation_offsets(n, spec), float)

    def targets(self, hand_pos, offsets):
        from dandelion.core.formation import targets
        return np.asarray(targets(hand_pos, offsets), float)

    def follow(self, name, control, offsets):
        from dandelion.core.controllers import make_follow_controller
        return make_follow_controller(name, control, offsets)

    def approach(self, control):
        from dandelion.core.apf import ApfApproach
        return ApfApproach(control)

    def safety(self, control):
        from dandelion.core.safety import SafetyFilter
        return SafetyFilter(control)

    def velocity_estimator(self, window_s):
        from dandelion.core.estimation import VelocityEstimator
        return VelocityEstimator(window_s)
