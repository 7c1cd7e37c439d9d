"""The cflib driver's own logic in stepped time: a fake Crazyflie link (made by the driver's factory) and a
fake clock, no UDP, no sleeps. What is checked here is what the driver decides and sends: the extpos token
bucket, the setpoint keep-alive, timeout, hold and land, the link watchdog, which commands a flight mode
accepts, the vibromotor's interface choice, gate edges and refusals, and the swarm's isolation of a failing
drone. tests/unit/test_driver_sim.py and test_driver_faults.py check the same paths end to end against the
software Crazyflie through the real cflib.
"""
import math
import struct
from types import SimpleNamespace

import pytest

from cflib.utils.callbacks import Caller
from cflib.utils.encoding import compress_quaternion

from dandelion.drivers.base import HealthEventKind, FlightMode, LinkState
from dandelion.drivers.cflib_drone import CflibDrone
from dandelion.drivers.cflib_swarm import CflibSwarm
from dandelion.drivers.config import ConfigError, DriverSettings, load_crazyflies
from dandelion.drivers.hl_checks import POLY4D_PIECE_BYTES, TrajectoryPiece
from dandelion.drivers.scheduler import GatePlan, Scheduler
from dandelion.drivers.vibration import VibrationActuator, VibrationMode

TICK_S = 0.01   # the swarm's 100 Hz tick
STOCK_PARAMS = ("stabilizer.estimator", "commander.enHighLevel", "sound.effect", "sound.freq")
MODIFIED_PARAMS = STOCK_PARAMS + ("vibro.freq", "vibro.kick", "vibro.brake")
LOG_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw",
            "pm.vbat", "pm.state", "supervisor.info")


class Clock:
    def __init__(self, t_s=100.0):
        self.t_s = t_s

    def __call__(self):
        return self.t_s


class SteppedScheduler:
    """The driver's scheduler interface (call_at, call_later) on the pure heap, run by step()."""

    def __init__(self, clock):
        self.clock, self.heap = clock, Scheduler()

    def call_at(self, t_s, fn, *args):
        return self.heap.call_at(t_s, fn, *args)

    def call_later(self, delay_s, fn, *args):
        return self.heap.call_at(self.clock() + delay_s, fn, *args)

    def run_due(self):
        for job in self.heap.pop_due(self.clock()):
            job.fn(*job.args)


class Toc:
    """cflib's Toc shape as the driver reads it: toc[group][name]."""

    def __init__(self, names):
        self.toc = {}
        for n in names:
            group, _, var = n.partition(".")
            self.toc.setdefault(group, {})[var] = object()


class Recorder:
    """Records every method call on it as (t_s, 'part.method', args) into the link's `sent`."""

    def __init__(self, link, part):
        self._link, self._part = link, part

    def __getattr__(self, method):
        def call(*args):
            self._link.sent.append((self._link.clock(), f"{self._part}.{method}", args))
        return call


class FakeParam:
    def __init__(self, link, names):
        self.link, self.toc, self.values, self.callbacks = link, Toc(names), {}, {}
        self.echo = True

    def set_value(self, name, value):
        self.values[name] = value
        self.link.sent.append((self.link.clock(), "param", (name, value)))
        if self.echo:   # the drone echoes the write (here on the caller's thread, at once)
            for cb in list(self.callbacks.get(name, [])):
                cb(name, str(value))

    def add_update_callback(self, group, name, cb):
        self.callbacks.setdefault(f"{group}.{name}", []).append(cb)

    def remove_update_callback(self, group, name, cb):
        self.callbacks[f"{group}.{name}"].remove(cb)


class FakeLog:
    def __init__(self, names):
        self.toc, self.blocks = Toc(names), []

    def add_config(self, lc):
        lc.cf = SimpleNamespace(link=None)   # LogConfig.start then sends nothing
        self.blocks.append(lc)

    def deliver(self, block_name, data):
        lc = next(b for b in self.blocks if b.name == block_name)
        lc.data_received_cb.call(0, data, lc)


class FakeTrajectoryMemory:
    """cflib's TrajectoryMemory as the driver uses it: write_data packs `trajectory` and answers `answer`
    ("ok" | "fail" | "silent") on the caller's thread, at once."""

    def __init__(self, size=4096):
        self.size, self.trajectory, self.writes, self.answer = size, [], [], "ok"

    def write_data(self, write_finished_cb, write_failed_cb=None, start_addr=0):
        data = b"".join(bytes(e.pack()) for e in self.trajectory)
        self.writes.append((start_addr, data))
        if self.answer == "ok":
            write_finished_cb(self, start_addr)
        elif self.answer == "fail":
            write_failed_cb(self, start_addr)
        return len(data)


class FakeMem:
    TYPE_TRAJ = 0x12

    def __init__(self):
        self.trajectory = FakeTrajectoryMemory()

    def get_mems(self, mem_type):
        return [self.trajectory] if mem_type == self.TYPE_TRAJ else []


