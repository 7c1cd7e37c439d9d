"""The software Crazyflie's firmware rules, stepped by hand (no sockets, faster than real time).

The server is not started: ``inject()`` hands it datagrams built byte for byte as cflib builds them and
``step(dt)`` advances the physics, so every timing rule is checked on the sim's own clock.
"""
import math
import struct

import numpy as np
import pytest

from dandelion.sim import protocol as P
from dandelion.sim import testing as T
from dandelion.sim.buzzer import MIN_FREQ_HZ, rendered_frequency_hz
from dandelion.sim.battery import PM_LOW_POWER, PM_SHUTDOWN
from dandelion.sim.supervisor import BIT_CRASHED, BIT_FLYING, BIT_LOCKED
from dandelion.sim.tocs import build_tocs
from dandelion.sim.planner import Planner, Goal, seventh_order_coeffs, eval_poly, smooth_step
from dandelion.sim.server import SimServer


def new(count=1, **kw):
    kw.setdefault("base_port", 0)
    return SimServer(count, **kw)


def stream(s, drone, datagram, seconds, rate_hz=50):
    for _ in range(int(seconds * rate_hz)):
        s.inject(drone, datagram)
        s.step(1.0 / rate_hz)


def supervisor_bits(s, drone):
    (r,) = s.inject(drone, T.supervisor_bits_request())
    assert r[1] == 0x8C
    return struct.unpack_from("<H", r, 2)[0]


# ------------------------------------------------------------------ protocol basics
def test_link_source_version_and_toc_info():
    s = new()
    (src,) = s.inject(1, P.packet(15, 1, b"\0"))
    assert src[1:19] == b"Bitcraze Crazyflie" and len(src) == 31
    (ver,) = s.inject(1, P.packet(13, 1, b"\0"))
    assert ver[1:] == bytes([0, 12, 0, 0, 0]), "int32 protocol version, as platformservice.c"
    (info,) = s.inject(1, P.packet(5, 0, b"\x03"))
    cmd, count, crc = struct.unpack_from("<BHI", info, 1)
    assert (cmd, count, crc) == (3, len(s.log_toc), s.log_toc.crc)
    (item,) = s.inject(1, P.packet(5, 0, struct.pack("<BH", 2, 0)))
    first = s.log_toc.entries[0]
    assert item[5:].split(b"\0")[:2] == [first.group.encode(), first.name.encode()] and item.endswith(b"\0")
    (echo,) = s.inject(1, P.packet(15, 0, struct.pack("<Bd", 0, 123.5)))
    assert echo == P.packet(15, 0, struct.pack("<Bd", 0, 123.5))
    assert s.inject(1, b"\xff") == [b"\xff"]


def test_toc_crcs_are_stable_distinct_and_change_with_the_toc():
    a_log, a_par, _ = build_tocs()
    b_log, b_par, _ = build_tocs()
    assert (a_log.crc, a_par.crc) == (b_log.crc, b_par.crc)
    assert a_log.crc != a_par.crc
    c_log, c_par, _ = build_tocs(extra_log=[P.TocEntry("test", "v", P.LOG_FLOAT)],
                                 extra_params=[(P.TocEntry("test", "p", P.P_UINT8), 0)])
    assert c_log.crc != a_log.crc and c_par.crc != a_par.crc
    for name in ("stateEstimate.x", "stateEstimate.vz", "stabilizer.yaw", "pm.vbat", "pm.state", "supervisor.info"):
        assert name in a_log.index
    for name in ("sound.effect", "sound.freq", "sound.neffect", "deck.bcBuzzer", "stabilizer.estimator",
                 "commander.enHighLevel", "kalman.resetEstimation", "stabilizer.controller"):
        assert name in a_par.index
    for i in range(len(a_log)):
        assert len(a_log.item(i)) <= P.MAX_PAYLOAD
    with pytest.raises(ValueError, match="duplicate"):
        P.Toc("log", [P.TocEntry("a", "b", 7), P.TocEntry("a", "b", 7)])


