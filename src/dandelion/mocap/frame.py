"""A motion-capture frame and the rules that turn it into poses a node may publish.

A frame is what one waitForNextFrame() gave: the host time it arrived and every rigid body the system
reported, each as name, position (m) and orientation quaternion (x, y, z, w). ``validate`` keeps the bodies
that can go to the controllers and says why it dropped the others: a non-finite value (NaN is how several
systems mark an occluded body), a quaternion that is not a unit one (an all-zero quaternion is the other
common occlusion mark), or a name that cannot be a ROS topic. ``Presence`` follows which bodies come and go;
``WarnThrottle`` keeps a body that stays occluded from flooding the log.
"""
import math
import re
from dataclasses import dataclass

# A ROS graph-name token: vicon_bridge's /vicon/<subject>/<subject> needs the subject to be one.
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
QUATERNION_NORM_TOLERANCE = 0.05


@dataclass(frozen=True)
class Body:
    """One rigid body as the mocap system reported it: position (x, y, z) in m, quaternion (x, y, z, w)."""
    name: str
    position: tuple
    quaternion: tuple


@dataclass(frozen=True)
class Frame:
    """The rigid bodies of one frame and the host time (s, time.time()) at which the frame arrived."""
    t_s: float
    bodies: tuple


def pose_problem(position, quaternion) -> str:
    """'' when position (x, y, z) and quaternion (x, y, z, w) are usable, else what is wrong: a non-finite
    value, or a quaternion whose norm is off by more than 5 %."""
    values = tuple(position) + tuple(quaternion)
    if len(values) != 7:
        return f"expected 3 position and 4 quaternion values, got {len(tuple(position))} and {len(tuple(quaternion))}"
    if not all(math.isfinite(v) for v in values):
        return "non-finite value in pose"
    norm = math.sqrt(sum(v * v for v in quaternion))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return f"quaternion norm {norm:.3f} is not 1"
    return ""


def name_problem(name) -> str:
    """'' when ``name`` can be a vicon_bridge subject (/vicon/<name>/<name>), else why not."""
    if not isinstance(name, str) or not _NAME_RE.match(name):
        return "not a valid ROS name (a letter, then letters, digits or _)"
    return ""


def validate(frame: Frame):
    """(poses, rejected): the bodies of ``frame`` that may be published, with their quaternion normalised,
    in the frame's order; and (name, reason) for every body dropped. A name reported twice keeps the first."""
    poses, rejected, seen = [], [], set()
    for b in frame.bodies:
        problem = name_problem(b.name) or pose_problem(b.position, b.quaternion)
        if not problem and b.name in seen:
            problem = "reported twice in one frame"
        if problem:
            rejected.append((str(b.name), problem))
            continue
        seen.add(b.name)
        q = tuple(float(v) for v in b.quaternion)
        n = math.sqrt(sum(v * v for v in q))
        poses.append(Body(b.name, tuple(float(v) for v in b.position), tuple(v / n for v in q)))
    return poses, rejected


class Presence:
    """Which bodies are being published: update() with a frame's published names returns (appeared, vanished)
    since the previous frame, each sorted. forget() empties it (a new connection starts from nothing)."""

    def __init__(self):
        self.names = frozenset()

    def update(self, names):
        names = frozenset(names)
        appeared, vanished = sorted(names - self.names), sorted(self.names - names)
        self.names = names
        return appeared, vanished

    def forget(self):
        self.names = frozenset()


class WarnThrottle:
    """At most one message per key every period_s of ``clock()`` time. allow(key) returns None (stay quiet)
    or the number of messages for that key that were suppressed since the last one allowed."""

    def __init__(self, period_s: float, clock):
        self.period_s, self.clock = float(period_s), clock
        self._last, self._suppressed = {}, {}

    def allow(self, key):
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return None
        self._last[key] = now
        return self._suppressed.pop(key, 0)


class RateCap:
    """Publish at most rate_hz frames a second (0: every frame). admit(t_s) is True for a frame at least
    three quarters of a period after the last admitted one, so a 300 Hz system capped at 100 Hz keeps every
    third frame even with jitter in the arrival times."""

    def __init__(self, rate_hz: float):
        self.min_interval_s = 0.75 / rate_hz if rate_hz > 0 else 0.0
        self._last = None

    def admit(self, t_s: float) -> bool:
        if self.min_interval_s and self._last is not None and t_s - self._last < self.min_interval_s:
            return False
        self._last = t_s
        return True
