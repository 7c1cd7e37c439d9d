"""Scripted interaction sessions: the hand's path and the Unity side (proximity, contact) on one script clock.

Pure: a ``ScriptedSession`` answers "where is the hand at script time t" and "which Unity events fall in (t0, t1]";
the hand source node (``nodes/hand_source``) runs the clock and publishes. So a whole session runs with no
Unity: approach an object (proximity on), touch surfaces while moving forward, backward, right and left
(contact begin/end with the surface and the direction), leave (proximity off).

The script clock can wait at a *barrier* for the swarm to reach a state (``wait_for``): the script's touches
only make sense once the drones follow, and how long takeoff and approach take depends on the machine, not
on the script. ``ScriptClock.advance`` stops the clock at a barrier until the swarm state matches or the
barrier's timeout passes (then it goes on and says so).

Frames: world, metres; forward is +x, left +y, right −y (docs/haptics.md "The pattern model").
"""
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from dandelion.core.motion_profile import along, rest_to_rest
from dandelion.sim.hand import Circle, square

BEGIN, END = 0, 1      # dandelion/Contact.BEGIN / END
DIRECTIONS = {"forward": (1.0, 0.0, 0.0), "backward": (-1.0, 0.0, 0.0),
              "left": (0.0, 1.0, 0.0), "right": (0.0, -1.0, 0.0)}


@dataclass(frozen=True)
class UnityEvent:
    """What Unity would send at script time t_s: proximity (value) or a contact (event, surface, direction)."""
    t_s: float
    kind: str                      # "proximity" | "contact" | "hand_dropout" (mocap of the hand stops) | "hand_back"
    value: bool = False            # proximity on/off
    event: int = BEGIN             # contact BEGIN/END
    surface: str = ""
    direction: str = ""
    fingers: Tuple[str, ...] = ()


@dataclass(frozen=True)
class Barrier:
    t_s: float                     # script time at which the clock waits
    state: str                     # swarm state name to wait for
    timeout_s: float               # wall of the wait (in the caller's time), then the clock goes on
    hand: str = ""                 # whose session's state ("" = the swarm's, i.e. the default hand's)


@dataclass
class _Move:
    t0: float
    dur: float
    a: np.ndarray
    b: np.ndarray
    dist: float
    accel: float
    v_peak: float

    def sample(self, t: float) -> Tuple[np.ndarray, np.ndarray]:
        s, v = along(t, self.dist, self.accel, self.v_peak, self.dur)
        u = (self.b - self.a) / self.dist
        return self.a + u * s, u * v


@dataclass
class ScriptedSession:
    name: str
    start: np.ndarray
    moves: List[_Move] = field(default_factory=list)
    events: List[UnityEvent] = field(default_factory=list)
    barriers: List[Barrier] = field(default_factory=list)
    duration_s: float = 0.0
    follower: object = None        # an optional trajectory (Path/Circle) started at follower_t0_s
    follower_t0_s: float = 0.0

    def hand(self, t_s: float) -> Tuple[np.ndarray, np.ndarray]:
        """Hand (position (3,) m, velocity (3,) m/s) at script time t_s."""
        pos, vel = self.start.copy(), np.zeros(3)
        for t0, dur, sample in self._pieces():
            if t_s < t0:
                break
            if t_s >= t0 + dur:
                pos, vel = sample(dur)[0], np.zeros(3)
                continue
            return sample(t_s - t0)
        return pos, vel

    def _pieces(self):
        """The hand's motion as (t0, duration, sample(t into the piece) -> (pos, vel)), in time order."""
        out = [(m.t0, m.dur, m.sample) for m in self.moves]
        if self.follower is not None:
            out.append((self.follower_t0_s, self.follower.duration_s, self.follower.sample))
        return sorted(out, key=lambda p: p[0])

    def events_between(self, t0_s: float, t1_s: float) -> List[UnityEvent]:
        """Events with t0_s < t_s <= t1_s, in order (an event at exactly t=0 is in (-inf, 0])."""
        return [e for e in self.events if t0_s < e.t_s <= t1_s]

    def hand_visible(self, t_s: float) -> bool:
        """False inside a scripted hand-mocap dropout."""
        visible = True
        for e in self.events:
            if e.t_s > t_s:
                break
            if e.kind == "hand_dropout":
                visible = False
            elif e.kind == "hand_back":
                visible = True
        return visible