def test_param_read_write_echo_and_errors():
    s = new()
    toc = s.param_toc
    (r,) = s.inject(1, T.param_read(toc, "sound.freq"))
    assert struct.unpack_from("<HBH", r, 1) == (toc.index["sound.freq"], 0, 4000)
    w = T.param_write(toc, "sound.freq", 8)
    assert s.inject(1, w) == [w], "a write is echoed unchanged"
    assert s.param(1, "sound.freq") == 8
    assert s.inject(1, T.param_write(toc, "deck.bcBuzzer", 0)) == [], "read-only: ignored"
    assert s.param(1, "deck.bcBuzzer") == 1
    (bad,) = s.inject(1, P.packet(2, 2, struct.pack("<HB", 999, 1)))
    assert bad[3] == P.ENOENT
    short = P.packet(2, 2, struct.pack("<H", toc.index["sound.freq"]) + b"\x01")
    assert s.inject(1, short) == [short], "a short value is taken as the param's type and echoed (param_logic.c)"
    assert s.param(1, "sound.freq") == 1
    # kalman.resetEstimation is cleared by the firmware itself and pushed as 2:3.
    out = s.inject(1, T.param_write(toc, "kalman.resetEstimation", 1))
    push = [o for o in out if o[0] == P.header(2, 3)]
    assert push and struct.unpack_from("<BHB", push[0], 1) == (1, toc.index["kalman.resetEstimation"], 0)


def test_malformed_and_unknown_packets_do_not_crash():
    s = new()
    for d in (b"", P.packet(7, 0, b"\x07\x01"), P.packet(8, 0, b"\x0c"), P.packet(6, 0, b"\x00"),
              P.packet(5, 1, b"\x06"), P.packet(11, 0, b"abc"), P.packet(9, 1, b""),
              P.packet(7, 0, struct.pack("<Bffff", 7, math.nan, 0, 1, 0))):
        s.inject(1, d)
    s.step(0.1)
    assert not s.truth().motors_on[0]


# ------------------------------------------------------------------ log blocks
def test_log_block_lifecycle_and_period_on_the_sim_clock():
    s = new()
    toc = s.log_toc
    names = ["stateEstimate.x", "stateEstimate.z", "pm.vbat"]
    (r,) = s.inject(1, T.log_create(toc, 3, names))
    assert r[1:] == bytes([6, 3, 0])
    (r,) = s.inject(1, T.log_create(toc, 3, names))
    assert r[3] == P.EEXIST
    too_big = ["stateEstimate." + n for n in ("x", "y", "z", "vx", "vy", "vz", "ax")]
    assert s.inject(1, T.log_create(toc, 4, too_big))[0][3] == P.E2BIG
    assert s.inject(1, P.packet(5, 1, bytes([6, 5, 7]) + struct.pack("<H", 9999)))[0][3] == P.ENOENT
    assert s.inject(1, T.log_start(3, 20))[0][1:] == bytes([3, 3, 0])
    s.step(1.0)
    data = [d for d in s.outbox(1) if d[0] == P.header(5, 2)]
    assert len(data) == pytest.approx(50, abs=1)
    blk, ts, vals = T.unpack_log(toc, names, data[-1])
    assert blk == 3 and vals["stateEstimate.x"] == pytest.approx(0.0, abs=0.01) and 3.0 < vals["pm.vbat"] <= 4.2
    stamps = [T.unpack_log(toc, names, d)[1] for d in data]
    assert set(np.diff(stamps)) <= {19, 20, 21}
    assert s.inject(1, P.packet(5, 1, bytes([4, 3])))[0][3] == 0      # stop
    s.step(0.5)
    assert not s.outbox(1)
    assert s.inject(1, P.packet(5, 1, bytes([2, 3])))[0][3] == 0      # delete
    assert s.inject(1, T.log_start(3, 20))[0][3] == P.ENOENT
    for b in range(16):
        s.inject(1, T.log_create(toc, b, ["pm.vbat"]))
    assert s.inject(1, T.log_create(toc, 16, ["pm.vbat"]))[0][3] == P.ENOMEM
    assert s.inject(1, P.packet(5, 1, b"\x05"))[0][1:] == bytes([5, 0, 0])   # reset clears all
    assert s.inject(1, T.log_create(toc, 16, ["pm.vbat"]))[0][3] == 0


