"""Finite stand-ins for values a message cannot carry as NaN/Inf.

Messages that reach Unity (ROS#) must be finite: JSON has no NaN, the bridge sends it as null by default,
and ROS#'s deserializer throws on null for a float, which ends its receiving for the session. So the
nodes publish these sentinels instead (docs/bridge.md "Non-finite floats"):

- ``UNKNOWN = -1.0`` for a quantity that cannot be negative (ages, battery voltage, separations, onsets):
  not known / not measured / cancelled.
- ``0.0`` for a vector that is not known (positions, velocities, errors), always next to a flag that says
  so (``hand_valid``, ``health``).
- ``AGE_CAP_S = 1e6`` for an age that is "never seen" (larger than any session).
"""
import math

import numpy as np

UNKNOWN = -1.0
AGE_CAP_S = 1e6


def finite_or(x, sentinel=UNKNOWN):
    """``x`` as a float if it is finite, else ``sentinel``."""
    x = float(x)
    return x if math.isfinite(x) else sentinel


def finite_vec(v, sentinel=0.0):
    """A vector with every NaN/Inf element replaced by ``sentinel`` (a new float array)."""
    a = np.array(v, float)            # a copy; np.nan_to_num does the same in about five times the time
    a[~np.isfinite(a)] = sentinel
    return a


def finite_age(age_s):
    """An age in s: NaN or beyond the cap (never seen) -> the cap."""
    age_s = float(age_s)
    return age_s if age_s < AGE_CAP_S else AGE_CAP_S
