"""The high-level commander's trajectories in stepped time (no sockets): uploaded to the trajectory
memory byte by byte, defined, started with time scale, relative position and yaw, reversed, compressed;
the drone flies the polynomial; bad requests answered as the firmware (or refused where it would read
past the memory)."""
import math
import struct

import numpy as np

from cflib.crazyflie.mem.trajectory_memory import CompressedSegment, CompressedStart, Poly4D

from dandelion.sim import protocol as P
from dandelion.sim import testing as T
from dandelion.sim.figure8 import figure8_pieces, figure8_point
from dandelion.sim.server import SimServer
from dandelion.sim.trajectory import Piecewise, bezier_to_power

DT = 0.01


def new():
    s = SimServer(1, base_port=0, initial_positions=[[1.0, -0.5, 0.0]])
    s.inject(1, T.param_write(s.param_toc, "stabilizer.estimator", 2))
    return s


def fly(s, seconds, sample=None):
    """Step with extpos from the truth (a mocap), calling sample(t) every step."""
    for _ in range(int(round(seconds / DT))):
        s.inject(1, T.extpos(*s.truth().position[0]))
        s.step(DT)
        if sample:
            sample(s.now())


def upload(s, data: bytes, addr=0):
    for i in range(0, len(data), 24):
        (r,) = s.inject(1, P.packet(4, 2, struct.pack("<BI", 1, addr + i) + data[i:i + 24]))
        assert r[-1] == 0


def poly_bytes(pieces):
    out = b""
    for c, d in pieces:
        p = Poly4D(d, *(Poly4D.Poly(list(map(float, c[:, k]))) for k in range(4)))
        out += bytes(p.pack())
    return out


def define(s, tid, offset, n, ttype=0):
    (r,) = s.inject(1, P.packet(8, 0, struct.pack("<BBBBIB", 6, tid, 1, ttype, offset, n)))
    return r[-1]


def start(s, tid, scale=1.0, rel=True, rel_yaw=False, rev=False, group=0):
    (r,) = s.inject(1, P.packet(8, 0, struct.pack("<BBBBBBf", 13, group, rel, rel_yaw, rev, tid, scale)))
    return r[-1]


def hover(s, z=0.5):
    s.inject(1, T.takeoff(z, 2.0))
    fly(s, 3.0)


def test_figure8_flown_within_5cm_and_time_scale():
    s = new()
    pieces = figure8_pieces()
    upload(s, poly_bytes(pieces))
    assert define(s, 0, 0, len(pieces)) == 0
    hover(s)
    p0 = s.firmware(1).planner.evaluate(s.now()).pos.copy()   # relative: from the current setpoint
    assert start(s, 0) == 0
    t0 = s.now()
    err = []

    def sample(now):
        x, y = figure8_point(now - t0)
        err.append(np.linalg.norm(s.truth().position[0] - (p0 + [x, y, 0.0])))
    fly(s, 12.0, sample)
    assert max(err) < 0.05, f"tracking error up to {max(err):.3f} m"
    assert np.linalg.norm(s.truth().position[0] - p0) < 0.03, "a figure-8 ends where it started"
    # Time scale 2: the same curve in 24 s (half-way through at 12 s).
    assert start(s, 0, scale=2.0) == 0
    t1 = s.now()
    fly(s, 6.0)
    x, y = figure8_point((s.now() - t1) / 2.0)
    assert np.linalg.norm(s.truth().position[0][:2] - (p0[:2] + [x, y])) < 0.05