# ------------------------------------------------------------------ planner
def test_seventh_order_piece_from_rest_is_the_firmware_polynomial():
    c = seventh_order_coeffs([0.0], [0.0], [0.0], [2.0], 4.0)
    for tau in np.linspace(0, 1, 11):
        p, v, a = eval_poly(c, tau * 4.0)
        assert p[0] == pytest.approx(2.0 * smooth_step(tau), abs=1e-9)
    p, v, a = eval_poly(c, 4.0)
    assert (p[0], v[0], a[0]) == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    speeds = [eval_poly(c, t)[1][0] for t in np.linspace(0, 4, 401)]
    assert max(speeds) == pytest.approx(2.1875 * 2.0 / 4.0, rel=1e-3)
    # From a moving start the piece keeps the initial velocity and acceleration (no jump).
    c = seventh_order_coeffs([0.0], [0.5], [0.2], [1.0], 2.0)
    p, v, a = eval_poly(c, 0.0)
    assert (p[0], v[0], a[0]) == pytest.approx((0.0, 0.5, 0.2))


def test_go_to_starts_from_the_current_goal():
    pl = Planner()
    est = Goal(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    pl.takeoff(0.0, est, 1.0, None, 2.0)
    mid = pl.evaluate(1.0)
    pl.go_to(1.0, est, (1.0, 0.0, 1.0), 0.0, 2.0)
    g = pl.evaluate(1.0)
    assert g.pos == pytest.approx(mid.pos) and g.vel == pytest.approx(mid.vel)
    assert pl.evaluate(3.0).pos == pytest.approx([1.0, 0.0, 1.0])
    pl.go_to(3.0, est, (0.5, 0.0, 0.0), 0.0, 1.0, relative=True)
    assert pl.evaluate(4.5).pos == pytest.approx([1.5, 0.0, 1.0])
    with pytest.raises(ValueError):
        pl.go_to(5.0, est, (0, 0, 1), 0.0, 0.0)


# ------------------------------------------------------------------ commander rules
def test_takeoff_go_to_land_on_the_sim_clock():
    s = new(initial_positions=[[0.5, 0.5, 0.0]])
    s.inject(1, T.takeoff(0.6, 2.0))
    s.step(3.0)
    assert s.truth().position[0] == pytest.approx([0.5, 0.5, 0.6], abs=0.05)
    s.inject(1, T.go_to(1.0, 0.0, 0.8, 0.0, 2.0))
    s.step(1.0)
    mid = s.truth().position[0]
    assert 0.55 < mid[0] < 0.95, "the 7th-order piece is halfway at half time"
    s.step(2.0)
    assert s.truth().position[0] == pytest.approx([1.0, 0.0, 0.8], abs=0.05)
    assert supervisor_bits(s, 1) & (1 << BIT_FLYING)
    s.inject(1, T.land(0.0, 2.0))
    s.step(2.5)
    t = s.truth()
    assert not t.motors_on[0] and t.position[0, 2] == pytest.approx(0.0, abs=1e-6) and not t.locked[0]
    assert not supervisor_bits(s, 1) & (1 << BIT_FLYING)


def test_streamed_setpoints_override_hl_until_notify_setpoint_stop():
    s = new()
    s.inject(1, T.takeoff(0.5, 1.0))
    s.step(1.5)
    stream(s, 1, T.position_setpoint(0.3, 0.0, 0.5), 2.0)
    assert s.truth().position[0, 0] == pytest.approx(0.3, abs=0.05)
    # While streaming, a go_to is planned but the stream wins (and stops the planner).
    s.inject(1, T.go_to(-0.5, 0.0, 0.5, 0.0, 1.0))
    stream(s, 1, T.position_setpoint(0.3, 0.0, 0.5), 1.5)
    assert s.truth().position[0, 0] == pytest.approx(0.3, abs=0.05)
    # notify-setpoint-stop hands control back: the next go_to flies.
    s.inject(1, T.notify_setpoint_stop(100))
    s.inject(1, T.go_to(-0.3, 0.0, 0.6, 0.0, 1.5))
    s.step(2.5)
    t = s.truth()
    assert t.motors_on[0] and not t.locked[0]
    assert t.position[0] == pytest.approx([-0.3, 0.0, 0.6], abs=0.05)


def test_watchdog_levels_out_after_half_a_second_and_locks_after_two():
    s = new()
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 2.0)
    stream(s, 1, T.hover_setpoint(0.5, 0.0, 0.0, 0.5), 1.0)   # moving at 0.5 m/s when the link goes quiet
    v_before = s.truth().velocity[0, 0]
    s.step(0.4)
    assert s.truth().motors_on[0]
    s.step(0.6)                       # 1.0 s without setpoints: levelled, coasting, height held
    t = s.truth()
    assert t.motors_on[0] and t.position[0, 2] == pytest.approx(0.5, abs=0.05)
    assert 0.0 < t.velocity[0, 0] < v_before, "no horizontal thrust: it coasts and slows (drag only)"
    s.step(1.05)                      # past 2 s
    t = s.truth()
    assert not t.motors_on[0] and t.locked[0]
    assert supervisor_bits(s, 1) & (1 << BIT_LOCKED)
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 0.5)
    assert not s.truth().motors_on[0], "locked until reboot"
    s.reboot(1)
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 1.0)
    assert s.truth().motors_on[0]


