"""Direction of hand motion from its velocity (docs/haptics.md "The pattern model"): a contact without a
direction gets one from the hand velocity, the dominant horizontal axis in the hand frame; a velocity below
a threshold means no direction.

Quaternions are (x, y, z, w) as in geometry_msgs, rotating hand-frame vectors into the world frame.
"""
import math
from typing import Optional, Sequence, Tuple

from dandelion.haptics.model import MOVING_DIRECTIONS, Direction, HapticsConfig, Refused

IDENTITY = (0.0, 0.0, 0.0, 1.0)


def quaternion_is_valid(q: Sequence[float]) -> str:
    """'' if q is a finite unit quaternion (|q| within 5 %), else the reason it is not."""
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        return "non-finite quaternion"
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > 0.05:
        return f"quaternion norm {n:.3f} is not 1"
    return ""


def world_to_hand(v_world: Sequence[float], q_hand: Sequence[float] = IDENTITY) -> Tuple[float, float, float]:
    """Express a world-frame vector in the hand frame: R(q)^T v, q = hand orientation (x, y, z, w)."""
    x, y, z, w = q_hand
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    # Rotate by the conjugate (inverse) quaternion (w, u = -xyz): t = 2 u x v, v' = v + w t + u x t.
    ux, uy, uz = -x, -y, -z
    vx, vy, vz = v_world
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return (vx + w * tx + (uy * tz - uz * ty),
            vy + w * ty + (uz * tx - ux * tz),
            vz + w * tz + (ux * ty - uy * tx))


def direction_from_velocity(cfg: HapticsConfig, v_world: Sequence[float],
                            q_hand: Optional[Sequence[float]] = None) -> Direction:
    """The configured direction whose hand-frame unit vector has the largest projection of the hand's
    horizontal velocity (the hand-frame z component is dropped); NONE when that projection is below
    `cfg.velocity_threshold_m_s`. With the default axes this is the dominant-axis rule: |vx| vs |vy|
    in the hand frame, +x forward, -y right. Raises Refused on a non-finite velocity."""
    if len(v_world) != 3 or not all(math.isfinite(c) for c in v_world):
        raise Refused(f"non-finite hand velocity {tuple(v_world)!r}: cannot derive a direction")
    v = world_to_hand(v_world, q_hand or IDENTITY)
    horizontal = (v[0], v[1], 0.0)
    best, best_proj = Direction.NONE, -math.inf
    for d in MOVING_DIRECTIONS:
        u = cfg.directions[d]
        p = horizontal[0] * u[0] + horizontal[1] * u[1]
        if p > best_proj + 1e-12:
            best, best_proj = d, p
    if best_proj < cfg.velocity_threshold_m_s:
        return Direction.NONE
    return best


def velocity_from_poses(p0: Sequence[float], t0_s: float, p1: Sequence[float], t1_s: float,
                        min_dt_s: float = 1e-3) -> Optional[Tuple[float, float, float]]:
    """Finite-difference velocity (m/s) between two mocap positions; None if dt is too small or
    the result is not finite (the caller then treats the hand as still)."""
    dt = t1_s - t0_s
    if not dt >= min_dt_s:
        return None
    v = tuple((b - a) / dt for a, b in zip(p0, p1))
    return v if all(math.isfinite(c) for c in v) else None
