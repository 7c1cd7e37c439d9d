"""The swarm's state machine (docs/swarm.md "The state machine"): a pure function
(machine, event, now_s) → (machine, actions).

    IDLE → TAKEOFF → APPROACH → FOLLOW → LAND → IDLE,  HOLD (mocap stale),  EMERGENCY (from any state)

Nothing here does I/O or reads a clock: the caller (the swarm node, or a test) feeds events stamped with its
own time and carries the returned ``Machine`` value forward. Every state answers every event: an event that
makes no sense in a state comes back as a single ``Action(LOG, ...)`` naming it, never an exception.

Timers (the proximity grace period, the HOLD timeout and the per-phase timeouts) advance only through events;
the caller sends ``TICK`` every control period so that a timer can expire without any other input.

Per-drone faults (from the crazyflie node's health): a lost link lands the whole swarm by default
(``link_loss="land_swarm"``: a drone nobody can command drifts among the others, and the fingertip set is
incomplete anyway) or, with ``link_loss="land_drone"``, drops that drone alone (its firmware's setpoint
watchdog stops its motors) while the others go on with the remaining fingers; a critical battery lands that
drone alone and drops it from the active set; the session ends when no active drone is left.
"""
from dataclasses import dataclass, replace
from enum import Enum
from typing import FrozenSet, Optional, Tuple


class SwarmState(str, Enum):
    IDLE = "IDLE"
    TAKEOFF = "TAKEOFF"
    APPROACH = "APPROACH"
    FOLLOW = "FOLLOW"
    LAND = "LAND"
    HOLD = "HOLD"
    EMERGENCY = "EMERGENCY"


# The states with the drones in the air past takeoff (at or on the way to the fingers), and all that fly.
# Frozensets of members: a state *name* (a str from a message) is tested as SwarmState(name) in ...
FLYING_AFTER_TAKEOFF = frozenset({SwarmState.APPROACH, SwarmState.FOLLOW, SwarmState.HOLD})
FLYING = frozenset({SwarmState.TAKEOFF}) | FLYING_AFTER_TAKEOFF


class EventKind(str, Enum):
    TICK = "tick"                          # time passes (every control period)
    PROXIMITY_ENTER = "proximity_enter"    # Unity: the hand is near an interactive object
    PROXIMITY_LEAVE = "proximity_leave"    # Unity: it is not any more (the session ends after the grace period)
    TAKEOFF_REQUEST = "takeoff_request"    # service: start a session regardless of proximity
    LAND_REQUEST = "land_request"          # service: end the session now
    EMERGENCY_REQUEST = "emergency_request"  # service: stop the motors at once
    RESET_REQUEST = "reset_request"        # service: leave EMERGENCY (the operator checked the drones)
    TAKEOFF_DONE = "takeoff_done"          # every active drone is airborne and settled
    APPROACH_DONE = "approach_done"        # every active drone is at its point above the finger
    LANDED = "landed"                      # every drone is on the ground
    MOCAP_STALE = "mocap_stale"            # the hand's or an active drone's mocap went stale (or non-finite)
    MOCAP_FRESH = "mocap_fresh"            # all of them are fresh again
    LINK_LOST = "link_lost"                # drone: the radio/UDP link is gone
    LINK_UP = "link_up"                    # drone: its link is (back) up; it may take part in the next session
    BATTERY_LOW = "battery_low"            # drone: warn only
    BATTERY_CRITICAL = "battery_critical"  # drone: land it now


DRONE_EVENTS = frozenset({EventKind.LINK_LOST, EventKind.LINK_UP, EventKind.BATTERY_LOW,
                          EventKind.BATTERY_CRITICAL})


@dataclass(frozen=True)
class Event:
    kind: EventKind
    drone: Optional[int] = None    # index 0..N-1 into the swarm, for DRONE_EVENTS
    detail: str = ""               # free text for the log (which subject went stale, ...)

    def __str__(self):
        s = self.kind.value
        if self.drone is not None:
            s += f"[{self.drone}]"
        return s + (f" ({self.detail})" if self.detail else "")


