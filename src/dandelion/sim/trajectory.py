"""Trajectories of the high-level commander, read from the trajectory memory as the firmware stores
them (crazyflie-firmware pptraj.c, pptraj_compressed.c), time injected.

- poly4d: pieces of 132 bytes, ``float p[4][8]`` (x, y, z, yaw power-basis coefficients, t in s from the
  piece's start) then ``float duration``. Played with a time scale (> 1 slower), reversed or not, shifted
  so it starts at the current setpoint (relative) and rotated about the z axis by the yaw difference
  (relative yaw; the rotation is about the origin after the shift is computed, as pptraj.c does, and a
  reversed trajectory is shifted, never rotated).
- compressed: a start point (int16 x, y, z in mm, yaw in 0.1°) then pieces ``[u8 types, u16 ms, int16
  control points]`` until a piece of 0 ms; per axis the 2-bit type gives 0, 1, 3 or 7 Bézier control
  points after the previous piece's end point. Time scale 1 only, never reversed (ENOEXEC otherwise).

After its end a trajectory holds its last point at rest. ``Piecewise(t)`` -> (p, v, a): lists of 4
(x, y, z, yaw) at t s after the start.
"""
import math
import struct

import numpy as np

POLY4D_SIZE = 4 * 8 * 4 + 4
STORED_DISTANCE_SCALE = 1000.0
STORED_DURATION_SCALE = 1000.0
STORED_ANGLE_SCALE = 1800.0 / math.pi
CONTROL_POINTS = (0, 1, 3, 7)
_K = np.arange(8)


def _horner(c, t):
    r = 0.0
    for x in c:
        r = r * t + x
    return r


class _Piece:
    """One poly4d piece stretched by the time scale: plain-float Horner for p, v, a of 4 axes."""

    def __init__(self, coeffs, duration_s, timescale):
        c = np.asarray(coeffs, float) / float(timescale) ** _K[:, None]      # (8, 4)
        self.duration = float(duration_s) * timescale
        self.p = [c[::-1, d].tolist() for d in range(4)]
        dc = c[1:] * _K[1:, None]
        self.v = [dc[::-1, d].tolist() for d in range(4)]
        ddc = c[2:] * (_K[2:] * (_K[2:] - 1))[:, None]
        self.a = [ddc[::-1, d].tolist() for d in range(4)]

    def __call__(self, t):
        return ([_horner(q, t) for q in self.p], [_horner(q, t) for q in self.v], [_horner(q, t) for q in self.a])


class Piecewise:
    """A piecewise polynomial trajectory as the planner plays it."""

    def __init__(self, pieces, timescale=1.0, reversed=False):
        if not pieces:
            raise ValueError("a trajectory needs at least one piece")
        self.raw = pieces                     # [(coeffs (8, 4), duration)]
        self.timescale = float(timescale)
        self.reversed = bool(reversed)
        self.pieces = [_Piece(c, d, self.timescale) for c, d in pieces]
        self.duration = sum(p.duration for p in self.pieces)
        self.shift = [0.0, 0.0, 0.0]
        self.shift_yaw = 0.0
        self._cos, self._sin = 1.0, 0.0

    def start_point(self):
        """(pos (3,), yaw) where the trajectory starts (its end when reversed), before any shift."""
        p, _, _ = self._eval_raw(0.0)
        return p[:3], p[3]

    def make_relative(self, start_pos, start_yaw=None):
        """Shift so the trajectory starts at start_pos; with start_yaw also rotate (plan_start_trajectory)."""
        pos, yaw = self.start_point()
        self.shift = [float(start_pos[i]) - pos[i] for i in range(3)]
        if start_yaw is not None:
            d = _normalize(start_yaw) - _normalize(yaw)
            self.shift_yaw = math.atan2(math.sin(d), math.cos(d))
            r = _normalize(self.shift_yaw)
            self._cos, self._sin = math.cos(r), math.sin(r)

    def _eval_raw(self, t):
        if not self.reversed:
            for piece in self.pieces:
                if t <= piece.duration:
                    return piece(t)
                t -= piece.duration
            p, _, _ = self.pieces[-1](self.pieces[-1].duration)
            return p, [0.0] * 4, [0.0] * 4
        for piece in reversed(self.pieces):
            if t <= piece.duration:
                p, v, a = piece(piece.duration - t)
                return p, [-x for x in v], a
            t -= piece.duration
        p, _, _ = self.pieces[0](0.0)
        return p, [0.0] * 4, [0.0] * 4

    def __call__(self, t):
        p, v, a = self._eval_raw(t)
        s = self.shift
        if self.reversed:
            return [p[0] + s[0], p[1] + s[1], p[2] + s[2], p[3]], v, a
        c, n = self._cos, self._sin
        rot = (lambda x: [c * x[0] - n * x[1], n * x[0] + c * x[1], x[2], x[3]])
        p, v, a = rot(p), rot(v), rot(a)
        return [p[0] + s[0], p[1] + s[1], p[2] + s[2], p[3] + _normalize(self.shift_yaw)], v, a