class SessionBuilder:
    """Builds a session step by step on its script clock (each step starts where the previous one ended)."""

    def __init__(self, name: str, start=(-0.8, 0.0, 0.7)):
        self.s = ScriptedSession(name=name, start=np.asarray(start, float))
        self.t = 0.0
        self.pos = self.s.start.copy()

    def rest(self, duration_s: float) -> "SessionBuilder":
        self.t += float(duration_s)
        return self

    def move(self, delta_m, accel_m_s2: float = 0.6, v_max_m_s: float = 0.2) -> "SessionBuilder":
        b = self.pos + np.asarray(delta_m, float)
        d = float(np.linalg.norm(b - self.pos))
        dur, vp = rest_to_rest(d, accel_m_s2, v_max_m_s)
        if d > 0:
            self.s.moves.append(_Move(self.t, dur, self.pos.copy(), b, d, accel_m_s2, vp))
        self.t += dur
        self.pos = b
        return self

    def move_dir(self, direction: str, distance_m: float, **kw) -> "SessionBuilder":
        return self.move(np.asarray(DIRECTIONS[direction]) * distance_m, **kw)

    def proximity(self, on: bool) -> "SessionBuilder":
        self.s.events.append(UnityEvent(self.t, "proximity", value=bool(on)))
        return self

    def contact(self, event: int, surface: str, direction: str = "", fingers=()) -> "SessionBuilder":
        self.s.events.append(UnityEvent(self.t, "contact", event=event, surface=surface, direction=direction,
                                        fingers=tuple(fingers)))
        return self

    def touch(self, surface: str, direction: str, distance_m: float = 0.15, **kw) -> "SessionBuilder":
        """Touch ``surface`` and slide along ``direction``: contact begin, the move, contact end."""
        self.contact(BEGIN, surface, direction)
        self.move_dir(direction, distance_m, **kw)
        return self.contact(END, surface, direction)

    def hand_dropout(self, duration_s: float) -> "SessionBuilder":
        self.s.events.append(UnityEvent(self.t, "hand_dropout"))
        self.s.events.append(UnityEvent(self.t + duration_s, "hand_back"))
        return self.rest(duration_s)

    def wait_for(self, state: str, timeout_s: float = 30.0, hand: str = "") -> "SessionBuilder":
        self.s.barriers.append(Barrier(self.t, state, float(timeout_s), hand))
        return self

    def follow_trajectory(self, traj) -> "SessionBuilder":
        """Hand over to a trajectory (hand.Path, hand.square, hand.Circle) placed to start at the current point."""
        p0 = traj.position(0.0)
        offset = self.pos - p0
        self.s.follower = _Shifted(traj, offset)
        self.s.follower_t0_s = self.t
        self.t += traj.duration_s
        self.pos = traj.position(traj.duration_s) + offset
        # Later moves start from the trajectory's end.
        return self

    def build(self) -> ScriptedSession:
        self.s.duration_s = self.t
        self.s.events.sort(key=lambda e: e.t_s)
        return self.s


@dataclass
class _Shifted:
    traj: object
    offset: np.ndarray

    @property
    def duration_s(self):
        return self.traj.duration_s

    def sample(self, t_s):
        p, v = self.traj.sample(t_s)
        return p + self.offset, v

    def position(self, t_s):
        return self.sample(t_s)[0]


def _interaction(b: SessionBuilder, distance_m: float) -> SessionBuilder:
    """Touch three surfaces while moving in the four directions (3 textures × 4 directions, the 12 patterns)."""
    return (b.touch("soft", "forward", distance_m).rest(1.0)
             .touch("rigid", "backward", distance_m).rest(1.0)
             .touch("elastic", "right", distance_m).rest(1.0)
             .touch("soft", "left", distance_m).rest(1.0))


def _all_patterns(b: SessionBuilder, distance_m: float) -> SessionBuilder:
    """Every pattern once: each surface touched moving forward, backward, right and left (the hand ends where
    it started)."""
    for surface in ("soft", "elastic", "rigid"):
        for direction in ("forward", "backward", "right", "left"):
            b.touch(surface, direction, distance_m).rest(0.6)
    return b


