"""The Crazyflie firmware's 32-bit compressed quaternion (quatcompress.h), encoded and decoded.

The firmware's ``stateEstimateZ.quat`` log variable and the full-state setpoint's orientation carry a unit
quaternion in 32 bits: the index of the largest component in the top 2 bits, then the other three, each a
sign bit and a 9-bit magnitude scaled by 1/sqrt(2), lowest index in the lowest bits. cflib encodes it
(``cflib.utils.encoding.compress_quaternion``); both the driver (log) and the simulated firmware (setpoints)
decode it here, and the simulated firmware encodes its ``stateEstimateZ.quat`` here.
"""
import math

_MASK = (1 << 9) - 1


def decompress_quaternion(comp: int):
    """(x, y, z, w) from the compressed form; the largest component is rebuilt as non-negative."""
    q = [0.0] * 4
    i_largest = comp >> 30
    sum_squares = 0.0
    for i in range(3, -1, -1):
        if i != i_largest:
            mag = comp & _MASK
            negative = (comp >> 9) & 1
            comp >>= 10
            q[i] = mag / _MASK / math.sqrt(2.0) * (-1.0 if negative else 1.0)
            sum_squares += q[i] * q[i]
    q[i_largest] = math.sqrt(max(0.0, 1.0 - sum_squares))
    return tuple(q)


def compress_quaternion(q) -> int:
    """(x, y, z, w) -> the compressed form; the largest component is made positive (q and -q are one rotation)."""
    largest = max(range(4), key=lambda i: abs(q[i]))
    negate = q[largest] < 0
    comp = largest
    for i in range(4):
        if i != largest:
            negbit = (q[i] < 0) ^ negate
            mag = int(_MASK * (abs(q[i]) / math.sqrt(0.5)) + 0.5)
            comp = (comp << 10) | (int(negbit) << 9) | mag
    return comp
