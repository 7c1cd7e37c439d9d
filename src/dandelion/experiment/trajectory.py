"""The leader of the square-following experiment (docs/control.md "Square experiment"; paper §IV.A).

A UR3 end effector on a square of side 0.4 m in the horizontal plane: each side a rest-to-rest move with the
UR default tool acceleration (1.2 m/s²) up to a plateau of ~0.61 m/s, then a pause of ~1.17 s at the corner;
3 laps, counter-clockwise from the start corner (+x, +y, −x, −y). Positions in m, world frame.
"""
from dataclasses import dataclass
import numpy as np

from dandelion.core.motion_profile import along, rest_to_rest


@dataclass(frozen=True)
class SquareTrajectory:
    side_m: float = 0.4
    accel_m_s2: float = 1.2
    plateau_m_s: float = 0.61
    pause_s: float = 1.17
    laps: int = 3
    start_m: tuple = (0.0, 0.0, 1.0)
    lead_in_s: float = 0.2      # at rest before the first move (the velocity estimator has a history)

    def __post_init__(self):
        for k in ("side_m", "accel_m_s2", "plateau_m_s"):
            if not getattr(self, k) > 0:
                raise ValueError(f"square trajectory: {k} must be > 0")
        if self.laps < 1 or self.pause_s < 0 or self.lead_in_s < 0:
            raise ValueError("square trajectory: laps >= 1, pause_s >= 0, lead_in_s >= 0")

    @property
    def move_s(self) -> float:
        """Duration of one rest-to-rest side (trapezoid, or triangle when the plateau is not reached)."""
        return rest_to_rest(self.side_m, self.accel_m_s2, self.plateau_m_s)[0]

    @property
    def duration_s(self) -> float:
        return self.lead_in_s + 4 * self.laps * (self.move_s + self.pause_s)

    def _along(self, tau):
        """Distance (m) and speed (m/s) along a side at time tau (s) into its move."""
        duration_s, peak = rest_to_rest(self.side_m, self.accel_m_s2, self.plateau_m_s)
        return along(np.asarray(tau, float), self.side_m, self.accel_m_s2, peak, duration_s)

    def sample(self, t_s):
        """(position (T, 3), velocity (T, 3)) at times t_s (T,) s."""
        t = np.atleast_1d(np.asarray(t_s, float)) - self.lead_in_s
        seg = self.move_s + self.pause_s
        k = np.clip(np.floor(t / seg), 0, 4 * self.laps - 1).astype(int)
        tau = np.where(t < 0, 0.0, t - k * seg)
        s, sp = self._along(tau)
        s = np.where(t < 0, 0.0, s)
        sp = np.where(t < 0, 0.0, sp)
        dirs = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
        corners = np.cumsum(np.vstack([[0, 0], dirs[:3]]), axis=0) * self.side_m   # start of each side
        side = k % 4
        xy = corners[side] + dirs[side] * s[:, None]
        vxy = dirs[side] * sp[:, None]
        pos = np.column_stack([xy, np.zeros(len(t))]) + np.asarray(self.start_m)
        vel = np.column_stack([vxy, np.zeros(len(t))])
        return pos, vel