def test_stop_setpoint_and_zero_thrust_stop_motors_without_locking():
    s = new()
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.4), 1.5)
    s.inject(1, T.stop_setpoint())
    s.step(0.05)
    assert not s.truth().motors_on[0]
    s.step(3.0)
    assert not s.truth().locked[0], "motors already off when the watchdog fires: no lock"
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.4), 1.5)
    s.inject(1, T.rpyt(0, 0, 0, 0))      # what cflib's close_link() sends
    s.step(0.05)
    assert not s.truth().motors_on[0]


def test_velocity_and_hover_setpoints():
    s = new()
    stream(s, 1, T.hover_setpoint(0.0, 0.0, 0.0, 0.5), 1.5)
    assert s.truth().position[0, 2] == pytest.approx(0.5, abs=0.05)
    stream(s, 1, T.hover_setpoint(0.4, 0.0, 0.0, 0.5), 2.0)
    assert s.truth().velocity[0, 0] == pytest.approx(0.4, abs=0.1)
    stream(s, 1, T.velocity_setpoint(0.0, 0.0, 0.2), 1.0)
    assert s.truth().velocity[0, 2] == pytest.approx(0.2, abs=0.08)


def test_emergency_stop_and_hl_stop():
    s = new(2, initial_positions=[[0, 0, 0], [1, 0, 0]])
    for d in (1, 2):
        s.inject(d, T.takeoff(0.5, 1.0))
    s.step(1.5)
    s.inject(1, T.emergency_stop())
    s.inject(2, T.hl_stop())
    s.step(0.5)
    t = s.truth()
    assert not t.motors_on.any() and (t.position[:, 2] < 0.01).all()
    assert t.locked.tolist() == [True, False]


def test_extpos_is_fused_only_by_the_kalman_estimator():
    s = new(drift_m_per_sqrt_s=0.0)
    offset = np.array([0.2, 0.0, 0.0])
    for _ in range(50):
        s.inject(1, T.extpos(*(s.truth().position[0] + offset)))
        s.step(0.01)
    assert s.truth().estimate[0] == pytest.approx(s.truth().position[0], abs=0.01), "estimator 1 ignores extpos"
    s.inject(1, T.param_write(s.param_toc, "stabilizer.estimator", 2))
    for _ in range(50):
        s.inject(1, T.extpos(*(s.truth().position[0] + offset)))
        s.step(0.01)
    t = s.truth()
    assert t.estimate[0] - t.position[0] == pytest.approx(offset, abs=0.01), "Kalman follows extpos"


