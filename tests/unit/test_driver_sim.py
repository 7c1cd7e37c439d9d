"""The cflib driver against the software Crazyflie, through the real cflib over UDP (no mocks).

Truth comes from the sim (true pose, estimate, motor and vibromotor state, recorded edges); the driver
only sees what cflib gives it. Tolerances are generous and justified where they appear; no assertion
depends on how fast this machine is, only on bounded waits (a timeout that fails the test only if a thing
never happens, or happens far later than its bound).
"""
import math
import tempfile
import time

import numpy as np
import pytest

from dandelion.drivers.base import BatteryState, HealthEventKind, FlightMode, LinkState
from dandelion.drivers.cflib_driver import CflibSwarm
from dandelion.drivers.config import DriverSettings, load_crazyflies
from dandelion.sim.server import SimServer

HOVER_M = 0.5


def spread(n):
    """Initial positions 0.6 m apart (the sim crashes drones closer than 0.1 m)."""
    return [[0.6 * (i % 5), 0.6 * (i // 5), 0.0] for i in range(n)]


def config_for(sim):
    return load_crazyflies("test", data={"crazyflies": [
        {"id": i + 1, "channel": 80, "initialPosition": p, "uri": u}
        for i, (u, p) in enumerate(zip(sim.uris, spread(sim.n)))]})


def wait_until(pred, timeout_s, step_s=0.02):
    """Poll pred() until true or timeout (a bound, not a timing claim); returns the final value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step_s)
    return pred()


class Flight:
    """A sim plus a connected driver, torn down in every case."""

    def __init__(self, n, firmware="stock", **settings):
        self.sim = SimServer(n, base_port=0, initial_positions=spread(n), firmware=firmware)
        self.sim.start()
        self.swarm = None
        try:
            self.swarm = CflibSwarm(config_for(self.sim),
                                    DriverSettings(toc_cache_dir=settings.pop("cache", ""), **settings))
            self.events = []
            self.swarm.add_listener(self.events.append)
            self.connected = self.swarm.connect()
        except BaseException:
            self.close()
            raise

    def kinds(self, drone):
        return [e.kind for e in self.events if e.drone == drone]

    def first(self, drone, kind):
        return next((e for e in self.events if e.drone == drone and e.kind is kind), None)

    def close(self):
        try:
            if self.swarm:
                self.swarm.close()
        finally:
            self.sim.stop()

    def stream(self, duration_s, target, names=None, rate_hz=100.0):
        """Send target(name, t) -> (pos, vel, acc) to each drone at rate_hz for duration_s (absolute ticks)."""
        names = list(self.swarm.drones) if names is None else names
        t0 = time.monotonic()
        k = 0
        while True:
            t = time.monotonic() - t0
            if t > duration_s:
                return
            for n in names:
                p, v, a = target(n, t)
                self.swarm.drones[n].send_setpoint(p, v, a, mode="full_state")
            k += 1
            time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))


@pytest.fixture
def flight3():
    f = Flight(3)
    yield f
    f.close()


def hover_target(f):
    home = {c.name: np.array(c.initial_position_m) for c in f.swarm.config.crazyflies}
    return lambda n, t: (home[n] + [0, 0, HOVER_M], (0, 0, 0), (0, 0, 0))


def test_connect_3_sets_params_and_logs(flight3):
    f = flight3
    assert f.connected == {"cf1": True, "cf2": True, "cf3": True}
    for i in range(3):
        assert f.sim.param(f"cf{i + 1}", "stabilizer.estimator") == 2     # Kalman, so extpos is fused
        assert f.sim.param(f"cf{i + 1}", "commander.enHighLevel") == 1
    assert f.swarm.wait_for_pose(5.0)
    truth = f.sim.truth()
    for i, d in enumerate(f.swarm.drones.values()):
        assert np.allclose(d.pose().position_m, truth.estimate[i], atol=0.05)
        assert wait_until(lambda: math.isfinite(d.health().battery_v), 3.0)
        h = d.health()
        assert h.link_up and h.battery_state is BatteryState.OK and h.supervisor_info >= 0
    assert [k for n in f.swarm.drones for k in f.kinds(n)] == [HealthEventKind.CONNECTED] * 3


def test_connect_10_uncached_then_cached():
    cache = tempfile.mkdtemp(prefix="dandelion-toc-")
    sim = SimServer(10, base_port=0, initial_positions=spread(10))
    sim.start()
    try:
        for attempt in ("uncached", "cached"):
            swarm = CflibSwarm(config_for(sim), DriverSettings(toc_cache_dir=cache))
            try:
                assert all(swarm.connect().values()), attempt
                assert swarm.wait_for_pose(5.0)
                assert all(d.health().link_up for d in swarm.drones.values())
            finally:
                swarm.close()
            import os
            assert len([p for p in os.listdir(cache) if p.endswith(".json")]) == 2  # log and param TOC
    finally:
        sim.stop()


def test_takeoff_hover_trajectory_land(flight3):
    f = flight3
    home = {c.name: np.array(c.initial_position_m) for c in f.swarm.config.crazyflies}
    assert all(f.swarm.takeoff(HOVER_M, 1.0).values())
    assert wait_until(lambda: all(d.mode is FlightMode.HOVER for d in f.swarm.drones.values()), 3.0)
    time.sleep(0.3)
    z = f.sim.truth().position[:, 2]
    assert np.allclose(z, HOVER_M, atol=0.08), z   # HL takeoff ends at rest at the target height
    # A 0.25 m circle at 0.4 Hz, full state (feed-forward velocity and acceleration), for one period.
    r, w = 0.25, 2 * math.pi * 0.4

    def circle(n, t):
        c = home[n] + [0, 0, HOVER_M]
        s = min(1.0, t / 0.5)  # ramp the radius in over 0.5 s: no step at the start
        p = c + s * r * np.array([math.cos(w * t) - 1, math.sin(w * t), 0])
        v = s * r * w * np.array([-math.sin(w * t), math.cos(w * t), 0])
        a = s * r * w * w * np.array([-math.cos(w * t), -math.sin(w * t), 0])
        return p, v, a
    errors, seen = [], []
    t0 = time.monotonic()

    def record():
        t = time.monotonic() - t0
        truth = f.sim.truth()
        seen.append(truth.position.copy())
        for i, n in enumerate(f.swarm.drones):
            if t > 1.0:  # past the radius ramp-in (its derivative is not fed forward)
                errors.append(np.linalg.norm(truth.position[i] - circle(n, t)[0]))
    sampler = f.swarm.sched.every(0.05, record)
    try:
        f.stream(2.5, circle)
    finally:
        sampler.cancel()
    assert all(d.mode is FlightMode.STREAMING for d in f.swarm.drones.values())
    # The drones really flew the circle (0.5 m across in x and y) ...
    seen = np.array(seen)
    span = seen.max(axis=0) - seen.min(axis=0)
    assert (span[:, :2] > 0.35).all() and (span[:, 2] < 0.1).all(), span
    # ... and followed it: once on the circle the sim's closed loop stays within ~0.05 m of a 0.63 m/s
    # target (wrong units or frames would be metres off). The bound is loose on purpose: the sim's
    # physics thread shares this process (and the GIL) with cflib, and on a loaded 2-core machine its
    # stalls show up as tracking error (0.03 m p90 idle, 0.14 m seen at load 4).
    assert np.percentile(errors, 90) < 0.2 and max(errors) < 0.3, np.round(errors, 3)
    assert all(f.swarm.land(1.0).values())
    assert wait_until(lambda: not f.sim.truth().motors_on.any(), 4.0)
    assert np.allclose(f.sim.truth().position[:, 2], 0.0, atol=0.03)
    assert not f.sim.collisions
    assert all(d.counters["setpoints"] > 200 for d in f.swarm.drones.values())


def test_a_stream_issued_after_a_retakable_land_takes_the_drone_back(flight3):
    """cf1 and cf2 land (3 s) from a hover: cf1's land retakable, cf2's final. A setpoint issued before cf1's
    land leaves it landing; streamed setpoints issued after it take cf1 back (the software Crazyflie's
    commander streams again: CRTP priority, the high-level planner stopped) and it stops descending, while
    cf2 refuses the same stream and lands."""
    from dandelion.sim.commander import PRIO_CRTP
    from dandelion.sim.planner import PlannerState
    f = flight3
    cf1, cf2 = f.swarm.drones["cf1"], f.swarm.drones["cf2"]
    fw1 = f.sim.firmware("cf1")
    assert all(f.swarm.takeoff(HOVER_M, 1.0).values())
    assert wait_until(lambda: all(d.mode is FlightMode.HOVER for d in f.swarm.drones.values()), 3.0)
    time.sleep(0.3)
    t_land = f.swarm.clock()
    assert cf1.land(3.0, retakable=True) and cf2.land(3.0)
    before = f.swarm.clock()
    while f.swarm.clock() - before < 0.3:          # issued before the land, arriving after it
        assert cf1.send_setpoint((0.0, 0.0, HOVER_M), issued_s=t_land - 0.05) is False
        time.sleep(0.02)
    assert cf1.mode is FlightMode.LANDING and fw1.planner.state is PlannerState.LANDING and fw1.priority != PRIO_CRTP
    assert wait_until(lambda: f.sim.truth().position[0, 2] < HOVER_M - 0.03, 2.0), f.sim.truth().position[0]
    # Taken back where it is, as the land watch does: it stops there.
    hold = {n: f.sim.truth().position[i].copy() for i, n in enumerate(("cf1", "cf2"))}
    t_back = f.swarm.clock()
    z_back = hold["cf1"][2]
    accepted = {"cf1": 0, "cf2": 0}
    while f.swarm.clock() - t_back < 3.0:          # past the end of both lands
        for n, d in (("cf1", cf1), ("cf2", cf2)):
            accepted[n] += d.send_setpoint(hold[n], issued_s=f.swarm.clock())
        time.sleep(0.01)
    assert accepted["cf1"] > 0 and accepted["cf2"] == 0, accepted
    assert cf1.mode is FlightMode.STREAMING and fw1.priority == PRIO_CRTP and fw1.planner.is_idle()
    back = f.first("cf1", HealthEventKind.LAND_TAKEN_BACK)
    assert back is not None and f.first("cf2", HealthEventKind.LAND_TAKEN_BACK) is None
    truth = f.sim.truth()
    # The land would have put it on the floor by now; streamed, it holds the height it was taken back at
    # (0.05 m: the hold's settling after a descent at ~0.2 m/s and the estimate's noise).
    assert truth.motors_on[0] and abs(truth.position[0, 2] - z_back) < 0.05, (truth.position[0], z_back)
    assert not truth.motors_on[1] and truth.position[1, 2] < 0.03, truth.position[1]
    assert "final" in cf2.stream_refusal or "idle" in cf2.stream_refusal, cf2.stream_refusal
    assert cf1.land(1.0)
    assert wait_until(lambda: not f.sim.truth().motors_on[0], 3.0)
    assert not f.sim.collisions


def test_mocap_reaches_the_estimator_as_extpos(flight3):
    """Mocap says cf1 is 0.2 m further along x than it is: its logged estimate must follow the mocap."""
    f = flight3
    d = f.swarm.drones["cf1"]
    fw = f.sim.firmware("cf1")
    count0 = fw.extpos_count
    offset = np.array([0.2, -0.1, 0.0])
    t0 = time.monotonic()
    n_sent = 0
    while time.monotonic() - t0 < 0.5:   # ~200 Hz mocap; the driver forwards at most extpos_rate_hz=100
        p = f.sim.truth().position[0] + offset
        d.send_extpose(p, (0, 0, 0, 1))
        n_sent += 1
        time.sleep(0.005)
    elapsed = time.monotonic() - t0
    time.sleep(0.2)
    truth = f.sim.truth()
    assert np.allclose(fw.extpos, truth.position[0] + offset, atol=0.01)
    assert np.allclose(truth.estimate[0], truth.position[0] + offset, atol=0.02)
    assert np.allclose(d.pose().position_m, truth.position[0] + offset, atol=0.03)
    # Every pose the driver counts as sent reached the firmware, and never more than the bucket allows
    # (100 Hz x elapsed + 2 tokens + the held pose; its arithmetic: tests/unit/test_driver_logic.py). On a
    # loaded machine this loop may offer less than 100 Hz, so thinning itself is not asserted here.
    forwarded = fw.extpos_count - count0
    assert forwarded == d.counters["extpos"]
    assert 0 < forwarded <= min(n_sent, 100.0 * elapsed + 3), (forwarded, n_sent, elapsed)


# The sim's sound task runs on a 10 ms grid (firmware), a param write takes one UDP round trip, and the
# scheduler wakes within a few ms: 40 ms bounds them together with room for a loaded 2-core machine,
# and is still well below the 151 ms half period of the 3.3 Hz gate.
EDGE_TOL_S = 0.04


def edges_after(sim, drone, t0):
    """The sim's edges since t0; the sim stamps an edge with its 10 ms sound-timer grid point, which can
    precede the param's arrival by up to one tick, hence the 20 ms look-back."""
    return [(e.time_s, e.on, e.freq_hz) for e in sim.vibration_edges(drone, since_s=t0 - 0.02)]


def test_vibration_firmware_tone_100hz_and_8hz(flight3):
    f = flight3
    d = f.swarm.drones["cf2"]
    t0 = time.monotonic()
    assert d.health().vibration_actuator == "stock"
    assert d.set_vibration(True, 100.0, 0.3) == "firmware"
    assert wait_until(lambda: len(edges_after(f.sim, "cf2", t0)) >= 2, 2.0)
    assert f.sim.param("cf2", "sound.freq") == 100
    (t_on, on1, f1), (t_off, on2, _) = edges_after(f.sim, "cf2", t0)[:2]
    assert on1 and not on2 and f1 == pytest.approx(100.0, rel=0.01)
    assert abs(t_on - t0) < EDGE_TOL_S and abs(t_off - (t0 + 0.3)) < EDGE_TOL_S
    t1 = time.monotonic()
    assert d.set_vibration(True, 8.0) == "firmware" and d.health().vibration_mode == "firmware"
    assert wait_until(lambda: [e for e in edges_after(f.sim, "cf2", t1) if e[1]], 2.0)
    assert [e for e in edges_after(f.sim, "cf2", t1) if e[1]][0][2] == pytest.approx(8.0, rel=0.01)
    assert d.set_vibration(False) == "off"
    assert wait_until(lambda: not f.sim.truth().vibrating[1], 2.0)


def test_vibration_gated_3_3hz_edges_match_commanded_times(flight3):
    f = flight3
    d = f.swarm.drones["cf3"]
    t0 = time.monotonic()
    assert d.set_vibration(True, 3.3, 1.0) == "gated"
    assert d.health().vibration_mode == "gated"
    assert wait_until(lambda: len(edges_after(f.sim, "cf3", t0)) >= 8, 3.0)
    time.sleep(0.2)
    got = edges_after(f.sim, "cf3", t0)
    sent = [(t, on) for t, on, _ in d.vibration_sent if t >= t0]
    # Plan: on at t0 + k/6.6 s (k even), off at odd k, closing off at t0 + 1 s: 4 on, 4 off edges.
    assert [on for _, on, _ in got] == [True, False] * 4, got
    assert [on for _, on in sent] == [True, False] * 4
    half = 0.5 / 3.3
    planned = [t0 + k * half for k in range(7)] + [t0 + 1.0]
    for (t_sim, _, _), (t_sent, _), t_plan in zip(got, sent, planned):
        assert abs(t_sent - t_plan) < EDGE_TOL_S, (t_sent - t_plan)
        # Causality, up to the sim's stamping: it stamps an edge with its sound-timer grid point, and its physics
        # step may run behind the clock, so an edge can be stamped up to ~2 ticks before the write arrived.
        assert abs(t_sim - t_sent) < EDGE_TOL_S and t_sim >= t_sent - 0.025, (t_sim - t_sent)
    # While on, the deck is driven at the carrier (a continuous ERM drive), not at 3.3 Hz.
    assert all(fr > 1000 for _, on, fr in got if on)
    assert wait_until(lambda: not f.sim.truth().vibrating[2], 2.0)


# ------------------------------------------------------------------ the modified (dandelion) firmware
@pytest.fixture
def flight_modified():
    f = Flight(2, firmware="dandelion")
    yield f
    f.close()


def test_modified_firmware_is_detected_and_renders_every_frequency_directly(flight_modified):
    f = flight_modified
    d = f.swarm.drones["cf1"]
    assert all(f.connected.values())
    assert d.health().vibration_actuator == "modified"
    assert "modified firmware" in f.first("cf1", HealthEventKind.CONNECTED).message
    # The drive shaping is written (and confirmed) at connect: the settings' defaults, 40 ms each.
    assert "vibro.kick=40 ms, vibro.brake=40 ms" in f.first("cf1", HealthEventKind.CONNECTED).message
    assert (f.sim.param("cf1", "vibro.kick"), f.sim.param("cf1", "vibro.brake")) == (40, 40)
    for freq in (3.3, 100.0):   # 3.3 Hz: gated on the stock firmware; 100 Hz: the texture range
        t0 = time.monotonic()
        assert d.set_vibration(True, freq, 0.4) == "modified" and d.health().vibration_mode == "modified"
        assert wait_until(lambda: len(edges_after(f.sim, "cf1", t0)) >= 2, 2.0)
        time.sleep(0.1)      # a gate would have made more edges by now (3.3 Hz: one every 152 ms)
        got = [(t, on, fr) for t, on, fr in edges_after(f.sim, "cf1", t0) if t >= t0]
        sent = [(t, on) for t, on, _ in d.vibration_sent if t >= t0]
        # One on edge at the commanded frequency (float32-exact), one off edge: no host gating.
        assert [on for _, on, _ in got] == [True, False] and [on for _, on in sent] == [True, False], got
        assert got[0][2] == pytest.approx(freq, rel=1e-6)
        for (t_sim, _, _), (t_sent, _) in zip(got, sent):
            # The modified firmware applies a write when it arrives: never before it was sent. The bound is
            # EDGE_TOL_S (one UDP round trip plus scheduling on a loaded 2-core machine).
            assert t_sent <= t_sim < t_sent + EDGE_TOL_S, (t_sim - t_sent)
        assert abs(sent[1][0] - (t0 + 0.4)) < EDGE_TOL_S
        assert f.sim.param("cf1", "vibro.freq") == 0.0 and f.sim.param("cf1", "sound.effect") == 0
        assert wait_until(lambda: not f.sim.truth().vibrating[0], 2.0)
