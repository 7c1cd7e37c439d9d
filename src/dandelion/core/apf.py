"""Artificial potential field (docs/control.md "Potential field"): the approach phase, and a follow controller
for comparison.

Velocity command per drone at point p,
    v = k_att (goal − p) + Σ_obstacles k_rep (1/d² − 1/R²) (p − p_obs)/d      for obstacles with d < R,
obstacles being the other drones and the hand; |v| ≤ v_max; the velocity is integrated into the setpoint.
The field is evaluated at the integrated setpoints (the drones' virtual positions), which keeps the output
smooth under mocap noise; the setpoint is kept on a leash (ApfParams.leash_m) around the measured drone.
"""
import numpy as np

from dandelion.core.params import ApfParams
from dandelion.core.setpoint import SetpointMode, Setpoints


def apf_velocity(points, goals, obstacles, params: ApfParams, exclude_self=True) -> np.ndarray:
    """(N, 3) velocity (m/s) at points (N, 3) toward goals (N, 3), repelled by obstacles (M, 3).

    With exclude_self, obstacles[:N] are taken to be the points themselves (drone i does not repel itself)."""
    p = np.asarray(points, float).reshape(-1, 3)
    v = params.k_att_1_s * (np.asarray(goals, float).reshape(-1, 3) - p)
    obs = np.asarray(obstacles, float).reshape(-1, 3)
    if obs.size and params.k_rep > 0:
        diff = p[:, None, :] - obs[None, :, :]                  # (N, M, 3)
        d = np.sqrt((diff * diff).sum(axis=2))                  # = np.linalg.norm(diff, axis=2)
        if exclude_self:
            n, m = min(p.shape[0], obs.shape[0]), obs.shape[0]
            d.reshape(-1)[0:n * (m + 1):m + 1] = np.inf          # the diagonal d[i, i], i < n
        d = np.fmin(d, np.inf)                                  # NaN → inf (fmin ignores NaN)
        near = d < params.radius_m
        # Nothing within the radius (the usual case while following): the repulsion sum is zero.
        if near.any():
            dd = np.maximum(d, 1e-3)                               # coincident points: bounded, not inf
            mag = np.where(near, params.k_rep * (1.0 / dd ** 2 - 1.0 / params.radius_m ** 2), 0.0)
            unit = np.where(near[..., None], diff / dd[..., None], 0.0)
            # Coincident points have no direction: push them apart along a fixed axis, by index.
            coincident = near & (d < 1e-6)
            if np.any(coincident):
                i, j = np.nonzero(coincident)
                unit[i, j] = np.where((i < j)[:, None], [[0.0, 1.0, 0.0]], [[0.0, -1.0, 0.0]])
            v = v + np.einsum("nm,nmk->nk", mag, unit)
    speed = np.sqrt((v * v).sum(axis=1, keepdims=True))           # = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, params.v_max_m_s / np.maximum(speed, 1e-12))


class ApfApproach:
    """Approach phase: from where the drones are to their goals (points above the fingers), avoiding each
    other and the hand. ``step`` integrates the field for dt_s and returns the setpoints (full state: position
    plus the field velocity as feed-forward; the acceleration feed-forward is zero)."""

    def __init__(self, params: ApfParams = ApfParams(), mode: SetpointMode = SetpointMode.FULL_STATE):
        self.params = params.apf if hasattr(params, "apf") else params
        self.mode = SetpointMode.parse(mode)
        self._sp = None

    def reset(self, drone_pos=None):
        self._sp = None if drone_pos is None else np.array(drone_pos, float).reshape(-1, 3).copy()

    def step(self, now_s, drone_pos, goals, hand_pos, dt_s) -> Setpoints:
        drone_pos = np.asarray(drone_pos, float).reshape(-1, 3)
        goals = np.asarray(goals, float).reshape(-1, 3)
        n = drone_pos.shape[0]
        if self._sp is None or self._sp.shape[0] != n:
            self._sp = np.where(np.isfinite(drone_pos), drone_pos, np.nan)
        # A drone without a finite pose or setpoint restarts from its pose; without either it stays NaN
        # (the safety filter then holds its last good setpoint).
        bad = ~np.all(np.isfinite(self._sp), axis=1)
        self._sp[bad] = drone_pos[bad]
        hand = np.asarray(hand_pos, float).reshape(-1, 3)
        obstacles = np.vstack([self._sp, hand[np.all(np.isfinite(hand), axis=1)]])
        g = np.where(np.isfinite(goals), goals, self._sp)
        v = apf_velocity(self._sp, g, obstacles, self.params)
        v = np.where(np.isfinite(v), v, 0.0)
        dt = float(dt_s) if np.isfinite(dt_s) and dt_s > 0 else 0.0
        sp = self._sp + v * dt
        # Leash: never let the setpoint run further than leash_m from the measured drone.
        ok = np.all(np.isfinite(drone_pos), axis=1)
        off = sp - drone_pos
        dist = np.linalg.norm(off, axis=1, keepdims=True)
        scale = np.minimum(1.0, self.params.leash_m / np.maximum(dist, 1e-12))
        sp = np.where(ok[:, None], drone_pos + off * scale, sp)
        self._sp = sp
        return Setpoints(sp.copy(), velocity=v, mode=self.mode)

    @staticmethod
    def arrived(drone_pos, goals, tol_m) -> np.ndarray:
        """(N,) bool: within tol_m (m) of the goal; a non-finite pose or goal has not arrived."""
        d = np.linalg.norm(np.asarray(drone_pos, float).reshape(-1, 3) - np.asarray(goals, float).reshape(-1, 3),
                           axis=1)
        return np.where(np.isfinite(d), d <= tol_m, False)