def test_estimate_drifts_without_extpos_and_the_drone_flies_on_its_estimate():
    s = new(drift_m_per_sqrt_s=0.02, seed=1)
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 30.0)
    t = s.truth()
    err = t.estimate[0] - t.position[0]
    assert np.linalg.norm(err[:2]) > 0.02
    # The controller tracks its estimate: the estimate, not the truth, sits at the setpoint.
    assert t.position[0, :2] == pytest.approx(-err[:2], abs=0.04)


def test_collision_is_recorded_and_crashes_both():
    s = new(2, initial_positions=[[0, 0, 0], [0.4, 0, 0]])
    for d in (1, 2):
        s.inject(d, T.takeoff(0.5, 1.0))
    s.step(1.5)
    s.inject(2, T.go_to(0.0, 0.0, 0.5, 0.0, 1.0))
    s.step(1.5)
    assert len(s.collisions) == 1
    ev = s.collisions[0]
    assert {ev.a, ev.b} == {"cf1", "cf2"} and ev.distance_m < 0.1
    t = s.truth()
    assert t.crashed.all() and not t.motors_on.any()
    assert supervisor_bits(s, 1) & (1 << BIT_CRASHED)
    s.step(1.0)
    (r,) = s.inject(1, P.packet(9, 1, b"\x02"))   # crash recovery on the ground
    assert r[1:] == bytes([0x82, 1, 1]) and not s.truth().crashed[0]


def test_battery_drains_sags_and_reports_low_power_then_shutdown():
    s = new()
    v_idle = s.truth().vbat[0]
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 2.0)
    assert s.truth().vbat[0] < v_idle - 0.2, "sags under load"
    s.low_battery(1)
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 8.0)
    assert s.firmware(1).battery.state == PM_LOW_POWER
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 40.0)
    fw = s.firmware(1)
    assert fw.battery.state == PM_SHUTDOWN and not s.truth().motors_on[0]


# ------------------------------------------------------------------ the vibromotor
def test_buzzer_prescaler_limits_the_frequency():
    assert rendered_frequency_hz(100) == pytest.approx(100.0, rel=1e-3)
    assert rendered_frequency_hz(8) == pytest.approx(8.0, rel=1e-3)
    assert MIN_FREQ_HZ == pytest.approx(5.03, abs=0.01)
    for f in (1, 2, 3, 4, 5):
        r = rendered_frequency_hz(f)
        assert r != pytest.approx(f, rel=0.05) and r > MIN_FREQ_HZ, (f, r)
    assert rendered_frequency_hz(0) == 0.0


def test_vibration_edges_on_the_10ms_sound_tick():
    s = new()
    toc = s.param_toc
    s.step(0.013)
    s.inject(1, T.param_write(toc, "sound.freq", 100))
    s.inject(1, T.param_write(toc, "sound.effect", 12))
    t_on = s.now()
    s.step(0.1)
    s.inject(1, T.param_write(toc, "sound.effect", 0))
    t_off = s.now()
    s.step(0.1)
    edges = s.vibration_edges(1)
    assert [(e.on, round(e.freq_hz)) for e in edges] == [(True, 100), (False, 0)]
    for e, t in zip(edges, (t_on, t_off)):
        assert 0.0 <= e.time_s - t <= 0.010 + 1e-9, "shown at the next 10 ms sound tick"
    assert s.truth().vibrating[0] == False  # noqa: E712 - numpy bool
    fw = s.firmware(1)
    fw.buzzer.set_params(effect=12, freq=8)
    s.step(0.02)
    assert s.truth().vibration_hz[0] == pytest.approx(8.0, rel=1e-3)