class FakeCrazyflie:
    """The part of cflib's Crazyflie the driver uses. open_link answers at once: `answer` = "ok" | "refuse"."""

    def __init__(self, clock, params=STOCK_PARAMS, log_vars=LOG_VARS, answer="ok"):
        self.clock, self.answer, self.sent, self.link, self.closed = clock, answer, [], None, 0
        self.connected, self.fully_connected = Caller(), Caller()
        self.connection_failed, self.connection_lost, self.packet_received = Caller(), Caller(), Caller()
        self.param, self.log, self.mem = FakeParam(self, params), FakeLog(log_vars), FakeMem()
        for part in ("commander", "high_level_commander", "extpos", "supervisor"):
            setattr(self, part, Recorder(self, part))

    def open_link(self, uri):
        if self.answer == "refuse":
            self.connection_failed.call(uri, "Connection refused\nmore")
            return
        self.link = object()
        self.connected.call(uri)
        self.fully_connected.call(uri)

    def close_link(self):
        self.link, self.closed = None, self.closed + 1

    def packet(self):
        self.packet_received.call(SimpleNamespace())

    def calls(self, what, since_s=-math.inf):
        return [(t, args) for t, name, args in self.sent if name == what and t >= since_s]

    def writes(self, param, since_s=-math.inf):
        return [(t, args[1]) for t, args in self.calls("param", since_s) if args[0] == param]


class Factory:
    """The driver's factory idiom: construct(uri) -> a Crazyflie; here fakes, kept by uri."""

    def __init__(self, clock, **per_uri):
        self.clock, self.per_uri, self.made = clock, per_uri, {}

    def construct(self, uri):
        self.made[uri] = FakeCrazyflie(self.clock, **self.per_uri.get(uri, {}))
        return self.made[uri]


def config(n=1):
    return load_crazyflies("test", data={"crazyflies": [
        {"id": i + 1, "channel": 80, "initialPosition": [0.6 * i, 0, 0], "uri": f"udp://127.0.0.1:{19900 + i}"}
        for i in range(n)]})


class Rig:
    """One CflibDrone on a fake link, a fake clock and a stepped scheduler; `events` collects its events."""

    def __init__(self, connect=True, **kw):
        fake = {k: kw.pop(k) for k in ("params", "log_vars", "answer") if k in kw}
        self.clock = Clock()
        self.sched = SteppedScheduler(self.clock)
        self.events = []
        cfg = config(1).crazyflies[0]
        self.factory = Factory(self.clock, **{cfg.uri: fake})
        self.drone = CflibDrone(cfg, DriverSettings(**kw), self.sched, self.events.append, self.clock, self.factory)
        self.cf = self.factory.made[cfg.uri]
        if connect:
            assert self.drone.connect(), self.events

    def step(self, duration_s, packets=True):
        """Advance time in 10 ms ticks: scheduler jobs, then the drone's tick; the drone's log packets arrive
        every tick unless packets=False (a hung peer)."""
        end = self.clock.t_s + duration_s - 1e-9
        while self.clock.t_s < end:
            self.clock.t_s = round(self.clock.t_s + TICK_S, 9)
            if packets and self.cf.link is not None:
                self.cf.packet()
            self.sched.run_due()
            self.drone.tick(self.clock.t_s)

    def kinds(self):
        return [e.kind for e in self.events]

    def take_off(self):
        assert self.drone.takeoff(0.5, 1.0)
        self.step(1.0)
        assert self.drone.mode is FlightMode.HOVER


# ------------------------------------------------------------------ connect
def test_connect_sets_kalman_and_hl_commander_confirmed_and_starts_both_log_blocks():
    r = Rig()
    assert r.cf.param.values["stabilizer.estimator"] == 2 and r.cf.param.values["commander.enHighLevel"] == 1
    blocks = {lc.name: [v.name for v in lc.variables] + list(lc.default_fetch_as) for lc in r.cf.log.blocks}
    assert blocks["dandelion_pose"] == ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw"]
    assert blocks["dandelion_status"] == ["pm.vbat", "pm.state", "supervisor.info"]
    assert r.kinds() == [HealthEventKind.CONNECTED] and r.drone.monitor.link_state is LinkState.UP
    assert r.drone.health().vibration_actuator == "stock"


def test_a_refused_link_fails_with_its_reason_and_is_closed():
    r = Rig(connect=False, answer="refuse")
    assert r.drone.connect() is False
    assert r.drone.monitor.link_state is LinkState.FAILED and r.cf.closed == 1
    assert r.kinds() == [HealthEventKind.CONNECT_FAILED] and r.events[0].message.endswith("Connection refused")


def test_a_param_write_without_echo_fails_within_its_timeout_and_the_connect_still_completes():
    r = Rig(connect=False, param_set_timeout_s=0.01)
    r.cf.param.echo = False
    assert r.drone.connect()
    failed = [e.message for e in r.events if e.kind is HealthEventKind.COMMAND_FAILED]
    assert any("stabilizer.estimator=2: no echo" in m for m in failed), failed


def test_pose_log_gives_position_and_yaw_and_decodes_the_compressed_quaternion():
    r = Rig()
    r.cf.log.deliver("dandelion_pose", {"stateEstimate.x": 1.0, "stateEstimate.y": 2.0, "stateEstimate.z": 0.5,
                                        "stateEstimate.yaw": 90.0})
    p = r.drone.pose()
    assert p.position_m == (1.0, 2.0, 0.5) and p.quaternion == pytest.approx((0, 0, math.sqrt(0.5), math.sqrt(0.5)))
    q = (0.1, -0.2, 0.3, math.sqrt(1 - 0.14))
    r.cf.log.deliver("dandelion_pose", {"stateEstimate.x": 0.0, "stateEstimate.y": 0.0, "stateEstimate.z": 0.0,
                                        "stateEstimateZ.quat": compress_quaternion(q)})
    assert r.drone.pose().quaternion == pytest.approx(q, abs=0.01)


