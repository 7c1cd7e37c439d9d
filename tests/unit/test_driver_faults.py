"""Faults through the real cflib against the software Crazyflie: a drone that dies, one that hangs, 5 %
packet loss, a battery going critical, setpoints that stop coming, an emergency stop. Each is detected and
reported as an event within a stated bound, and the other drones keep flying.

Bounds (asserted generously; they fail only if detection is missing or far too late):
- die: cflib's connection_lost (~80 ms on UDP) or our watchdog (link_timeout_s = 0.5 s): within 2 s.
- hang: only our watchdog can see it (crtp.md): link_timeout_s + one 10 ms tick; asserted within 2 s.
- battery critical: the sim's low-passed vbat (tau 0.5 s) crosses the critical threshold, then 3 status
  samples at 10 Hz: within 8 s of setting a nearly empty battery.
"""
import threading
import time

import numpy as np
import pytest

from dandelion.drivers.base import HealthEventKind, FlightMode, LinkState
from test_driver_sim import HOVER_M, Flight, wait_until


class Streamer:
    """Streams hover setpoints over each drone's start position at 50 Hz from a thread (the swarm node's role)."""

    def __init__(self, f, names):
        self.f, self.names = f, list(names)
        self.home = {c.name: np.array(c.initial_position_m) + [0, 0, HOVER_M] for c in f.swarm.config.crazyflies}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        t0, k = time.monotonic(), 0
        while not self._stop.is_set():
            for n in list(self.names):
                self.f.swarm.drones[n].send_setpoint(self.home[n])
            k += 1
            self._stop.wait(max(0.0, t0 + k * 0.02 - time.monotonic()))

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2.0)


def take_off(f, names=None):
    assert all(f.swarm.takeoff(HOVER_M, 1.0, names).values())
    assert wait_until(lambda: all(f.swarm.drones[n].mode is FlightMode.HOVER
                                  for n in (names or f.swarm.drones)), 3.0)


def flying(f, names):
    """True when each named drone's motors are on and it is within 0.1 m of its hover height (sim truth)."""
    t = f.sim.truth()
    idx = [t.names.index(n) for n in names]
    return bool(t.motors_on[idx].all() and np.allclose(t.position[idx, 2], HOVER_M, atol=0.1))


def why(f, names):
    """The sim firmware's own account (lock reasons, landings) and our events: the message of a failure."""
    return {n: (f.sim.firmware(n).events[-4:], [str(e) for e in f.events if e.drone == n][-4:]) for n in names}


def event_delay(f, drone, kinds, t0, timeout_s):
    """Seconds from t0 to the first event of `kinds` for `drone` (waits up to timeout_s), or None."""
    ev = wait_until(lambda: next((e for e in f.events if e.drone == drone and e.kind in kinds and e.t_s >= t0),
                                 None), timeout_s)
    return None if ev is None else ev.t_s - t0


BAT_DEFER_S = 1.0


@pytest.fixture
def flight4():
    # Thresholds 3.5 / 3.2 V (configurable): a battery at 8 % sags to ~3.1 V at hover, critical here, and stays
    # well clear of the sim's own shutdown (< 3.0 V for 1 s), which would lock the motors before we land. The
    # drones are streamed to, so a critical battery's land waits battery_land_defer_s for the streamer's own.
    f = Flight(4, land_duration_s=1.0, battery_low_v=3.5, battery_critical_v=3.2, battery_land_defer_s=BAT_DEFER_S)
    yield f
    f.close()