# ------------------------------------------------------------------ faults and config
def test_fault_commands_and_bad_input():
    s = new(3, ids=[4, 5, 6], base_port=0)
    assert s.names == ["cf4", "cf5", "cf6"]
    s.apply_fault_command("cf5 drop 0.25")
    s.apply_fault_command("6 latency 0.05")
    s.apply_fault_command("cf4 hang")
    assert (s.links[1].drop, s.links[2].latency_s, s.links[0].hung) == (0.25, 0.05, True)
    s.apply_fault_command("cf4 clear")
    assert not s.links[0].hung
    s.apply_fault_command("cf6 low_battery")
    assert s.firmware(6).battery.soc < 0.1
    for bad, msg in (("cf9 hang", "unknown drone"), ("cf5 explode", "unknown action"),
                     ("cf5 drop", "needs a value"), ("cf5 drop lots", "not a number"), ("cf5", "expected")):
        with pytest.raises(ValueError, match=msg):
            s.apply_fault_command(bad)
    with pytest.raises(ValueError, match="fraction"):
        s.set_fault(5, drop=1.5)
    with pytest.raises(ValueError, match="initial_positions"):
        SimServer(2, initial_positions=[[0, 0, 0]])
    with pytest.raises(ValueError, match="distinct"):
        SimServer(ids=[1, 1])


def test_log_append_extends_a_block():
    s = new()
    toc = s.log_toc
    s.inject(1, T.log_create(toc, 1, ["stateEstimate.x"]))
    body = struct.pack("<BH", toc.entries[toc.index["pm.vbat"]].type_code, toc.index["pm.vbat"])
    (r,) = s.inject(1, P.packet(5, 1, bytes([7, 1]) + body))
    assert r[1:] == bytes([7, 1, 0])
    assert s.inject(1, P.packet(5, 1, bytes([7, 9]) + body))[0][3] == P.ENOENT
    s.inject(1, T.log_start(1, 10))
    s.step(0.05)
    d = [x for x in s.outbox(1) if x[0] == P.header(5, 2)][-1]
    _, _, vals = T.unpack_log(toc, ["stateEstimate.x", "pm.vbat"], d)
    assert 3.0 < vals["pm.vbat"] <= 4.2 and len(d) == 5 + 8


def test_arm_disarm_and_charging_states():
    s = new(auto_arm=False)
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 0.5)
    assert not s.truth().motors_on[0], "not armed: no thrust"
    (r,) = s.inject(1, P.packet(9, 1, bytes([1, 1])))
    assert r[1:] == bytes([0x81, 1, 1])
    stream(s, 1, T.position_setpoint(0.0, 0.0, 0.5), 1.0)
    assert s.truth().motors_on[0]
    (r,) = s.inject(1, P.packet(9, 1, bytes([1, 0])))      # disarm: motors off
    s.step(0.05)
    assert r[1:] == bytes([0x81, 1, 0]) and not s.truth().motors_on[0]
    s.set_battery(1, 0.5, charging=True)
    s.step(0.2)
    assert s.firmware(1).battery.state == 1
    s.set_battery(1, 1.0, charging=True)
    s.step(0.2)
    assert s.firmware(1).battery.state == 2


def test_latency_fault_delays_every_reply():
    import socket
    import time
    s = SimServer(1, base_port=0).start()
    try:
        s.set_fault(1, latency_s=0.05)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            c.settimeout(3)
            c.connect(("127.0.0.1", s.ports[0]))
            for _ in range(3):
                t0 = time.monotonic()
                c.send(P.packet(15, 0, struct.pack("<Bd", 0, 1.0)))
                r = c.recv(64)
                while r[0] == P.header(0, 0):        # the boot text, queued for the first client
                    r = c.recv(64)
                assert r[0] == P.header(15, 0)
                # 50 ms each way: the round trip can be late on a loaded machine, never early.
                assert time.monotonic() - t0 >= 0.1
    finally:
        s.stop()