DEFAULT_OBJECT_M = (-0.5, 0.0, 0.7)   # where the hand meets the object: behind and below the drones' points


def build(name: str, start=DEFAULT_OBJECT_M, follow_timeout_s: float = 40.0, hand: str = "",
          hands: Sequence[str] = ("right", "left"), circle: Optional[Circle] = None) -> ScriptedSession:
    """A named script. ``short``: the rostests' session (~20 s of script after the swarm follows);
    ``demo``: the same, with longer moves; ``patterns``: all 12 (3 surfaces x 4 directions, the Unity-session
    rostest); ``hand_dropout``: the hand's mocap disappears mid-follow for 6 s;
    ``square``: the experiment's square (docs/control.md "Square experiment") with the session around it;
    ``circle``: one lap of a 0.15 m circle at 0.15 m/s from the object, or ``circle`` (a hand.Circle; its
    centre is ignored: the lap starts at the object); ``hold``: the hand stays at the object for ~50 s (the fault-injection tests);
    ``two_hands``: ``hand``'s part of the two-hand session (two_hands())."""
    if name == "two_hands":
        return two_hands(hand or hands[0], hands, start, follow_timeout_s)
    start = np.asarray(start, float)
    approach = np.array([0.3, 0.0, 0.0])
    b = SessionBuilder(name, start - approach)
    # Approach the object: the hand comes 0.3 m closer, then Unity reports proximity.
    b.rest(1.0).move(approach, accel_m_s2=0.6, v_max_m_s=0.3).proximity(True).wait_for("FOLLOW", follow_timeout_s)
    b.rest(1.0)
    if name == "short":
        _interaction(b, 0.12)
    elif name == "demo":
        _interaction(b, 0.2)
    elif name == "patterns":
        _all_patterns(b, 0.2)
    elif name == "hand_dropout":
        b.touch("soft", "forward", 0.12).rest(1.0).hand_dropout(6.0).rest(2.0)
    elif name == "square":
        b.follow_trajectory(experiment_square(start)).rest(1.0)
    elif name == "hold":
        # The hand stays at the object (a slow 2 cm sway) for a long while: tests inject faults meanwhile.
        b.follow_trajectory(Circle(center=start, radius_m=0.02, speed_m_s=0.01, laps=4.0)).rest(1.0)
    elif name == "circle":
        b.follow_trajectory(circle or Circle(center=start, radius_m=0.15, speed_m_s=0.15, laps=1.0)).rest(1.0)
    else:
        raise ValueError(f"unknown session script {name!r}: expected one of {', '.join(SCRIPTS + HAND_SCRIPTS)}")
    # Leave: Unity reports the hand is no longer near the object, the hand withdraws.
    b.proximity(False).move(-approach, accel_m_s2=0.6, v_max_m_s=0.3).rest(5.0)
    return b.build()


SCRIPTS = ("short", "demo", "patterns", "hand_dropout", "square", "circle", "hold")   # one hand
HAND_SCRIPTS = ("two_hands",)    # one part per hand: build(name, hand=...)
HAND_SPACING_M = 0.9     # two_hands: the objects of the two hands are this far apart in y, centred on ``start``