def test_die_hang_and_battery_critical_the_others_keep_flying(flight4):
    f = flight4
    assert all(f.connected.values())
    take_off(f)
    with Streamer(f, f.swarm.drones):
        time.sleep(0.5)
        assert flying(f, ["cf1", "cf2", "cf3", "cf4"]), why(f, ["cf1", "cf2", "cf3", "cf4"])

        # cf2 dies: its port closes (cflib sees connection refused).
        t_kill = time.monotonic()
        f.sim.kill("cf2")
        d = event_delay(f, "cf2", (HealthEventKind.LINK_LOST, HealthEventKind.LINK_DEAD), t_kill, 5.0)
        assert d is not None and d < 2.0, (d, why(f, ["cf2"]))
        assert f.swarm.drones["cf2"].health().summary in ("link_lost", "link_dead")

        # cf3 hangs: the port stays open and silent; cflib never notices, the watchdog must.
        t_hang = time.monotonic()
        f.sim.set_fault("cf3", hang=True)
        d = event_delay(f, "cf3", (HealthEventKind.LINK_DEAD,), t_hang, 5.0)
        assert d is not None and 0.4 < d < 2.0, (d, why(f, ["cf3"]))   # not before the 0.5 s timeout (minus log-period jitter)
        assert f.swarm.drones["cf3"].health().link_state is LinkState.DEAD
        assert HealthEventKind.LINK_LOST not in f.kinds("cf3")
        f.sim.set_fault("cf3", hang=False)
        assert event_delay(f, "cf3", (HealthEventKind.LINK_RESTORED,), t_hang, 5.0) is not None

        # cf4's battery nearly empty: under hover load it sags below 3.2 V -> critical -> the driver lands it.
        t_bat = time.monotonic()
        f.sim.set_battery("cf4", 0.08)
        d = event_delay(f, "cf4", (HealthEventKind.BATTERY_CRITICAL,), t_bat, 10.0)
        assert d is not None and d < 8.0, (d, why(f, ["cf4"]))
        assert event_delay(f, "cf4", (HealthEventKind.AUTO_LAND,), t_bat, BAT_DEFER_S + 2.0) is not None
        assert wait_until(lambda: not f.sim.truth().motors_on[3], 4.0), "cf4 must have landed"
        assert f.swarm.drones["cf4"].send_setpoint((1.8, 0, HOVER_M)) is False  # landing: streams ignored

        # The dead drone is reported, not spammed: a handful of events, not one per tick.
        assert len(f.kinds("cf2")) < 8, f.kinds("cf2")
        # Through all of it cf1 kept flying, untouched: no event but its connect.
        assert flying(f, ["cf1"]), why(f, ["cf1"])
        assert f.kinds("cf1") == [HealthEventKind.CONNECTED], why(f, ["cf1"])
        assert f.swarm.drones["cf1"].health().summary == "ok"
    f.swarm.land(1.0, ["cf1", "cf3"])


def test_five_percent_packet_loss_with_resending(monkeypatch, tmp_path):
    """5 % loss each way on every drone from the end of cflib's handshake; cflib's 0.2 s resend (off by
    default over UDP) carries the connect and the param writes; the watchdog does not cry wolf; the drones
    fly and vibrate. The TOCs come from a cache a lossless connect warmed, as on a lab's second connect: an
    uncached connect is ~1150 round trips, each lost one waiting 0.2 s (~30 s per drone); the cached one
    still fetches every parameter's value through the loss (tests/unit/test_sim_cflib.py connects one drone
    cached through 10 % loss)."""
    cache = str(tmp_path)
    Flight(3, cache=cache).close()
    from cflib.crtp.udpdriver import UdpDriver
    orig = UdpDriver.__init__

    def init(self):
        orig(self)
        self.needs_resending = True
    monkeypatch.setattr(UdpDriver, "__init__", init)
    # The loss starts with the first request after cflib's handshake: cflib sends the link-source and
    # protocol-version requests without an expected reply, so losing either hangs its connect for good,
    # resending or not (a property of cflib over UDP, not of the driver).
    from dandelion.sim import server as sim_server
    from dandelion.sim import protocol as P
    orig_handle = sim_server.SimServer._handle_datagram

    def handle(self, k, data, addr):
        orig_handle(self, k, data, addr)
        if data[:2] == bytes([P.header(P.PORT_PLATFORM, 1), 0]) and self.links[k].drop == 0:
            self.set_fault(self.names[k], drop=0.05)       # the protocol version was asked: handshake done
    monkeypatch.setattr(sim_server.SimServer, "_handle_datagram", handle)
    # Every lost round trip waits cflib's 0.2 s resend: allow two minutes.
    f = Flight(3, cache=cache, land_duration_s=1.0, connect_timeout_s=120.0, params_timeout_s=120.0)
    try:
        assert all(f.connected.values()), f.events
        assert f.sim.param("cf1", "stabilizer.estimator") == 2
        take_off(f)
        with Streamer(f, f.swarm.drones):
            t0 = time.monotonic()
            assert f.swarm.drones["cf1"].set_vibration(True, 3.3, 1.0) == "gated"
            time.sleep(2.0)   # the 1 s gate and 1 s for the resends its writes may need
            assert flying(f, ["cf1", "cf2", "cf3"])
        edges = [e.on for e in f.sim.vibration_edges("cf1", since_s=t0 - 0.02)]
        sent = [on for t, on, _ in f.swarm.drones["cf1"].vibration_sent if t >= t0]
        # Every edge is a param write; cflib resends a lost one after 0.2 s and its param queue keeps the
        # order, so the motor alternates and ends off. A resent write can land in the same 10 ms sound tick
        # as the next one, which then renders no pulse: at least 2 of the 4 pulses must show.
        assert sent == [True, False] * 4
        assert edges[:1] == [True] and edges[-1] is False and len(edges) >= 4, edges
        assert all(a != b for a, b in zip(edges, edges[1:])), edges
        assert sum(f.sim.link_stats(n)["dropped"] for n in f.sim.names) > 0
        bad = [e for e in f.events if e.kind in (HealthEventKind.LINK_DEAD, HealthEventKind.LINK_LOST)]
        assert not bad, bad
    finally:
        f.close()


