"""Setpoints: what every controller produces and the safety filter, the drivers and the sim consume.

Arrays are (N, 3) in the world frame: position in m, velocity in m/s, acceleration in m/s².
"""
from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class SetpointMode(str, Enum):
    """POSITION: only the position is sent (the drone's own loop brings v_ref = 0, docs/control.md "Drone model").
    FULL_STATE: position plus velocity and acceleration feed-forward (cflib send_full_state_setpoint)."""
    POSITION = "position"
    FULL_STATE = "full_state"

    @classmethod
    def parse(cls, value) -> "SetpointMode":
        if isinstance(value, cls):
            return value
        key = str(value).strip().lower().replace("-", "_")
        for m in cls:
            if m.value == key:
                return m
        raise ValueError(f"unknown setpoint mode {value!r}: expected one of {[m.value for m in cls]}")


@dataclass
class Setpoints:
    position: np.ndarray
    velocity: np.ndarray = None
    acceleration: np.ndarray = None
    mode: SetpointMode = SetpointMode.POSITION
    yaw_deg: np.ndarray = field(default=None)

    def __post_init__(self):
        self.position = np.array(self.position, dtype=float).reshape(-1, 3)
        n = self.position.shape[0]
        self.velocity = np.zeros((n, 3)) if self.velocity is None else np.array(self.velocity, float).reshape(n, 3)
        self.acceleration = (np.zeros((n, 3)) if self.acceleration is None
                             else np.array(self.acceleration, float).reshape(n, 3))
        self.yaw_deg = np.zeros(n) if self.yaw_deg is None else np.array(self.yaw_deg, float).reshape(n)
        self.mode = SetpointMode.parse(self.mode)

    @classmethod
    def _owned(cls, position, velocity, acceleration, mode, yaw_deg) -> "Setpoints":
        """Internal fast constructor for the control loop: the arrays are taken as they are (float (N, 3),
        (N, 3), (N, 3), (N,), freshly made and not shared with anyone) and mode is a SetpointMode, so the
        copies and checks of __post_init__ are skipped."""
        sp = object.__new__(cls)
        sp.position, sp.velocity, sp.acceleration, sp.mode, sp.yaw_deg = (position, velocity, acceleration,
                                                                          mode, yaw_deg)
        return sp

    @property
    def n(self) -> int:
        return self.position.shape[0]

    def effective(self):
        """(p_ref, v_ref, a_ff) as the drone's controller sees them: position-only drops the feed-forward."""
        if self.mode is SetpointMode.POSITION:
            z = np.zeros_like(self.position)
            return self.position, z, z
        return self.position, self.velocity, self.acceleration