# ------------------------------------------------------------------ extpos token bucket
def test_extpos_bucket_passes_a_jittery_mocap_at_the_rate_at_once():
    r = Rig(extpos_rate_hz=100.0)
    sent = 0
    for k in range(100):   # 100 Hz on average, alternately 5 ms early and late
        r.clock.t_s += 0.005 if k % 2 else 0.015
        assert r.drone.send_extpose((0.1, 0.2, 0.3), (0, 0, 0, 1))
        sent = len(r.cf.calls("extpos.send_extpose"))
        assert sent == k + 1, k       # each one out in the call itself, none held
    assert r.drone.counters["extpos"] == 100


def test_extpos_bucket_thins_a_faster_mocap_and_the_held_pose_goes_out_on_the_next_tick():
    r = Rig(extpos_rate_hz=100.0)
    t0 = r.clock.t_s
    for k in range(300):   # 300 Hz for 1 s
        r.clock.t_s = t0 + k / 300.0
        r.drone.send_extpose((k, 0, 0), (0, 0, 0, 1))
        if k % 3 == 2:
            r.drone.tick(r.clock.t_s)
    out = r.cf.calls("extpos.send_extpose")
    # At most rate x elapsed + the 2-token bucket; and the rate is used (within a tick of it).
    assert 98 <= len(out) <= 100 * 1.0 + 2, len(out)
    # The last pose offered is held, not lost: the next tick after a token is free sends it.
    r.clock.t_s += 0.02
    r.drone.tick(r.clock.t_s)
    assert r.cf.calls("extpos.send_extpose")[-1][1][0] == 299


def test_extpos_drops_and_counts_nan_and_non_unit_quaternions_and_normalises_near_unit_ones():
    r = Rig()
    assert not r.drone.send_extpose((math.nan, 0, 0), (0, 0, 0, 1))
    assert not r.drone.send_extpose((0, 0, 0), (0, 0, 0, 3.0))
    assert not r.drone.send_extpose((0, 0), (0, 0, 0, 1))
    assert r.drone.counters["extpos_dropped"] == 3 and not r.cf.calls("extpos.send_extpose")
    assert r.drone.send_extpose((0, 0, 0), (0, 0, 0, 1.02))
    assert r.cf.calls("extpos.send_extpose")[0][1][3:] == pytest.approx((0, 0, 0, 1.0))


# ------------------------------------------------------------------ setpoints: gating, keep-alive, timeout
def test_streams_are_refused_until_takeoff_while_landing_and_after_an_emergency_stop():
    r = Rig()
    assert r.drone.send_setpoint((0, 0, 0.5)) is False                     # idle on the ground
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5)) and r.drone.mode is FlightMode.STREAMING
    assert r.drone.land(1.0)
    # Streaming was in control: notify-setpoint-stop goes out before the HL land.
    assert [n for _, n, _ in r.cf.sent[-2:]] == ["commander.send_notify_setpoint_stop", "high_level_commander.land"]
    assert r.drone.send_setpoint((0, 0, 0.5)) is False and r.drone.mode is FlightMode.LANDING
    r.step(1.0)
    assert r.drone.mode is FlightMode.IDLE
    r.take_off()
    r.drone.emergency_stop()
    assert [n for _, n, _ in r.cf.sent[-3:]] == ["supervisor.send_emergency_stop", "commander.send_stop_setpoint",
                                                 "high_level_commander.stop"]
    assert r.drone.mode is FlightMode.STOPPED and r.drone.send_setpoint((0, 0, 0.5)) is False
    assert HealthEventKind.EMERGENCY_STOP in r.kinds()


def test_a_setpoint_issued_after_a_retakable_land_takes_the_drone_back_and_one_issued_before_does_not():
    r = Rig(land_take_back_margin_s=0.1)
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s)
    r.step(0.05)
    t_land = r.clock.t_s
    assert r.drone.land(1.0, retakable=True)
    r.step(0.2)
    n_sent = len(r.cf.calls("commander.send_position_setpoint"))
    # Issued before the land (it was on its way when the land came), within the margin after it, without an
    # issue time, or ahead of the driver's clock by more than the margin: the land goes on.
    for issued_s, why in ((t_land - 0.01, "before its land"), (t_land + 0.1, "before its land"),
                          (None, "no issue time"), (r.clock.t_s + 0.15, "ahead of this host's clock")):
        assert r.drone.send_setpoint((0, 0, 0.4), issued_s=issued_s) is False, issued_s
        assert r.drone.mode is FlightMode.LANDING and why in r.drone.stream_refusal, (issued_s, r.drone.stream_refusal)
    assert len(r.cf.calls("commander.send_position_setpoint")) == n_sent
    assert HealthEventKind.LAND_TAKEN_BACK not in r.kinds()
    # Issued after the land and the margin (ahead of the clock by less than the margin is the margin's case):
    # streamed at once, the drone is taken back and the land's end no longer makes it idle.
    assert r.drone.send_setpoint((0.1, 0.2, 0.4), issued_s=r.clock.t_s + 0.05)
    assert r.drone.mode is FlightMode.STREAMING
    assert r.cf.sent[-1][1:] == ("commander.send_position_setpoint", (0.1, 0.2, 0.4, 0.0))
    ev = r.events[-1]
    assert ev.kind is HealthEventKind.LAND_TAKEN_BACK and ev.severity == "warn"
    assert "issued 0.25 s after the land" in ev.message and "(0.10, 0.20, 0.40) m" in ev.message, ev.message
    for _ in range(10):                            # streamed on past the land's end: the IDLE switch is cancelled
        r.step(0.1)
        assert r.drone.send_setpoint((0.1, 0.2, 0.4), issued_s=r.clock.t_s)
    assert r.drone.mode is FlightMode.STREAMING and r.kinds().count(HealthEventKind.LAND_TAKEN_BACK) == 1
    # A new land is the new reference: what was issued after the first land but before this one is refused.
    t_first = t_land
    t_land = r.clock.t_s
    assert r.drone.land(1.0, retakable=True)
    assert r.drone.send_setpoint((0, 0, 0.4), issued_s=t_first + 1.0) is False
    assert r.drone.mode is FlightMode.LANDING
    r.step(1.0)
    assert r.drone.mode is FlightMode.IDLE
    assert r.drone.send_setpoint((0, 0, 0.4), issued_s=r.clock.t_s) is False     # landed: take off first
    assert "idle" in r.drone.stream_refusal


