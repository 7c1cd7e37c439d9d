"""Scripted hand trajectories for simulation (pure: time is an argument, nothing reads a clock).

A trajectory maps time since its start ``t_s`` to the hand's position (3,) in the world frame (m) and its
velocity (3,) (m/s); before 0 it rests at its start, after ``duration_s`` at its end. The hand source node
(`nodes/hand_source`) publishes one as the vicon_bridge subject /vicon/hand/hand.

- ``Path``: rest-to-rest moves through waypoints with a trapezoidal speed profile (acceleration a, plateau v;
  ``dandelion.core.motion_profile``)
  and a pause at each waypoint, like a UR arm's moveL (docs/control.md "Square experiment").
- ``square``: the experiment's leader trajectory (side 0.4 m, 1.2 m/s², 0.61 m/s plateau, 1.17 s corner
  pauses, 3 laps), built on ``Path``: the same path as ``experiment.trajectory.SquareTrajectory``.
- ``Circle``: constant speed on a horizontal circle, for an always-moving target.
"""
from dataclasses import dataclass, field
import math
from typing import List, Sequence, Tuple

import numpy as np

from dandelion.core.motion_profile import along, rest_to_rest


@dataclass
class Path:
    """Rest-to-rest moves through ``waypoints`` (K, 3) m, starting with a pause of ``start_pause_s`` at the first
    one and pausing ``pause_s`` after each move. accel_m_s2 and v_max_m_s shape every move."""
    waypoints: Sequence[Sequence[float]]
    accel_m_s2: float = 1.2
    v_max_m_s: float = 0.61
    pause_s: float = 1.17
    start_pause_s: float = 0.0
    _segments: List[tuple] = field(init=False, repr=False)

    def __post_init__(self):
        w = np.array(self.waypoints, dtype=float).reshape(-1, 3)
        if w.shape[0] < 1 or not np.all(np.isfinite(w)):
            raise ValueError(f"hand path: need at least one finite waypoint, got {self.waypoints!r}")
        if not (self.accel_m_s2 > 0 and self.v_max_m_s > 0 and self.pause_s >= 0 and self.start_pause_s >= 0):
            raise ValueError("hand path: accel_m_s2 and v_max_m_s must be > 0, pauses >= 0")
        self.waypoints = w
        segs, t = [], self.start_pause_s
        for a, b in zip(w[:-1], w[1:]):
            d = float(np.linalg.norm(b - a))
            dur, vp = rest_to_rest(d, self.accel_m_s2, self.v_max_m_s)
            segs.append((t, dur, a, b, d, vp))
            t += dur + self.pause_s
        self._segments = segs
        self.duration_s = t

    def sample(self, t_s: float) -> Tuple[np.ndarray, np.ndarray]:
        """(position (3,) m, velocity (3,) m/s) at t_s seconds after the start."""
        pos, vel = self.waypoints[0].copy(), np.zeros(3)
        for t0, dur, a, b, d, vp in self._segments:
            if t_s < t0:
                break
            if d == 0 or t_s >= t0 + dur:
                pos, vel = b.copy(), np.zeros(3)
                continue
            s, v = along(t_s - t0, d, self.accel_m_s2, vp, dur)
            u = (b - a) / d
            return a + u * s, u * v
        return pos, vel

    def position(self, t_s: float) -> np.ndarray:
        return self.sample(t_s)[0]


def square(center=(0.0, 0.0, 0.8), side_m: float = 0.4, laps: int = 3, accel_m_s2: float = 1.2,
           v_max_m_s: float = 0.61, pause_s: float = 1.17, start_pause_s: float = 1.0) -> Path:
    """The square-following experiment's leader (docs/control.md "Square experiment"): starts at the square's
    (−x, −y) corner and goes +x, +y, −x, −y, ``laps`` times, rest-to-rest with a pause at every corner."""
    c = np.asarray(center, float)
    h = side_m / 2.0
    corners = [c + [-h, -h, 0], c + [h, -h, 0], c + [h, h, 0], c + [-h, h, 0]]
    pts = [corners[0]] + [corners[(i + 1) % 4] for _ in range(int(laps)) for i in range(4)]
    return Path(pts, accel_m_s2, v_max_m_s, pause_s, start_pause_s)


@dataclass
class Circle:
    """Constant speed on a horizontal circle of ``radius_m`` around ``center`` for ``laps`` laps
    (period 2πr/speed), ramped in and out over ``ramp_s`` so the speed is continuous at the ends."""
    center: Sequence[float] = (0.0, 0.0, 0.8)
    radius_m: float = 0.2
    speed_m_s: float = 0.2
    laps: float = 2.0
    ramp_s: float = 1.0

    def __post_init__(self):
        if not (self.radius_m > 0 and self.speed_m_s > 0 and self.laps > 0 and self.ramp_s >= 0):
            raise ValueError("hand circle: radius_m, speed_m_s and laps must be > 0, ramp_s >= 0")
        self.center = np.asarray(self.center, float)
        omega = self.speed_m_s / self.radius_m
        self._omega = omega
        # Phase runs at full rate between the ramps; each ramp (linear speed change) covers half its time.
        self._full_s = 2 * math.pi * self.laps / omega - self.ramp_s
        if self._full_s < 0:
            raise ValueError("hand circle: ramp_s too long for the number of laps")
        self.duration_s = self._full_s + 2 * self.ramp_s

    def _phase(self, t: float) -> Tuple[float, float]:
        w, r, f = self._omega, self.ramp_s, self._full_s
        t = min(max(t, 0.0), self.duration_s)
        if r > 0 and t < r:
            return 0.5 * w * t * t / r, w * t / r
        if t <= r + f:
            return 0.5 * w * r + w * (t - r), w
        tr = self.duration_s - t
        total = w * r + w * f
        return total - 0.5 * w * tr * tr / r, w * tr / r

    def sample(self, t_s: float) -> Tuple[np.ndarray, np.ndarray]:
        ph, w = self._phase(t_s)
        r = self.radius_m
        pos = self.center + r * np.array([math.cos(ph) - 1.0, math.sin(ph), 0.0])   # starts at center
        vel = r * w * np.array([-math.sin(ph), math.cos(ph), 0.0])
        return pos, vel

    def position(self, t_s: float) -> np.ndarray:
        return self.sample(t_s)[0]
