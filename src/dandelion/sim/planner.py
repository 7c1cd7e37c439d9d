"""The firmware's high-level commander planner (crazyflie-firmware planner.c / pptraj.c), time injected.

Every takeoff, land and go_to is one 7th-order polynomial piece per axis (x, y, z, yaw) that starts from
the current setpoint (position, velocity, acceleration, zero jerk) and ends at the goal at rest (zero
velocity, acceleration and jerk). From rest this is ``p0 + (p1 - p0) s(τ)``, τ = t/T, with
``s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`` (docs/crtp.md), peak speed 2.1875·D/T.
go_to with ``linear`` interpolates linearly instead. Positions in m (world frame), yaw in rad, time in s.
"""
from dataclasses import dataclass
from enum import Enum
import math

import numpy as np

_K = np.arange(8)


def smooth_step(tau):
    """s(τ) of the firmware's rest-to-rest 7th-order piece; τ clipped to [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return 35 * t ** 4 - 84 * t ** 5 + 70 * t ** 6 - 20 * t ** 7


def seventh_order_coeffs(p0, v0, a0, p1, duration_s):
    """Coefficients c[0..7] (per column) of p(t) = Σ c_k t^k with p(0)=p0, p'(0)=v0, p''(0)=a0,
    p'''(0)=0 and p(T)=p1, p'(T)=p''(T)=p'''(T)=0. Arrays of shape (D,) give (8, D)."""
    p0, v0, a0, p1 = (np.atleast_1d(np.asarray(x, float)) for x in (p0, v0, a0, p1))
    T = float(duration_s)
    c = np.zeros((8, p0.size))
    c[0], c[1], c[2] = p0, v0, a0 / 2.0
    # Remaining unknowns c4..c7 from the four end conditions.
    A = np.array([[T ** k * 1.0 for k in range(4, 8)],
                  [k * T ** (k - 1) for k in range(4, 8)],
                  [k * (k - 1) * T ** (k - 2) for k in range(4, 8)],
                  [k * (k - 1) * (k - 2) * T ** (k - 3) for k in range(4, 8)]])
    known_p = c[0] + c[1] * T + c[2] * T ** 2
    known_v = c[1] + 2 * c[2] * T
    known_a = 2 * c[2]
    b = np.stack([p1 - known_p, -known_v, -known_a, np.zeros_like(p0)])
    c[4:] = np.linalg.solve(A, b)
    return c


def eval_poly(c, t):
    """(position, velocity, acceleration) of polynomial coefficients c (8, D) at time t."""
    tp = t ** _K
    pos = tp @ c
    vel = (_K[1:] * tp[:-1]) @ c[1:]
    acc = (_K[2:] * (_K[2:] - 1) * tp[:-2]) @ c[2:]
    return pos, vel, acc


class _Horner:
    """Fast scalar evaluation of (8, D) coefficients: plain-float Horner, no numpy per call (the
    planner is evaluated for every drone at 100 Hz)."""

    def __init__(self, c):
        c = np.asarray(c, float)
        self.p = [c[::-1, d].tolist() for d in range(c.shape[1])]
        dc = c[1:] * _K[1:, None]
        self.v = [dc[::-1, d].tolist() for d in range(c.shape[1])]
        ddc = c[2:] * (_K[2:] * (_K[2:] - 1))[:, None]
        self.a = [ddc[::-1, d].tolist() for d in range(c.shape[1])]

    @staticmethod
    def _h(coeffs, t):
        r = 0.0
        for x in coeffs:
            r = r * t + x
        return r

    def __call__(self, t):
        h = self._h
        return ([h(q, t) for q in self.p], [h(q, t) for q in self.v], [h(q, t) for q in self.a])


class PlannerState(str, Enum):
    IDLE = "idle"
    FLYING = "flying"
    LANDING = "landing"


@dataclass
class Goal:
    """The planner's current setpoint: position (3,), velocity (3,), acceleration (3,) and yaw (rad)."""
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float