def test_final_lands_and_the_drivers_own_lands_are_never_taken_back():
    # A land sent without the take-back right (the node's shutdown land, the swarm API's default).
    r = Rig(setpoint_timeout_s=0.3, hold_land_timeout_s=1.0, land_duration_s=2.0)
    r.take_off()
    assert r.drone.land(2.0)
    r.step(0.5)
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s) is False
    assert "final" in r.drone.stream_refusal and r.drone.mode is FlightMode.LANDING
    # The hold timeout's land: whoever stalled must not fly the drone again on waking up.
    r.step(2.0)
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s)
    r.step(1.4)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND and r.drone.mode is FlightMode.LANDING
    r.step(0.5)
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s) is False
    assert "no setpoint in hold" in r.drone.stream_refusal
    # The battery-critical land stays final when a retakable land request (the swarm's) follows it.
    r.step(2.0)
    r.take_off()
    for _ in range(3):
        r.cf.log.deliver("dandelion_status", {"pm.vbat": 3.0, "pm.state": 0, "supervisor.info": 0})
    r.step(TICK_S)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND and r.drone.mode is FlightMode.LANDING
    r.step(0.3)
    assert r.drone.land(2.0, retakable=True)
    r.step(0.3)
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s) is False
    assert "battery critical" in r.drone.stream_refusal and r.drone.mode is FlightMode.LANDING
    # An emergency-stopped drone takes no stream, however late it was issued, nor after a land request.
    r.drone.emergency_stop()
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s + 0.05) is False
    assert "emergency" in r.drone.stream_refusal
    assert r.drone.land(2.0, retakable=True)
    r.step(0.3)
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s) is False
    assert "it was stopped when the land came" in r.drone.stream_refusal
    # Nor does a landed one: a land request on the ground opens no take-back window.
    r.step(2.0)
    assert r.drone.mode is FlightMode.IDLE and r.drone.land(2.0, retakable=True)
    r.step(0.3)
    assert r.drone.send_setpoint((0, 0, 0.5), issued_s=r.clock.t_s) is False
    assert "it was idle when the land came" in r.drone.stream_refusal and r.drone.mode is FlightMode.LANDING
    assert HealthEventKind.LAND_TAKEN_BACK not in r.kinds()


def test_malformed_and_out_of_range_setpoints_are_refused_with_an_event():
    r = Rig()
    r.take_off()
    assert r.drone.send_setpoint((0, 0, math.inf)) is False
    assert r.drone.send_setpoint((0, 0)) is False
    assert r.drone.send_setpoint("abc") is False
    assert r.drone.send_setpoint((0, 0, 0.5), (33.0, 0, 0), mode="full_state") is False   # int16 mm/s would wrap
    assert r.kinds().count(HealthEventKind.COMMAND_FAILED) == 4
    assert not r.drone.takeoff(-1, 1.0) and not r.drone.land(0.0)
    assert r.drone.send_setpoint((0, 0, 0.5), (31.0, 0, 0), mode="full_state")
    assert r.cf.calls("commander.send_full_state_setpoint")[-1][1][1] == (31.0, 0, 0)


def test_keepalive_resends_the_latest_setpoint_only_when_none_went_out():
    r = Rig(setpoint_rate_hz=100.0, setpoint_timeout_s=0.5)
    r.take_off()
    # The caller streams at 100 Hz, between the ticks: every tick finds a fresh send, the keep-alive adds nothing.
    for _ in range(50):
        r.clock.t_s += TICK_S / 2
        r.drone.send_setpoint((0.1, 0, 0.5))
        r.clock.t_s += TICK_S / 2
        r.drone.tick(r.clock.t_s)
    assert r.drone.counters["keepalive"] == 0
    # The caller slows to 10 Hz: the tick re-sends the latest at 100 Hz in between, so the firmware's 0.5 s
    # setpoint watchdog never starves.
    t0 = r.clock.t_s
    for _ in range(4):
        r.drone.send_setpoint((0.2, 0, 0.5))
        r.step(0.1)
    sent = r.cf.calls("commander.send_position_setpoint", since_s=t0)
    # 4 from the caller, and the keep-alive on each of the 40 ticks (each 10 ms after the previous send).
    assert len(sent) == 44 and r.drone.counters["keepalive"] == 40
    assert {args for _, args in sent} == {(0.2, 0, 0.5, 0.0)}
    gaps = [b[0] - a[0] for a, b in zip(sent, sent[1:])]
    assert max(gaps) == pytest.approx(TICK_S, abs=1e-6)