# ------------------------------------------------------------------ the dandelion (modified) firmware
def test_dandelion_firmware_adds_the_vibro_params_and_changes_the_toc_crc():
    stock, dand = new(firmware="stock"), new(firmware="dandelion")
    assert "vibro.freq" not in stock.param_toc.index and "vibro.duty" not in stock.param_toc.index
    assert dand.param_toc.fmt(dand.param_toc.index["vibro.freq"]) == "<f"
    assert dand.param_toc.fmt(dand.param_toc.index["vibro.duty"]) == "<B"
    assert dand.param(1, "vibro.freq") == 0.0 and dand.param(1, "vibro.duty") == 50
    for name in ("sound.effect", "sound.freq"):          # the stock deck driver is still in the build
        assert name in dand.param_toc.index
    assert dand.param_toc.crc != stock.param_toc.crc and dand.log_toc.crc == stock.log_toc.crc
    assert build_tocs(firmware="dandelion")[1].crc == dand.param_toc.crc      # stable
    with pytest.raises(ValueError, match="firmware"):
        new(firmware="bitcraze")


def test_vibro_freq_is_applied_when_the_write_is_handled_not_on_the_sound_tick():
    s = new(firmware="dandelion")
    toc = s.param_toc
    got = []
    s.add_edge_listener(got.append)
    s.step(0.013)                        # between two 10 ms sound ticks
    for f_hz in (3.3, 8.0, 100.0):
        t = s.now()
        (echo,) = s.inject(1, T.param_write(toc, "vibro.freq", f_hz))
        assert echo == T.param_write(toc, "vibro.freq", f_hz)         # echoed unchanged, nothing pushed
        assert got[-1].time_s == t, "applied when handled: no tick, no delay"
        assert got[-1].on and got[-1].source == "vibro" and got[-1].duty == 0.5
        assert got[-1].freq_hz == pytest.approx(f_hz, rel=1e-6)      # float32: exact to 1e-7
        assert s.truth().vibration_hz[0] == pytest.approx(f_hz, rel=1e-6)
        s.step(0.2)
    t = s.now()
    s.inject(1, T.param_write(toc, "vibro.freq", 0.0))
    assert (got[-1].on, got[-1].time_s, got[-1].freq_hz) == (False, t, 0.0)
    assert s.vibration_edges(1) == got and len(got) == 4, "one edge per change, no gating edges"
    # 3.3 Hz at 50 % duty is a square wave: driven in the first half of each 303 ms period
    s.inject(1, T.param_write(toc, "vibro.freq", 3.3))
    m, t0 = s.firmware(1).motor, s.now()
    assert m.level(t0 + 0.01) and not m.level(t0 + 0.2) and m.level(t0 + 1 / 3.3 + 0.01)
    s.inject(1, T.param_write(toc, "vibro.duty", 20))
    assert not m.level(t0 + 0.1) and m.level(t0 + 0.05) and len(s.vibration_edges(1)) == 5


def test_vibro_owns_the_motor_and_the_sound_task_shows_again_after():
    s = new(firmware="dandelion")
    toc = s.param_toc
    s.inject(1, T.param_write(toc, "sound.freq", 100))
    s.inject(1, T.param_write(toc, "sound.effect", 12))
    s.step(0.02)
    assert [(e.on, round(e.freq_hz), e.source) for e in s.vibration_edges(1)] == [(True, 100, "sound")]
    s.inject(1, T.param_write(toc, "vibro.freq", 8.0))
    s.inject(1, T.param_write(toc, "sound.effect", 0))      # the sound task stops; vibro still drives
    s.step(0.02)
    assert s.truth().vibration_hz[0] == pytest.approx(8.0)
    s.inject(1, T.param_write(toc, "vibro.freq", 0.0))
    s.step(0.02)
    assert [(e.on, round(e.freq_hz), e.source) for e in s.vibration_edges(1)] == \
        [(True, 100, "sound"), (True, 8, "vibro"), (False, 0, "sound")]