class ActionKind(str, Enum):
    TAKEOFF = "takeoff"                # take every active drone off (crazyflie node's takeoff)
    START_APPROACH = "start_approach"  # reset the APF approach from the current positions
    START_FOLLOW = "start_follow"      # reset the follow controller from the current positions
    HOVER = "hover"                    # freeze the setpoints where the drones are now
    LAND = "land"                      # land every drone that is still flying
    LAND_DRONE = "land_drone"          # land one drone (``drone``) and stop commanding it
    EMERGENCY_STOP = "emergency_stop"  # stop all motors now
    LOG = "log"                        # nothing to do; ``reason`` says what was ignored or noted


@dataclass(frozen=True)
class Action:
    kind: ActionKind
    reason: str = ""
    drone: Optional[int] = None


LINK_LOSS_POLICIES = ("land_swarm", "land_drone")
TIMER_FIELDS = ("grace_s", "hold_timeout_s", "takeoff_timeout_s", "approach_timeout_s", "land_timeout_s")


@dataclass(frozen=True)
class MachineParams:
    """Timers, in seconds. grace_s: how long proximity may be gone before the session ends;
    hold_timeout_s: how long HOLD waits for fresh mocap before landing; the phase timeouts bound
    TAKEOFF (then land), APPROACH (then follow anyway: the safety filter still separates the drones) and
    LAND (then stop the motors: a drone that never reports landed must not stay up).
    link_loss: what a lost link of an active drone does in flight, one of LINK_LOSS_POLICIES."""
    grace_s: float = 2.0
    hold_timeout_s: float = 2.0
    takeoff_timeout_s: float = 10.0
    approach_timeout_s: float = 15.0
    land_timeout_s: float = 10.0
    link_loss: str = "land_swarm"

    def validate(self) -> "MachineParams":
        if self.link_loss not in LINK_LOSS_POLICIES:
            raise ValueError(f"state machine: link_loss must be one of {', '.join(LINK_LOSS_POLICIES)}, "
                             f"got {self.link_loss!r}")
        for k in TIMER_FIELDS:
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and v > 0 and v < float("inf")):
                raise ValueError(f"state machine: {k} must be a positive finite number of seconds, got {v!r}")
        return self


@dataclass(frozen=True)
class Machine:
    """The whole state of the machine: a value, replaced on every step."""
    n_drones: int
    state: SwarmState = SwarmState.IDLE
    since_s: float = 0.0                       # time of the last transition
    last_event: str = ""                       # the event that caused the last transition
    proximity: bool = False                    # Unity says the hand is near an object
    left_at_s: Optional[float] = None          # when proximity was lost (grace timer), None if not running
    armed: bool = False                        # a proximity rising edge not yet turned into a session
    forced: bool = False                       # session started by the takeoff service: proximity cannot end it
    mocap_ok: bool = True
    resume: Optional[SwarmState] = None        # where HOLD returns to when mocap is fresh again
    active: FrozenSet[int] = frozenset()       # drones still part of the swarm (not landed alone or lost)
    down: FrozenSet[int] = frozenset()         # link down or battery critical: they sit the next session out

    @classmethod
    def initial(cls, n_drones: int, now_s: float = 0.0) -> "Machine":
        if n_drones < 1:
            raise ValueError(f"state machine: need at least one drone, got {n_drones}")
        return cls(n_drones=n_drones, since_s=now_s, active=frozenset(range(n_drones)))


Result = Tuple[Machine, Tuple[Action, ...]]


def _go(m: Machine, state: SwarmState, event: Event, now_s: float, *actions: Action, **changes) -> Result:
    return replace(m, state=state, since_s=now_s, last_event=str(event), **changes), tuple(actions)