def test_setpoints_stop_hold_at_the_last_one_then_land():
    r = Rig(setpoint_timeout_s=0.3, hold_land_timeout_s=1.0, land_duration_s=2.0)
    r.take_off()
    r.drone.send_setpoint((0.4, -0.2, 0.6), yaw_deg=90.0)
    t_last = r.clock.t_s
    r.step(0.3)
    assert r.drone.mode is FlightMode.STREAMING            # not before the timeout
    r.step(TICK_S)
    ev = r.events[-1]
    assert ev.kind is HealthEventKind.SETPOINT_TIMEOUT and ev.t_s - t_last == pytest.approx(0.31)
    assert r.drone.mode is FlightMode.HOLD
    goto = r.cf.sent[-1][2]
    assert [n for _, n, _ in r.cf.sent[-2:]] == ["commander.send_notify_setpoint_stop", "high_level_commander.go_to"]
    assert goto == pytest.approx((0.4, -0.2, 0.6, math.pi / 2, 1.0))        # hover where it was told to be
    r.step(1.0)
    assert r.drone.mode is FlightMode.HOLD
    r.step(TICK_S)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND and r.drone.mode is FlightMode.LANDING
    assert r.cf.calls("high_level_commander.land")[-1][1] == (0.0, 2.0, 0, None)   # all groups, current yaw
    assert r.kinds().count(HealthEventKind.AUTO_LAND) == 1


def test_battery_critical_lands_from_the_scheduler_not_from_cflibs_thread():
    r = Rig(land_duration_s=1.5)
    r.take_off()
    for _ in range(3):   # three consecutive samples below battery_critical_v
        r.cf.log.deliver("dandelion_status", {"pm.vbat": 3.0, "pm.state": 0, "supervisor.info": 0})
    assert HealthEventKind.BATTERY_CRITICAL in r.kinds() and not r.cf.calls("high_level_commander.land")
    r.step(TICK_S)
    assert r.cf.calls("high_level_commander.land")[-1][1] == (0.0, 1.5, 0, None)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND



def streamed_critical(defer_s, stream_s):
    """A drone on a stream whose battery goes critical, streamed on for stream_s (as a swarm node moving it)."""
    r = Rig(land_duration_s=1.5, battery_land_defer_s=defer_s)
    r.take_off()
    r.drone.send_setpoint((0.4, -0.2, 0.6))
    for _ in range(3):   # three consecutive samples below battery_critical_v
        r.cf.log.deliver("dandelion_status", {"pm.vbat": 3.0, "pm.state": 0, "supervisor.info": 0})
    for k in range(int(round(stream_s / 0.1))):
        assert r.drone.send_setpoint((0.4 + 0.01 * k, -0.2, 0.6)) is not False
        r.step(0.1)
    return r


def test_a_streamed_drone_s_critical_battery_leaves_its_land_to_the_streamer_for_a_while():
    # The swarm node moves a battery-critical drone out of the hand's column before landing it; a land of
    # the driver's own at once would refuse that stream and bring it straight down past the fingers.
    r = streamed_critical(2.0, 1.0)                # the move clear goes through
    assert r.drone.mode is FlightMode.STREAMING and HealthEventKind.AUTO_LAND not in r.kinds()
    r.drone.land(3.0, retakable=True)              # the streamer's land, in time
    r.step(1.5)
    assert HealthEventKind.AUTO_LAND not in r.kinds() and r.drone.mode is FlightMode.LANDING
    assert r.cf.calls("high_level_commander.land")[-1][1] == (0.0, 3.0, 0, None)


def test_a_streamed_drone_with_a_critical_battery_that_nobody_lands_is_landed_by_the_driver():
    r = streamed_critical(2.0, 2.0)
    r.step(0.1)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND and r.drone.mode is FlightMode.LANDING
    assert r.cf.calls("high_level_commander.land")[-1][1] == (0.0, 1.5, 0, None)


def test_with_no_defer_a_streamed_drone_s_critical_battery_lands_it_at_once():
    r = streamed_critical(0.0, 0.0)
    r.step(TICK_S)
    assert r.kinds()[-1] is HealthEventKind.AUTO_LAND and r.drone.mode is FlightMode.LANDING


# ------------------------------------------------------------------ the link watchdog
def test_watchdog_declares_a_silent_link_dead_restores_it_and_a_lost_link_forgets_the_stream():
    r = Rig(link_timeout_s=0.5)
    r.take_off()
    r.step(1.0)
    assert r.drone.monitor.link_state is LinkState.UP
    t_quiet = r.clock.t_s
    r.step(0.5, packets=False)
    assert HealthEventKind.LINK_DEAD not in r.kinds()
    r.step(TICK_S, packets=False)
    dead = [e for e in r.events if e.kind is HealthEventKind.LINK_DEAD]
    assert len(dead) == 1 and dead[0].t_s - t_quiet == pytest.approx(0.51)
    r.step(1.0, packets=False)
    assert r.kinds().count(HealthEventKind.LINK_DEAD) == 1                       # reported once, not every tick
    assert r.drone.usable                                                  # a dead link is still open
    r.step(TICK_S)
    assert r.kinds()[-1] is HealthEventKind.LINK_RESTORED and r.drone.monitor.link_state is LinkState.UP
    r.drone.send_setpoint((0, 0, 0.5))
    r.cf.connection_lost.call(r.drone.uri, "Connection refused")
    assert r.kinds()[-1] is HealthEventKind.LINK_LOST and r.drone.mode is FlightMode.IDLE
    n = len(r.cf.sent)
    r.step(1.0, packets=False)
    assert len(r.cf.sent) == n and HealthEventKind.SETPOINT_TIMEOUT not in r.kinds()   # nothing sent on a lost link