class Planner:
    """One drone's high-level planner. ``evaluate(now)`` gives the current goal or None when idle."""

    def __init__(self):
        self.state = PlannerState.IDLE
        self._t0 = 0.0
        self._T = 0.0
        self._c = None          # (8, 4): x, y, z, yaw
        self._linear = None     # (start (4,), end (4,)) for linear go_to
        self._is_trajectory = False

    def stop(self):
        self.state = PlannerState.IDLE
        self._c = None
        self._linear = None

    def is_idle(self) -> bool:
        return self.state is PlannerState.IDLE

    def finished(self, now: float) -> bool:
        return self.state is not PlannerState.IDLE and now >= self._t0 + self._T

    def evaluate(self, now: float):
        if self.state is PlannerState.IDLE:
            return None
        t = max(now - self._t0, 0.0)
        if not self._is_trajectory:       # a trajectory itself holds its end at rest; a piece stops at T
            t = min(t, self._T)
        if self._linear is not None:
            start, end = self._linear
            f = t / self._T if self._T > 0 else 1.0
            p = start + (end - start) * f
            v = (end - start) / self._T if (self._T > 0 and now < self._t0 + self._T) else np.zeros(4)
            return Goal(p[:3].copy(), v[:3].copy(), np.zeros(3), float(p[3]))
        p, v, a = self._fast(t)
        return Goal(np.array(p[:3]), np.array(v[:3]), np.array(a[:3]), p[3])

    def _plan(self, now, start: Goal, end_pos, end_yaw, duration_s, state, linear=False):
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"planner: duration must be a positive number of seconds, got {duration_s!r}")
        end_pos = np.asarray(end_pos, float).reshape(3)
        if not (np.all(np.isfinite(end_pos)) and math.isfinite(end_yaw)):
            raise ValueError(f"planner: goal must be finite, got {end_pos.tolist()} yaw {end_yaw!r}")
        # Yaw goes the short way round, as the firmware's shortest-signed-angle does.
        dyaw = math.atan2(math.sin(end_yaw - start.yaw), math.cos(end_yaw - start.yaw))
        p0 = np.append(start.pos, start.yaw)
        p1 = np.append(end_pos, start.yaw + dyaw)
        self._t0, self._T, self.state = float(now), float(duration_s), state
        self._is_trajectory = False
        if linear:
            self._c, self._linear = None, (p0, p1)
        else:
            v0 = np.append(start.vel, 0.0)
            a0 = np.append(start.acc, 0.0)
            self._c, self._linear = seventh_order_coeffs(p0, v0, a0, p1, duration_s), None
            self._fast = _Horner(self._c)

    def _start(self, now, estimate: Goal) -> Goal:
        """Start from the current goal if a plan is running, else from the state estimate at rest."""
        g = self.evaluate(now)
        if g is not None:
            return g
        return Goal(np.asarray(estimate.pos, float).copy(), np.zeros(3), np.zeros(3), float(estimate.yaw))

    def takeoff(self, now, estimate: Goal, height_m, yaw_rad, duration_s):
        s = self._start(now, estimate)
        s = Goal(s.pos, np.zeros(3), np.zeros(3), s.yaw)  # takeoff plans from hover (plan_takeoff)
        self._plan(now, s, [s.pos[0], s.pos[1], height_m], s.yaw if yaw_rad is None else yaw_rad,
                   duration_s, PlannerState.FLYING)

    def land(self, now, estimate: Goal, height_m, yaw_rad, duration_s):
        s = self._start(now, estimate)
        s = Goal(s.pos, np.zeros(3), np.zeros(3), s.yaw)
        self._plan(now, s, [s.pos[0], s.pos[1], height_m], s.yaw if yaw_rad is None else yaw_rad,
                   duration_s, PlannerState.LANDING)

    def start_trajectory(self, now, trajectory):
        """Fly a trajectory (trajectory.Piecewise, already shifted/rotated), starting now."""
        self._t0, self._T, self.state = float(now), float(trajectory.duration), PlannerState.FLYING
        self._c, self._linear = trajectory, None
        self._fast = trajectory
        self._is_trajectory = True

    def go_to(self, now, estimate: Goal, pos, yaw_rad, duration_s, relative=False, linear=False):
        s = self._start(now, estimate)
        target = np.asarray(pos, float).reshape(3)
        yaw = float(yaw_rad)
        if relative:
            target = s.pos + target
            yaw = s.yaw + yaw
        self._plan(now, s, target, yaw, duration_s, PlannerState.FLYING, linear=linear)