def test_setpoints_stop_hold_and_emergency_stop():
    """Against the sim: the hold's HL go_to keeps the drone at the last setpoint, and the emergency stop
    stops the motors. When each command goes out (timeouts, the hold's land): tests/unit/test_driver_logic.py."""
    f = Flight(2, setpoint_timeout_s=0.3, hold_land_timeout_s=5.0, land_duration_s=1.0)
    try:
        take_off(f)
        home = np.array(f.swarm.config.crazyflies[0].initial_position_m)
        target = home + [0.2, 0.0, HOVER_M]
        cf1 = f.swarm.drones["cf1"]
        with Streamer(f, ["cf2"]):
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                cf1.send_setpoint(target)
                time.sleep(0.02)
            t_stop = time.monotonic()   # the swarm node "dies" for cf1
            d = event_delay(f, "cf1", (HealthEventKind.SETPOINT_TIMEOUT,), t_stop, 3.0)
            assert d is not None and 0.25 < d < 1.5, d
            assert cf1.mode is FlightMode.HOLD
            time.sleep(0.5)
            # Held at the last setpoint by the HL commander (not dropped, not back at the takeoff point).
            assert np.allclose(f.sim.truth().position[0], target, atol=0.08), f.sim.truth().position[0]
            assert f.sim.truth().motors_on[0] and HealthEventKind.AUTO_LAND not in f.kinds("cf1")
            assert flying(f, ["cf2"])
            # Emergency stop of cf2: motors off at once.
            f.swarm.emergency_stop(["cf2"])
            assert wait_until(lambda: not f.sim.truth().motors_on[1], 1.0)
            assert f.swarm.drones["cf2"].mode is FlightMode.STOPPED
            assert f.swarm.drones["cf2"].send_setpoint((0.6, 0, HOVER_M)) is False
        assert HealthEventKind.EMERGENCY_STOP in f.kinds("cf2")
    finally:
        f.close()


def test_a_send_error_inside_cflib_send_lock_does_not_deadlock():
    """cflib reports a failed send from inside Crazyflie.send_packet, with its _send_lock held, and its
    handler joins cflib's latency-ping thread, which waits for that lock: a deadlock that froze our
    streaming thread when a drone died mid-stream (and so every other drone's setpoints). Reproduced
    deterministically: hold the lock as a failing sender does until the ping thread is blocked on it, then
    report the error from that thread as UdpDriver.send_packet does. The driver hands link errors to a
    thread of their own, so the report returns, and the loss is still reported once the lock is free."""
    f = Flight(1)
    try:
        drone = f.swarm.drones["cf1"]
        cf = drone.cf
        assert cf.link_statistics.latency._ping_thread_instance.is_alive()  # cflib pings every 0.1 s
        returned = threading.Event()

        def failing_sender():
            with cf._send_lock:
                time.sleep(0.3)  # the ping thread's next ping() now waits for this lock
                cf._link_error_cb("UdpDriver: Could not send packet to Crazyflie\nException: simulated")
                returned.set()
        t_err = time.monotonic()
        th = threading.Thread(target=failing_sender, daemon=True)
        th.start()
        # Generous bounds: without the hand-off this never returns (the test would hang without them).
        assert returned.wait(10.0), "the link-error report deadlocked inside cflib's send lock"
        th.join(5.0)
        d = event_delay(f, "cf1", (HealthEventKind.LINK_LOST,), t_err, 10.0)
        assert d is not None, f.events
        assert drone.monitor.link_state is LinkState.LOST
    finally:
        f.close()