def _stay(m: Machine, *actions: Action, **changes) -> Result:
    return (replace(m, **changes) if changes else m), tuple(actions)


def _ignored(m: Machine, event: Event, why: str = "") -> Result:
    return m, (Action(ActionKind.LOG, f"ignored {event} in {m.state.value}" + (f": {why}" if why else "")),)


def _start_session(m: Machine, event: Event, now_s: float, forced: bool) -> Result:
    if not m.mocap_ok:
        return _stay(m, Action(ActionKind.LOG, f"takeoff refused in IDLE on {event}: mocap is stale; "
                                               "will take off when it is fresh again"), armed=True)
    active = frozenset(range(m.n_drones)) - m.down
    if not active:
        return _stay(m, Action(ActionKind.LOG, f"takeoff refused in IDLE on {event}: no drone has a link"))
    note = (f" without drone(s) {sorted(m.down)} (link down)" if m.down else "")
    return _go(m, SwarmState.TAKEOFF, event, now_s, Action(ActionKind.TAKEOFF, str(event) + note),
               armed=False, forced=forced, left_at_s=None, active=active, resume=None)


def _land(m: Machine, event: Event, now_s: float, why: str, active: Optional[FrozenSet[int]] = None) -> Result:
    return _go(m, SwarmState.LAND, event, now_s, Action(ActionKind.LAND, why),
               left_at_s=None, resume=None, forced=False, active=m.active if active is None else active)


def _emergency(m: Machine, event: Event, now_s: float) -> Result:
    return _go(m, SwarmState.EMERGENCY, event, now_s, Action(ActionKind.EMERGENCY_STOP, str(event)),
               left_at_s=None, resume=None, forced=False, armed=False)


def _drop(m: Machine, event: Event, now_s: float, why: str) -> Result:
    """Land one drone alone and take it out of the swarm; the session lands when no active drone is left."""
    active = m.active - {event.drone}
    if not active:
        return _land(m, event, now_s, f"{event}: no drone left")
    return _stay(m, Action(ActionKind.LAND_DRONE, f"{event}: {why}, the others go on", drone=event.drone),
                 active=active)