# ------------------------------------------------------------------ the vibromotor
def effect_edges(r, since_s):
    return [(round(t - since_s, 6), v == 12) for t, v in r.cf.writes("sound.effect", since_s)]


def test_stock_firmware_tone_from_5_hz_with_a_timed_off():
    r = Rig()
    t0 = r.clock.t_s
    assert r.drone.set_vibration(True, 100.0, 0.3) == "firmware"
    assert r.cf.writes("sound.freq", t0) == [(t0, 100)] and effect_edges(r, t0) == [(0.0, True)]
    assert r.drone.health().vibration_mode == "firmware"
    r.step(0.3)
    assert effect_edges(r, t0) == [(0.0, True), (0.3, False)] and r.drone.vibration_mode is VibrationMode.OFF
    assert r.drone.set_vibration(True, 5.0) == "firmware"
    assert r.drone.set_vibration(True, 70000.0) == "refused"


def test_stock_gate_edges_at_t0_plus_k_over_2f_on_the_carrier_and_a_new_command_cancels():
    r = Rig()
    t0 = r.clock.t_s
    assert r.drone.set_vibration(True, 3.3, 1.0) == "gated"
    assert r.cf.writes("sound.freq", t0) == [(t0, 4000)]
    r.step(1.2)
    plan = [(round(t - t0, 6), on) for t, on in GatePlan(t0, 3.3, 1.0).edges()]
    assert [on for _, on in plan] == [True, False] * 4 and plan[-1][0] == pytest.approx(1.0)
    got = effect_edges(r, t0)
    assert [on for _, on in got] == [on for _, on in plan]
    # Each edge on the first 10 ms tick at or after its planned time (absolute times: no drift).
    assert all(0 <= t - tp < TICK_S + 1e-9 for (t, _), (tp, _) in zip(got, plan)), (got, plan)
    assert [on for _, on, _ in r.drone.vibration_sent] == [on for _, on in plan]
    assert r.drone.vibration_mode is VibrationMode.OFF
    t1 = r.clock.t_s
    assert r.drone.set_vibration(True, 2.0) == "gated"
    r.step(0.1)
    assert r.drone.set_vibration(False) == "off"
    r.step(1.0)
    # The gate's first edge is a scheduler job (here: the next 10 ms tick); nothing of the 2 Hz gate after off.
    assert effect_edges(r, t1) == [(0.01, True), (0.1, False)]


def test_modified_firmware_one_write_per_switch_its_range_and_its_drive_shaping():
    r = Rig(params=MODIFIED_PARAMS, vibration_kick_ms=0, vibration_brake_ms=25)
    assert r.drone.vibration_actuator is VibrationActuator.MODIFIED
    assert (r.cf.param.values["vibro.kick"], r.cf.param.values["vibro.brake"]) == (0, 25)
    assert "vibro.kick=0 ms, vibro.brake=25 ms" in r.events[0].message
    t0 = r.clock.t_s
    assert r.drone.set_vibration(True, 3.3, 0.4) == "modified"
    r.step(0.5)
    assert r.cf.writes("vibro.freq", t0) == [(t0, 3.3), (pytest.approx(t0 + 0.4), 0.0)]
    assert not r.cf.writes("sound.effect") and not r.cf.writes("sound.freq")
    t1 = r.clock.t_s
    assert r.drone.set_vibration(True, 8.0) == "modified" and r.drone.health().vibration_freq_hz == 8.0
    assert r.drone.set_vibration(False) == "off" and r.drone.health().vibration_mode == "off"
    assert r.cf.writes("vibro.freq", t1) == [(t1, 8.0), (t1, 0.0)]
    for bad in (0.2, 600.0, math.nan, -1.0):
        assert r.drone.set_vibration(True, bad, 0.2) == "refused", bad
    assert len(r.cf.writes("vibro.freq")) == 4
    assert any("0.2 Hz outside the modified firmware's 0.5..500 Hz" in e.message for e in r.events)
    with pytest.raises(ConfigError, match="vibration_kick_ms"):
        DriverSettings.from_dict("t", {"vibration_kick_ms": 1500})


def test_vibration_actuator_setting_forces_stock_or_requires_modified():
    r = Rig(params=MODIFIED_PARAMS, vibration_actuator="stock")
    assert r.drone.health().vibration_actuator == "stock" and "forced by vibration_actuator=stock" in r.events[0].message
    assert "vibro.kick" not in r.cf.param.values                             # stock: nothing to shape
    assert r.drone.set_vibration(True, 3.3) == "gated" and not r.cf.writes("vibro.freq")
    r = Rig(params=STOCK_PARAMS, vibration_actuator="modified")
    assert r.drone.health().vibration_actuator == "none"
    assert any("vibro.freq is not in the param TOC" in e.message for e in r.events)
    n = len(r.cf.sent)
    assert r.drone.set_vibration(True, 8.0) == "unavailable" and len(r.cf.sent) == n
    r = Rig(params=STOCK_PARAMS[:2])
    assert r.drone.health().vibration_actuator == "none" and r.drone.set_vibration(True, 8.0) == "unavailable"


def test_emergency_stop_cancels_the_gate_and_switches_the_motor_off_from_the_scheduler():
    r = Rig()
    t0 = r.clock.t_s
    r.drone.set_vibration(True, 3.3)
    r.step(0.05)
    r.drone.emergency_stop()
    assert effect_edges(r, t0) == [(0.01, True)]                          # not from the caller's thread
    r.step(1.0)
    assert effect_edges(r, t0) == [(0.01, True), (0.06, False)] and r.drone.vibration_mode is VibrationMode.OFF