def _normalize(a):
    return math.atan2(math.sin(a), math.cos(a))


def read_poly4d(mem: bytes, offset: int, n_pieces: int):
    """[(coeffs (8, 4), duration)] of n poly4d pieces at offset; ValueError past the memory's end."""
    end = offset + n_pieces * POLY4D_SIZE
    if n_pieces < 1:
        raise ValueError("the trajectory has no pieces")
    if end > len(mem):
        raise ValueError(f"{n_pieces} poly4d pieces at offset {offset} end at byte {end}, "
                         f"past the {len(mem)}-byte trajectory memory")
    pieces = []
    for k in range(n_pieces):
        vals = struct.unpack_from("<33f", mem, offset + k * POLY4D_SIZE)
        coeffs = np.array(vals[:32], float).reshape(4, 8).T
        pieces.append((coeffs, vals[32]))
    return pieces


def bezier_to_power(points, duration_s):
    """Power-basis coefficients (8,) in t of the Bézier curve with these control points over
    [0, duration] (pptraj.c polybezier)."""
    m = len(points) - 1
    c = np.zeros(8)
    if m == 0:
        c[0] = points[0]
        return c
    for k in range(m + 1):
        s = 0.0
        for i in range(k + 1):
            s += points[i] * math.comb(m, i) * math.comb(m - i, k - i) * (-1) ** (k - i)
        c[k] = s / duration_s ** k
    return c


def read_compressed(mem: bytes, offset: int):
    """(start pos (3,), start yaw, [(coeffs (8, 4), duration)]) of a compressed trajectory."""
    def i16(at):
        if at + 2 > len(mem):
            raise ValueError(f"compressed trajectory at offset {offset} runs past the {len(mem)}-byte memory")
        return struct.unpack_from("<h", mem, at)[0]
    at = offset
    prev = [i16(at) / STORED_DISTANCE_SCALE, i16(at + 2) / STORED_DISTANCE_SCALE,
            i16(at + 4) / STORED_DISTANCE_SCALE, i16(at + 6) / STORED_ANGLE_SCALE]
    start = list(prev)
    at += 8
    pieces = []
    while True:
        if at + 3 > len(mem):
            raise ValueError(f"compressed trajectory at offset {offset} has no end marker in the memory")
        types = mem[at]
        ms = struct.unpack_from("<H", mem, at + 1)[0]
        at += 3
        if ms == 0:
            break
        T = ms / STORED_DURATION_SCALE
        coeffs = np.zeros((8, 4))
        for axis in range(4):
            n = CONTROL_POINTS[(types >> (2 * axis)) & 3]
            scale = STORED_ANGLE_SCALE if axis == 3 else STORED_DISTANCE_SCALE
            pts = [prev[axis]] + [i16(at + 2 * j) / scale for j in range(n)]
            at += 2 * n
            coeffs[:, axis] = bezier_to_power(pts, T)
            prev[axis] = pts[-1]
        pieces.append((coeffs, T))
    return start[:3], start[3], pieces


def hold(pos, yaw):
    """A one-piece trajectory that stays at pos (a compressed trajectory with no pieces)."""
    c = np.zeros((8, 4))
    c[0] = [pos[0], pos[1], pos[2], yaw]
    return Piecewise([(c, 0.0)])