def two_hands(hand: str, hands: Sequence[str] = ("right", "left"), start=DEFAULT_OBJECT_M,
              follow_timeout_s: float = 40.0) -> ScriptedSession:
    """One hand's part of the two-hand session (``hands``: the first and the second hand's names; the first,
    the right hand, meets its object HAND_SPACING_M/2 to the right of ``start``, the second as far to the left).
    Each hand's script runs on its own clock; they meet at barriers on either hand's state:
    the right hand comes, its drones follow, it touches alone; the left hand comes, touches alone; both touch
    at once (each sliding outwards); the right hand leaves while the left stays and touches again; once the
    right hand's drones are down, the left hand leaves."""
    first, second = hands[0], hands[1]
    if hand not in (first, second):
        raise ValueError(f"two_hands: hand must be {first!r} or {second!r}, got {hand!r}")
    start = np.asarray(start, float)
    approach = np.array([0.3, 0.0, 0.0])
    side = np.array([0.0, HAND_SPACING_M / 2, 0.0])
    r = SessionBuilder("two_hands", start - side - approach)
    left = SessionBuilder("two_hands", start + side - approach)

    def span(b, fn):
        t0 = b.t
        fn(b)
        return b.t - t0

    # The right hand comes and touches alone; the left hand waits where it is (its drones on the floor).
    r.rest(1.0).move(approach, accel_m_s2=0.6, v_max_m_s=0.3).proximity(True).wait_for("FOLLOW", follow_timeout_s,
                                                                                       first)
    left.wait_for("FOLLOW", follow_timeout_s, first)
    d = span(r, lambda b: b.rest(1.0).touch("soft", "forward", 0.12).rest(1.0))
    # The left hand comes (the right one stays, followed) and touches alone.
    left.rest(d).move(approach, accel_m_s2=0.6, v_max_m_s=0.3).proximity(True).wait_for("FOLLOW", follow_timeout_s,
                                                                                        second)
    r.wait_for("FOLLOW", follow_timeout_s, second)
    d = span(left, lambda b: b.rest(1.0).touch("rigid", "backward", 0.12).rest(1.0))
    r.rest(d)
    # Both at once, each sliding away from the other.
    r.touch("elastic", "right", 0.12).rest(1.0)
    left.touch("elastic", "left", 0.12).rest(1.0)
    # The right hand leaves; the left stays and touches again while the right hand's drones land.
    r.proximity(False).move(-approach, accel_m_s2=0.6, v_max_m_s=0.3).rest(5.0)
    left.touch("soft", "right", 0.12).rest(1.0).wait_for("IDLE", follow_timeout_s, first).rest(1.0)
    left.proximity(False).move(-approach, accel_m_s2=0.6, v_max_m_s=0.3).rest(5.0)
    return (r if hand == first else left).build()


def experiment_square(start=DEFAULT_OBJECT_M, side_m: float = 0.4, **kw):
    """The experiment's square (docs/control.md "Square experiment") from its first corner ``start``, +x first:
    the path ``experiment.trajectory.SquareTrajectory(start_m=start, lead_in_s=0)`` flies. kw: hand.square's."""
    h = side_m / 2.0
    return square(center=np.asarray(start, float) + [h, h, 0.0], side_m=side_m, start_pause_s=0.0, **kw)


class ScriptClock:
    """The session's clock: advances with the caller's time, but stops at a barrier until the swarm is in the
    barrier's state (or the barrier's timeout passed, counted in the caller's time)."""

    def __init__(self, session: ScriptedSession):
        self.session = session
        self.t_s = 0.0
        self._next = 0               # index of the next barrier
        self._waited_s = 0.0
        self.timed_out: List[Barrier] = []

    @property
    def waiting_for(self) -> Optional[Barrier]:
        if self._next < len(self.session.barriers) and self.t_s >= self.session.barriers[self._next].t_s:
            return self.session.barriers[self._next]
        return None

    def advance(self, dt_s: float, swarm_state="") -> float:
        """Advance by dt_s (s) given the swarm's current state name, or every hand's ({hand: state name}, the
        swarm's own under ""); returns the new script time."""
        remaining = max(0.0, float(dt_s))
        while remaining > 0:
            bars = self.session.barriers
            if self._next < len(bars) and self.t_s >= bars[self._next].t_s:
                bar = bars[self._next]
                state = swarm_state.get(bar.hand, "") if isinstance(swarm_state, dict) else swarm_state
                if state == bar.state:
                    self._next += 1
                    self._waited_s = 0.0
                    continue
                if self._waited_s + remaining >= bar.timeout_s:
                    remaining -= bar.timeout_s - self._waited_s
                    self.timed_out.append(bar)
                    self._next += 1
                    self._waited_s = 0.0
                    continue
                self._waited_s += remaining
                return self.t_s
            stop = bars[self._next].t_s if self._next < len(bars) else float("inf")
            step = min(remaining, stop - self.t_s)
            self.t_s += step
            remaining -= step
        return self.t_s

    @property
    def done(self) -> bool:
        return self.t_s >= self.session.duration_s