def test_vibration_without_a_link_and_bad_arguments():
    r = Rig(connect=False)
    assert r.drone.set_vibration(True, 8.0) == "unavailable"
    r = Rig()
    assert r.drone.set_vibration(True, "fast") == "refused"
    assert r.drone.set_vibration(True, 5.0, -1) == "refused" and r.drone.set_vibration(True, 0.0) == "refused"
    assert f"{VibrationMode.GATED}" == "gated" and str(VibrationMode.REFUSED) == "refused"


# ------------------------------------------------------------------ the swarm
def test_swarm_connects_through_the_factory_and_one_refused_drone_does_not_stop_the_others():
    clock = Clock()
    cfg = config(3)
    factory = Factory(clock, **{cfg.crazyflies[1].uri: {"answer": "refuse"}})
    swarm = CflibSwarm(cfg, DriverSettings(), clock, factory=factory)
    try:
        events = []
        swarm.add_listener(lambda ev: 1 / 0)          # a failing listener is logged, not fatal
        swarm.add_listener(events.append)
        assert swarm.connect() == {"cf1": True, "cf2": False, "cf3": True}
        assert sorted((e.drone, e.kind) for e in events) == [
            ("cf1", HealthEventKind.CONNECTED), ("cf2", HealthEventKind.CONNECT_FAILED),
            ("cf3", HealthEventKind.CONNECTED)]
        assert swarm.events.qsize() == 3
        factory.made[cfg.crazyflies[1].uri].answer = "ok"
        assert swarm.reconnect() == {"cf2": True}
        assert all(swarm.takeoff(0.5, 1.0).values())
        assert all(f.calls("high_level_commander.takeoff") == [(clock.t_s, (0.5, 1.0, 0, None))] for f in factory.made.values())
    finally:
        swarm.close()
    assert all(f.closed for f in factory.made.values())


# ------------------------------------------------------------------ the high-level commander: scripted flights
def pieces(n, duration_s=1.0, x0=0.0):
    return [TrajectoryPiece(duration_s, (x0 + k, 0.5) + (0.0,) * 6, (0.0,) * 8, (0.5,) + (0.0,) * 7, (0.0,) * 8)
            for k in range(n)]


def test_upload_writes_the_pieces_at_their_offset_defines_the_trajectory_and_start_plays_it():
    r = Rig()
    mem = r.cf.mem.trajectory
    res = r.drone.upload_trajectory(5, 3, pieces(2))
    assert res and not res.ignored and "2 pieces (2.00 s) at piece 3" in res.message
    (addr, data), = mem.writes
    assert addr == 3 * POLY4D_PIECE_BYTES and len(data) == 2 * POLY4D_PIECE_BYTES
    x = struct.unpack_from("<33f", data, POLY4D_PIECE_BYTES)         # the second piece: x coefficients first
    assert x[:2] == (1.0, 0.5) and x[16] == 0.5 and x[32] == 1.0      # x0, x1, z0, duration
    assert r.cf.calls("high_level_commander.define_trajectory")[-1][1] == (5, 3 * POLY4D_PIECE_BYTES, 2)
    res = r.drone.start_trajectory(5)
    assert not res and "take off first" in res.message and not r.cf.calls("high_level_commander.start_trajectory")
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5))
    res = r.drone.start_trajectory(5, timescale=2.0, reversed=True, relative=False)
    assert res and "4.00 s, reversed" in res.message
    # The stream hands over first; then (id, time scale, relative position, relative yaw, reversed, group mask).
    assert [n for _, n, _ in r.cf.sent[-2:]] == ["commander.send_notify_setpoint_stop",
                                                 "high_level_commander.start_trajectory"]
    assert r.cf.calls("high_level_commander.start_trajectory")[-1][1] == (5, 2.0, False, False, True, 0)
    assert r.drone.mode is FlightMode.HOVER
    r.step(0.5)
    assert not r.cf.calls("commander.send_position_setpoint", r.clock.t_s - 0.4), "no keep-alive after the handover"


@pytest.mark.parametrize("args, why", [
    ((31, 0, pieces(1)), "trajectoryId 31: must be 0..30"),
    ((1, 0, []), "pieces: empty"),
    ((1, 0, pieces(32)), "holds 31 pieces of 132 bytes"),
    ((1, 30, pieces(2)), "pieceOffset 30 + 2 pieces"),
    ((1, -1, pieces(1)), "pieceOffset -1"),
    ((1, 0, pieces(1, duration_s=-1.0)), "pieces[0].duration -1.0 s"),
    ((1, 0, pieces(1, duration_s=math.nan)), "pieces[0].duration nan s"),
    ((1, 0, pieces(1, x0=math.nan)), "pieces[0].poly_x: non-finite"),
    ((1, 0, pieces(1, x0=1e39)), "beyond float32"),
    ((1, 0, [TrajectoryPiece(1.0, (0.0,) * 7, (0.0,) * 8, (0.0,) * 8, (0.0,) * 8)]), "poly_x: 7 coefficients"),
])
def test_bad_uploads_are_refused_with_the_field_named_and_nothing_reaches_the_drone(args, why):
    r = Rig()
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5))
    res = r.drone.upload_trajectory(*args)
    assert not res and why in res.message, res.message
    assert r.kinds()[-1] is HealthEventKind.COMMAND_FAILED and why in r.events[-1].message
    assert not r.cf.mem.trajectory.writes and not r.cf.calls("high_level_commander.define_trajectory")
    assert r.drone.mode is FlightMode.STREAMING, "the stream goes on"