def test_vibro_bad_values_are_clamped_or_refused_with_a_warning(caplog):
    s = new(firmware="dandelion")
    toc = s.param_toc
    i = toc.index["vibro.freq"]

    def write(name, v):
        caplog.clear()
        return s.inject(1, T.param_write(toc, name, v))

    def pushed(replies, name):
        """The value the firmware pushed back on 2:3 [01, id, value], or None."""
        j = toc.index[name]
        for r in replies:
            if r[0] == P.packet(2, 3, b"")[0] and r[1] == 1 and struct.unpack_from("<H", r, 2)[0] == j:
                return struct.unpack_from(toc.fmt(j), r, 4)[0]
        return None
    write("vibro.freq", 8.0)
    for bad in (float("nan"), float("inf"), -3.0):
        replies = write("vibro.freq", bad)
        assert s.param(1, "vibro.freq") == 8.0 and pushed(replies, "vibro.freq") == 8.0, bad
        assert "cf1" in caplog.text and "vibro.freq" in caplog.text and "refused" in caplog.text, caplog.text
        assert repr(bad) in caplog.text
    for v, want in ((0.1, 0.5), (1000.0, 500.0)):
        replies = write("vibro.freq", v)
        assert s.param(1, "vibro.freq") == want and pushed(replies, "vibro.freq") == want
        assert s.vibration_edges(1)[-1].freq_hz == want
        assert "cf1" in caplog.text and "vibro.freq" in caplog.text and "clamped" in caplog.text
    replies = write("vibro.duty", 0)
    assert s.param(1, "vibro.duty") == 1 and pushed(replies, "vibro.duty") == 1 and "vibro.duty" in caplog.text
    assert i == toc.index["vibro.freq"]
    # the stock firmware has no vibro group: a write by a stale id is answered ENOENT and changes nothing
    st = new(firmware="stock")
    (r,) = st.inject(1, P.packet(2, 2, struct.pack("<Hf", len(st.param_toc), 8.0)))
    assert r[3] == P.ENOENT and not st.vibration_edges(1)


def test_the_compressed_quaternion_log_variable_decodes_to_the_drones_yaw():
    """stateEstimateZ.quat as the firmware packs it: the driver's decoder (and cflib's encoder) agree."""
    from cflib.utils.encoding import compress_quaternion as cflib_compress
    from dandelion.compressed_quaternion import decompress_quaternion
    from dandelion.compressed_quaternion import compress_quaternion
    for yaw_deg in (0.0, 30.0, 90.0, -135.0, 179.0):
        h = math.radians(yaw_deg) / 2
        q = (0.0, 0.0, math.sin(h), math.cos(h))
        assert compress_quaternion(q) == cflib_compress(q)
        x, y, z, w = decompress_quaternion(compress_quaternion(q))
        err = (math.degrees(2 * math.atan2(z, w)) - yaw_deg + 180.0) % 360.0 - 180.0
        assert abs(err) < 0.3, (yaw_deg, err)
        assert abs(x) < 1e-9 and abs(y) < 1e-9


def test_fault_command_parser_reads_each_action_and_names_the_problem():
    from dandelion.sim.fault_injection import FaultCommand, parse_fault_command
    assert parse_fault_command("cf2 drop 0.2") == FaultCommand("cf2", "drop", 0.2)
    assert parse_fault_command("3 LATENCY 0.05") == FaultCommand(3, "latency", 0.05)
    assert parse_fault_command("cf1 kill") == FaultCommand("cf1", "die")
    assert parse_fault_command("cf1 battery 0.3").describe() == "cf1: battery 0.3"
    for bad, msg in (("cf1 explode", "unknown action 'explode'"), ("cf1 battery", "battery needs a value"),
                     ("cf1 latency soon", "'soon' is not a number"), ("hang", "expected")):
        with pytest.raises(ValueError, match=msg):
            parse_fault_command(bad)
