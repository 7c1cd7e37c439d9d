"""The trapezoidal speed profile of a rest-to-rest move (a UR arm's moveL, the scripted hand's moves).

Constant acceleration ``accel_m_s2`` up to the plateau ``v_max_m_s``, the plateau, the same deceleration to
rest at ``distance_m``; a move too short to reach the plateau is a triangle with peak sqrt(a·d). Pure: the
time into the move is an argument (a float, or a numpy array for many samples at once).
"""
import math

import numpy as np


def rest_to_rest(distance_m: float, accel_m_s2: float, v_max_m_s: float):
    """(duration s, peak speed m/s) of a rest-to-rest move over distance_m (0, 0 for no distance)."""
    if distance_m <= 0:
        return 0.0, 0.0
    if distance_m <= v_max_m_s ** 2 / accel_m_s2:
        return 2.0 * math.sqrt(distance_m / accel_m_s2), math.sqrt(distance_m * accel_m_s2)
    return distance_m / v_max_m_s + v_max_m_s / accel_m_s2, v_max_m_s


def along(t_s, distance_m: float, accel_m_s2: float, peak_m_s: float, duration_s: float):
    """(arc length m, speed m/s) at t_s seconds into the move (clamped to [0, duration_s]); floats for a
    float t_s, arrays for an array."""
    t = np.clip(t_s, 0.0, duration_s)
    a, v = accel_m_s2, peak_m_s
    t_acc = v / a
    tr = duration_s - t
    s = np.where(t < t_acc, 0.5 * a * t * t,
                 np.where(t <= duration_s - t_acc, 0.5 * a * t_acc * t_acc + v * (t - t_acc),
                          distance_m - 0.5 * a * tr * tr))
    sp = np.where(t < t_acc, a * t, np.where(t <= duration_s - t_acc, v, a * tr))
    if np.ndim(t_s) == 0:
        return float(s), float(sp)
    return s, sp