def test_bad_starts_are_refused_and_the_drone_keeps_what_it_was_doing():
    r = Rig()
    r.take_off()
    assert r.drone.upload_trajectory(2, 0, pieces(1))
    for args, why in (((3,), "trajectoryId 3: unknown, not uploaded on this link (uploaded: 2)"),
                      ((40,), "trajectoryId 40: must be 0..30"),
                      ((2, 0.0), "timescale 0.0"), ((2, math.nan), "timescale nan")):
        res = r.drone.start_trajectory(*args)
        assert not res and why in res.message, res.message
    assert not r.cf.calls("high_level_commander.start_trajectory") and r.drone.mode is FlightMode.HOVER


def test_an_upload_over_another_trajectorys_pieces_forgets_it_and_a_failed_write_defines_nothing():
    r = Rig(trajectory_upload_timeout_s=0.05)
    assert r.drone.upload_trajectory(1, 0, pieces(3))
    res = r.drone.upload_trajectory(2, 2, pieces(1))
    assert res and "overwrote trajectories 1" in res.message and set(r.drone.trajectories) == {2}
    r.cf.mem.trajectory.answer = "fail"
    res = r.drone.upload_trajectory(3, 5, pieces(1))
    assert not res and "refused the memory write" in res.message
    r.cf.mem.trajectory.answer = "silent"
    res = r.drone.upload_trajectory(3, 5, pieces(1))
    assert not res and "not confirmed within 0.1 s" in res.message
    assert set(r.drone.trajectories) == {2} and len(r.cf.calls("high_level_commander.define_trajectory")) == 2


def test_a_reconnect_forgets_the_trajectories_and_resets_the_group_mask():
    r = Rig()
    assert r.drone.upload_trajectory(1, 0, pieces(1)) and r.drone.set_group_mask(4)
    r.cf.close_link()
    r.drone.monitor.link_state = LinkState.LOST
    assert r.drone.connect()
    assert r.drone.trajectories == {} and r.drone.group_mask == 0
    assert r.cf.calls("high_level_commander.set_group_mask")[-1][1] == (0,)


def test_group_masks_select_which_drones_act_as_the_firmware_does():
    r = Rig()
    assert r.drone.set_group_mask(0b010)
    assert r.cf.calls("high_level_commander.set_group_mask")[-1][1] == (0b010,)
    res = r.drone.takeoff(0.5, 1.0, group_mask=0b001)
    assert res and res.ignored and "not in groupMask 0x01 (group mask 0x02)" in res.message
    assert not r.cf.calls("high_level_commander.takeoff") and r.drone.mode is FlightMode.IDLE
    res = r.drone.takeoff(0.5, 1.0, yaw_deg=90.0, group_mask=0b011)
    assert res and not res.ignored and r.drone.mode is FlightMode.TAKEOFF
    assert r.cf.calls("high_level_commander.takeoff")[-1][1] == pytest.approx((0.5, 1.0, 0b011, math.pi / 2))
    for bad in (256, -1, 1.5, True):
        res = r.drone.set_group_mask(bad)
        assert not res and "groupMask" in res.message
        assert not r.drone.takeoff(0.5, 1.0, group_mask=bad)
    assert r.drone.group_mask == 0b010


def test_go_to_absolute_and_relative_and_its_refusals():
    r = Rig()
    res = r.drone.go_to((0.0, 0.0, 0.5), 0.0, 1.0)
    assert not res and "the drone is idle: take off first" in res.message
    r.take_off()
    assert r.drone.go_to((0.3, 0.2, 0.6), 90.0, 1.5)
    assert r.drone.go_to((0.0, 0.0, 0.1), 0.0, 1.0, relative=True, group_mask=0)
    # cflib's go_to(x, y, z, yaw rad, duration, relative, linear, group_mask)
    assert [a for _, a in r.cf.calls("high_level_commander.go_to")] == [
        pytest.approx((0.3, 0.2, 0.6, math.pi / 2, 1.5, False, False, 0)), (0.0, 0.0, 0.1, 0.0, 1.0, True, False, 0)]
    for args, why in ((((0, math.nan, 0.5), 0.0, 1.0), "goal"), (((0, 0, 0.5), math.inf, 1.0), "yaw inf"),
                      (((0, 0, 0.5), 0.0, 0.0), "duration 0.0 s"), (((0, 0), 0.0, 1.0), "goal")):
        res = r.drone.go_to(*args)
        assert not res and why in res.message, res.message
    assert len(r.cf.calls("high_level_commander.go_to")) == 2 and r.drone.mode is FlightMode.HOVER


def test_notify_setpoints_stop_hands_the_stream_to_the_hl_commander():
    r = Rig()
    r.take_off()
    assert r.drone.send_setpoint((0, 0, 0.5)) and r.drone.mode is FlightMode.STREAMING
    assert r.drone.notify_setpoints_stop(100)
    assert r.cf.calls("commander.send_notify_setpoint_stop")[-1][1] == (100,)
    assert r.drone.mode is FlightMode.HOVER
    r.step(1.0)
    assert HealthEventKind.SETPOINT_TIMEOUT not in r.kinds(), "no hold: the stream ended on purpose"
    assert not r.drone.notify_setpoints_stop(-5)