def test_reversed_absolute_and_relative_yaw():
    s = new()
    # One straight piece from (0, 0, 0.5) to (0.6, 0, 0.5) in 2 s (linear in x), yaw 0.
    c = np.zeros((8, 4))
    c[0] = [0.0, 0.0, 0.5, 0.0]
    c[1, 0] = 0.3
    upload(s, poly_bytes([(c, 2.0)]))
    assert define(s, 3, 0, 1) == 0
    hover(s)
    s.inject(1, T.go_to(0.0, 0.0, 0.5, 0.0, 2.0))
    fly(s, 3.0)
    assert start(s, 3, rel=False) == 0
    fly(s, 3.5)
    assert np.allclose(s.truth().position[0], [0.6, 0.0, 0.5], atol=0.03), "absolute: flies to the end"
    assert start(s, 3, rel=False, rev=True) == 0
    fly(s, 3.5)
    assert np.allclose(s.truth().position[0], [0.0, 0.0, 0.5], atol=0.03), "reversed: back to the start"
    # Relative yaw: rotated by the yaw difference about the z axis (pptraj.c): with yaw 90°, +x becomes +y.
    s.inject(1, T.go_to(0.0, 0.0, 0.5, math.pi / 2, 1.5))
    fly(s, 2.5)
    assert start(s, 3, rel=True, rel_yaw=True) == 0
    fly(s, 3.5)
    assert np.allclose(s.truth().position[0], [0.0, 0.6, 0.5], atol=0.04)


def test_piecewise_reversed_and_scaled_evaluation():
    c = np.zeros((8, 4))
    c[1, 0] = 1.0                       # x = t over 1 s
    tr = Piecewise([(c, 1.0)], timescale=2.0)
    assert tr.duration == 2.0
    p, v, _ = tr(1.0)
    assert math.isclose(p[0], 0.5) and math.isclose(v[0], 0.5)
    p, v, _ = Piecewise([(c, 1.0)], reversed=True)(0.25)
    assert math.isclose(p[0], 0.75) and math.isclose(v[0], -1.0)
    p, v, _ = tr(5.0)
    assert math.isclose(p[0], 1.0) and v[0] == 0.0, "after the end: hold the last point at rest"
    assert np.allclose(bezier_to_power([0.0, 1.0], 2.0)[:2], [0.0, 0.5])


def test_compressed_trajectory_and_its_limits():
    s = new()
    data = bytes(CompressedStart(0.0, 0.0, 0.5, 0.0).pack())
    data += bytes(CompressedSegment(2.0, [0.4], [0.2, 0.2, 0.2], [], []).pack())
    data += b"\0\0\0"                                          # 0 ms: the end marker
    upload(s, data)
    assert define(s, 1, 0, 0, ttype=1) == 0
    hover(s)
    assert start(s, 1, scale=2.0) == 8, "compressed: time scale 1 only (ENOEXEC)"
    assert start(s, 1, rev=True) == 8
    p0 = s.truth().position[0].copy()
    assert start(s, 1) == 0
    fly(s, 3.0)
    assert np.allclose(s.truth().position[0], p0 + [0.4, 0.2, 0.0], atol=0.03)


def test_bad_definitions_and_starts():
    s = new()
    assert define(s, 31, 0, 1) == 8, "id >= 31: ENOEXEC"
    assert start(s, 31) == 0, "start of id >= 31: 0 and nothing, as the firmware"
    assert start(s, 5) == 0 and s.firmware(1).planner.is_idle(), "never defined: 0 and nothing (firmware)"
    assert define(s, 6, 0, 0) == 0
    assert start(s, 6) == 8, "a definition of 0 pieces: refused"
    assert define(s, 2, 4000, 2) == 0, "define does not check the range (as the firmware)"
    assert start(s, 2) == 8, "but the sim refuses to read past the 4 kB memory"
    hover(s)
    assert define(s, 4, 1000, 1) == 0
    p0 = s.truth().position[0].copy()
    assert start(s, 4, rel=True) == 0, "unwritten memory is played as the firmware would (warned)"
    fly(s, 1.0)
    assert np.allclose(s.truth().position[0], p0, atol=0.03), "zeros, relative: it stays where it was"
    s.inject(1, P.packet(8, 0, struct.pack("<BB", 0, 2)))     # group mask 2
    assert start(s, 4, group=1) == 0 and s.firmware(1).planner.finished(s.now()), "other group: ignored"