def step(m: Machine, event: Event, now_s: float, params: MachineParams = MachineParams()) -> Result:
    """One transition. ``now_s`` is the caller's clock (monotonic within a run). Never raises on an event:
    a drone index out of range or an event that makes no sense in the state is logged and ignored."""
    if not isinstance(event, Event) or not isinstance(event.kind, EventKind):
        return m, (Action(ActionKind.LOG, f"ignored malformed event {event!r}"),)
    k, s = event.kind, m.state

    if k in DRONE_EVENTS and not (isinstance(event.drone, int) and 0 <= event.drone < m.n_drones):
        return m, (Action(ActionKind.LOG, f"ignored {event}: drone index must be 0..{m.n_drones - 1}"),)

    # EMERGENCY from any state; nothing but a reset leaves it.
    if k is EventKind.EMERGENCY_REQUEST:
        if s is SwarmState.EMERGENCY:
            return _ignored(m, event, "already stopped")
        return _emergency(m, event, now_s)

    # Proximity is remembered in every state (so a session can start later, or the grace timer run).
    if k is EventKind.PROXIMITY_ENTER:
        m = replace(m, proximity=True, left_at_s=None, armed=m.armed or not m.proximity)
    elif k is EventKind.PROXIMITY_LEAVE:
        m = replace(m, proximity=False, armed=False,
                    left_at_s=(now_s if m.proximity or m.left_at_s is None else m.left_at_s))
    elif k is EventKind.MOCAP_STALE:
        m = replace(m, mocap_ok=False)
    elif k is EventKind.MOCAP_FRESH:
        m = replace(m, mocap_ok=True)
    elif k is EventKind.LINK_LOST:
        m = replace(m, down=m.down | {event.drone})
    elif k is EventKind.BATTERY_CRITICAL:
        # A drone with a spent battery sits the next sessions out until its link comes back (a battery swap
        # is a power cycle: the link goes and comes back).
        m = replace(m, down=m.down | {event.drone})
    elif k is EventKind.LINK_UP:
        if event.drone not in m.down:
            return _stay(m)
        m = replace(m, down=m.down - {event.drone})
        # Its link went while it was out of reach: whatever was sent meanwhile (the swarm's land, its own
        # land, the emergency stop) may have missed it, and nothing streams to it now. Send it again.
        if m.state is SwarmState.EMERGENCY:
            return _stay(m, Action(ActionKind.EMERGENCY_STOP, f"{event}: stopping it too"))
        if m.state is SwarmState.LAND or (m.state in FLYING and event.drone not in m.active):
            return _stay(m, Action(ActionKind.LAND_DRONE, f"{event}: landing it (out of the swarm)",
                                   drone=event.drone),
                         Action(ActionKind.LOG, f"{event}: drone takes part in the next session"))
        return _stay(m, Action(ActionKind.LOG, f"{event}: drone takes part in the next session"))

    if s is SwarmState.EMERGENCY:
        if k is EventKind.RESET_REQUEST:
            return _go(m, SwarmState.IDLE, event, now_s, Action(ActionKind.LOG, "emergency reset"),
                       armed=False, active=frozenset(range(m.n_drones)))
        if k in (EventKind.TICK, EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE,
                 EventKind.MOCAP_STALE, EventKind.MOCAP_FRESH, EventKind.LANDED):
            return _stay(m)
        return _ignored(m, event, "motors are stopped; reset first")

    if k is EventKind.RESET_REQUEST:
        return _ignored(m, event, "reset only leaves EMERGENCY")

    if s is SwarmState.IDLE:
        if k is EventKind.TAKEOFF_REQUEST:
            return _start_session(m, event, now_s, forced=True)
        if k in (EventKind.PROXIMITY_ENTER, EventKind.MOCAP_FRESH) and m.armed and m.proximity:
            return _start_session(m, event, now_s, forced=False)
        if k in (EventKind.TICK, EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE,
                 EventKind.MOCAP_STALE, EventKind.MOCAP_FRESH, EventKind.LANDED):
            return _stay(m)
        if k in DRONE_EVENTS:
            return _stay(m, Action(ActionKind.LOG, f"{event} while on the ground"))
        return _ignored(m, event, "nothing is flying")

    if s is SwarmState.LAND:
        if k is EventKind.LANDED:
            return _go(m, SwarmState.IDLE, event, now_s, Action(ActionKind.LOG, "all drones landed"),
                       armed=False, active=frozenset(range(m.n_drones)))
        if k is EventKind.TICK and now_s - m.since_s > params.land_timeout_s:
            return _go(m, SwarmState.IDLE, event, now_s,
                       Action(ActionKind.EMERGENCY_STOP, f"land did not finish in {params.land_timeout_s:g} s"),
                       armed=False, active=frozenset(range(m.n_drones)))
        if k in (EventKind.TICK, EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE,
                 EventKind.MOCAP_STALE, EventKind.MOCAP_FRESH):
            return _stay(m)
        if k is EventKind.LINK_LOST and event.drone in m.active:
            # Out of the swarm: the others' clearing before the land treats it as an obstacle, not a member.
            return _stay(m, Action(ActionKind.LOG, f"{event} while landing"), active=m.active - {event.drone})
        if k in DRONE_EVENTS:
            return _stay(m, Action(ActionKind.LOG, f"{event} while landing"))
        return _ignored(m, event, "landing")

    # From here on the swarm is flying: TAKEOFF, APPROACH, FOLLOW or HOLD.
    assert s in FLYING, s
    if k is EventKind.LAND_REQUEST:
        return _land(m, event, now_s, str(event))
    if k is EventKind.LINK_LOST:
        if event.drone not in m.active:
            return _stay(m, Action(ActionKind.LOG, f"{event}: that drone is already out of the swarm"))
        if params.link_loss == "land_drone":
            return _drop(m, event, now_s, "link lost")
        # The lost drone leaves the swarm too: nothing can reach it, so the land does not wait for it.
        return _land(m, event, now_s, f"{event}: landing the swarm", active=m.active - {event.drone})
    if k is EventKind.BATTERY_LOW:
        return _stay(m, Action(ActionKind.LOG, str(event)))
    if k is EventKind.BATTERY_CRITICAL:
        if event.drone not in m.active:
            return _ignored(m, event, "that drone is already out of the swarm")
        return _drop(m, event, now_s, "battery critical")
    if k is EventKind.TAKEOFF_REQUEST:
        return _ignored(m, event, "already flying")
    if k is EventKind.LANDED:
        return _ignored(m, event, "flying")

    # The session ends when proximity has been gone for the grace period (not in a forced session).
    if (not m.forced and not m.proximity and m.left_at_s is not None
            and now_s - m.left_at_s >= params.grace_s):
        return _land(m, event, now_s, f"proximity gone for {now_s - m.left_at_s:.2f} s")

    if k is EventKind.MOCAP_STALE:
        if s is SwarmState.HOLD:
            return _stay(m)
        resume = SwarmState.TAKEOFF if s is SwarmState.TAKEOFF else SwarmState.APPROACH
        return _go(m, SwarmState.HOLD, event, now_s, Action(ActionKind.HOVER, str(event)), resume=resume)

    if s is SwarmState.HOLD:
        if k is EventKind.MOCAP_FRESH:
            # Back to APPROACH rather than FOLLOW: the hand may be far from where it was when mocap went.
            target = m.resume or SwarmState.APPROACH
            act = ActionKind.TAKEOFF if target is SwarmState.TAKEOFF else ActionKind.START_APPROACH
            return _go(m, target, event, now_s, Action(act, "mocap fresh again"), resume=None)
        if k is EventKind.TICK and now_s - m.since_s >= params.hold_timeout_s:
            return _land(m, event, now_s, f"mocap stale for {params.hold_timeout_s:g} s")
        if k in (EventKind.TICK, EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE):
            return _stay(m)
        return _ignored(m, event, "holding until mocap is fresh")

    if k is EventKind.MOCAP_FRESH:
        return _stay(m)

    if s is SwarmState.TAKEOFF:
        if k is EventKind.TAKEOFF_DONE:
            return _go(m, SwarmState.APPROACH, event, now_s, Action(ActionKind.START_APPROACH, str(event)))
        if k is EventKind.TICK and now_s - m.since_s > params.takeoff_timeout_s:
            return _land(m, event, now_s, f"takeoff did not finish in {params.takeoff_timeout_s:g} s")
    elif s is SwarmState.APPROACH:
        if k is EventKind.APPROACH_DONE:
            return _go(m, SwarmState.FOLLOW, event, now_s, Action(ActionKind.START_FOLLOW, str(event)))
        if k is EventKind.TICK and now_s - m.since_s > params.approach_timeout_s:
            return _go(m, SwarmState.FOLLOW, event, now_s,
                       Action(ActionKind.START_FOLLOW,
                              f"approach did not arrive in {params.approach_timeout_s:g} s; following anyway"))

    if k in (EventKind.TICK, EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE):
        return _stay(m)
    return _ignored(m, event)


def run(m: Machine, events, params: MachineParams = MachineParams()):
    """Feed a sequence of (now_s, Event); returns the final machine and the list of (now_s, from, to, actions).
    Convenience for tests and replay."""
    log = []
    for now_s, ev in events:
        before = m.state
        m, acts = step(m, ev, now_s, params)
        log.append((now_s, before, m.state, acts))
    return m, log
