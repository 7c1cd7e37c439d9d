"""The software Crazyflie against the real, unmodified cflib 0.1.34 over UDP (docs/crtp.md).

Each test starts its own sim in-process on free ports and always stops it. Assertions are on counts,
order and positions with generous, stated tolerances, never on wall-clock speed (2 shared cores).
"""
import glob
import os
import struct
import threading
import time

import numpy as np
import pytest

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.swarm import CachedCfFactory, Swarm
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.positioning.position_hl_commander import PositionHlCommander

from dandelion.sim.testing import LogCollector, wait_until

cflib.crtp.init_drivers()

POS_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")


def start_log(scf, names, period_ms, name="pos"):
    lc = LogConfig(name, period_ms)
    for n in names:
        lc.add_variable(n, "float" if not n.startswith(("pm.state", "supervisor")) else None)
    col = LogCollector()
    lc.data_received_cb.add_callback(col)
    scf.cf.log.add_config(lc)
    lc.start()
    return lc, col


def test_connect_uncached_then_cached(sim, tmp_path):
    s = sim(1)
    cache = str(tmp_path / "cache")
    os.makedirs(cache)
    with SyncCrazyflie(s.uris[0], cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()
        assert scf.cf.param.get_value("deck.bcBuzzer") == "1"
    fetched_first = s.firmware(1).toc_item_requests
    assert fetched_first == len(s.log_toc) + len(s.param_toc)
    files = sorted(os.path.basename(f) for f in glob.glob(cache + "/*.json"))
    # One cache file per TOC, named by CRC: the log and param CRCs differ (cflib hangs if they collide).
    assert files == sorted([f"{s.log_toc.crc:08X}.json", f"{s.param_toc.crc:08X}.json"])
    with SyncCrazyflie(s.uris[0], cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()
        assert "stateEstimate" in scf.cf.log.toc.toc and "x" in scf.cf.log.toc.toc["stateEstimate"]
        assert scf.cf.param.get_value("sound.freq") == "4000"
    assert s.firmware(1).toc_item_requests == fetched_first, "a cached connect must not fetch TOC items"


def test_params_read_write_and_pushed_update(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        p = scf.cf.param
        assert p.get_value("sound.neffect") == "14"
        assert p.get_value("commander.enHighLevel") == "0"      # stock: deprecated, no effect
        p.set_value("sound.freq", 123)
        p.set_value("stabilizer.estimator", 2)
        # set_value returns before the echo; the sim has applied it once cflib's value shows it.
        assert wait_until(lambda: p.get_value("sound.freq") == "123")
        assert s.param(1, "sound.freq") == 123 and s.param(1, "stabilizer.estimator") == 2
        with pytest.raises(AttributeError):
            p.set_value("deck.bcBuzzer", 0)      # read-only in the TOC
        got = []
        p.add_update_callback(group="sound", name="effect", cb=lambda name, value: got.append(value))
        s.set_param(1, "sound.effect", 12)      # the firmware changes a value itself: pushed as 2:3
        assert wait_until(lambda: got == ["12"])
        assert p.get_value("sound.effect") == "12"


def test_log_blocks_stream_at_requested_rate(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        lc_fast, fast = start_log(scf, POS_VARS, 10, "fast")
        lc_slow, slow = start_log(scf, ("pm.vbat",), 100, "slow")
        assert fast.wait_for(5) and slow.wait_for(2)
        window = 2.0
        n0f, n0s = fast.count(), slow.count()
        time.sleep(window)
        df, ds = fast.count() - n0f, slow.count() - n0s
        # 100 Hz and 10 Hz requested. The sim never sends faster than asked (deadline grid); on a loaded
        # 2-core machine cflib may deliver late, so the lower bound is loose.
        assert 0.4 * 100 * window <= df <= 1.1 * 100 * window + 3, df
        assert 0.4 * 10 * window <= ds <= 1.1 * 10 * window + 2, ds
        ts = [e[1] for e in fast.entries[-50:]]
        steps = np.diff(ts)
        assert np.median(steps) == pytest.approx(10, abs=1), "firmware timestamps step by the period (ms)"
        lc_fast.stop()
        assert wait_until(lambda: not lc_fast.started, 5)
        time.sleep(0.2)
        n_stopped = fast.count()
        time.sleep(0.5)
        assert fast.count() == n_stopped, "a stopped block must not stream"
        assert slow.count() > ds, "the other block keeps streaming"
        vbat = slow.last()[2]["pm.vbat"]
        assert 3.0 < vbat <= 4.2


def test_position_hl_commander_flies_to_a_point_and_lands(sim):
    s = sim(1, initial_positions=[[0.2, -0.1, 0.0]])
    target = (0.6, 0.3, 0.7)
    with SyncCrazyflie(s.uris[0]) as scf:
        _, col = start_log(scf, POS_VARS, 20)
        with PositionHlCommander(scf, x=0.2, y=-0.1, z=0.0, default_velocity=0.6, default_height=0.5) as pc:
            assert wait_until(lambda: s.truth().motors_on[0], 5)
            pc.go_to(*target)
            time.sleep(1.5)        # hover at the target; the plan has ended (go_to sleeps its duration)
            t_hover = time.monotonic()
            time.sleep(1.0)
            hover = col.since(t_hover)
            truth_at_target = s.truth().position[0].copy()
        # The context manager landed and stopped the motors.
        assert wait_until(lambda: not s.truth().motors_on[0], 5)
        assert wait_until(lambda: s.truth().position[0, 2] <= 0.01, 5)
    assert len(hover) >= 10
    mean = np.mean([[e[2][v] for v in POS_VARS] for e in hover], axis=0)
    # Hover jitter is ~1 cm per axis (docs/control.md); the 1 s mean is well inside 2 cm.
    assert np.linalg.norm(mean - np.array(target)) < 0.02, mean
    assert np.linalg.norm(truth_at_target - np.array(target)) < 0.06, truth_at_target


def test_streamed_position_setpoints_are_tracked(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        _, col = start_log(scf, POS_VARS, 20)
        cmd = scf.cf.commander
        path = [(0.0, 0.0, 0.3), (0.0, 0.0, 0.5), (0.3, 0.0, 0.5), (0.3, 0.3, 0.5)]
        for wp in path:
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                cmd.send_position_setpoint(*wp, 0.0)
                time.sleep(0.02)
            assert s.truth().motors_on[0]
        t_hover = time.monotonic()
        for _ in range(50):
            cmd.send_position_setpoint(*path[-1], 0.0)
            time.sleep(0.02)
        hover = col.since(t_hover)
        cmd.send_stop_setpoint()
        cmd.send_notify_setpoint_stop()
        assert wait_until(lambda: not s.truth().motors_on[0], 3)
    mean = np.mean([[e[2][v] for v in POS_VARS] for e in hover], axis=0)
    assert np.linalg.norm(mean - np.array(path[-1])) < 0.03, mean


def test_swarm_opens_ten_drones_in_parallel(sim, tmp_path):
    s = sim(10)
    seen = {}
    lock = threading.Lock()

    def read(scf):
        scf.wait_for_params()
        with lock:
            seen[scf.cf.link_uri] = scf.cf.param.get_value("sound.freq")
    with Swarm(s.uris, factory=CachedCfFactory(rw_cache=str(tmp_path))) as sw:
        sw.parallel_safe(read)
        pos = sw.get_estimated_positions()
    assert seen == {u: "4000" for u in s.uris}
    assert sorted(pos) == sorted(s.uris)
    xs = [pos[u].x for u in s.uris]
    assert xs == pytest.approx([0.5 * k for k in range(10)], abs=0.05)


def test_killed_drone_raises_connection_lost(sim):
    s = sim(2)
    lost = threading.Event()
    with SyncCrazyflie(s.uris[1]) as scf:
        scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
        _, col = start_log(scf, ("pm.vbat",), 50)
        assert col.wait_for(3)
        s.kill(2)
        # cflib's 10 Hz ping hits the closed port -> ECONNREFUSED -> connection_lost.
        assert lost.wait(10), "cflib did not report the dead drone"
    assert not s.truth().alive[1] and s.truth().alive[0]


def test_hung_drone_goes_silent_without_connection_lost(sim):
    s = sim(1)
    lost = threading.Event()
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
        _, col = start_log(scf, ("pm.vbat",), 20)
        pings = []
        scf.cf.add_header_callback(lambda pk: pings.append(time.monotonic()), 15, 0)
        assert col.wait_for(5) and wait_until(lambda: len(pings) >= 2, 3)
        s.set_fault(1, hang=True)
        time.sleep(0.3)
        n_log, n_ping = col.count(), len(pings)
        time.sleep(1.5)
        assert col.count() == n_log, "a hung drone must send no log data"
        assert len(pings) == n_ping, "a hung drone must not echo pings"
        assert not lost.is_set(), "cflib cannot see a hung UDP drone: the driver's watchdog must"
        s.set_fault(1, hang=False)
        assert wait_until(lambda: col.count() > n_log, 3), "log data resumes once the hang is lifted"


def test_connect_through_packet_loss_with_resending(sim, monkeypatch, tmp_path):
    """cflib's UDP driver never resends (needs_resending False, set in __init__); with it switched on,
    its 0.2 s resend carries a cached connect (param values and extended types: ~420 round trips)
    through 10 % loss each way. The loss starts after cflib's handshake, whose two requests cflib sends
    without an expected reply (losing one hangs cflib for good, resending or not)."""
    from cflib.crtp.udpdriver import UdpDriver
    from dandelion.sim import protocol as P
    s = sim(1, seed=3)
    cache = str(tmp_path)
    with SyncCrazyflie(s.uris[0], cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()                        # warms the TOC cache, as a lab's first connect
    orig = UdpDriver.__init__

    def init(self):
        orig(self)
        self.needs_resending = True
    monkeypatch.setattr(UdpDriver, "__init__", init)
    orig_handle = s._handle_datagram

    def handle(k, data, addr):
        orig_handle(k, data, addr)
        if data[:2] == bytes([P.header(P.PORT_PLATFORM, 1), 0]):
            s.set_fault(1, drop=0.1)
    monkeypatch.setattr(s, "_handle_datagram", handle)
    with SyncCrazyflie(s.uris[0], cf=Crazyflie(rw_cache=cache)) as scf:
        scf.wait_for_params()
        assert scf.cf.param.get_value("sound.freq") == "4000"
    st = s.link_stats(1)
    assert st["dropped"] > 0


def _fly_stream(scf, s, wp, seconds):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        scf.cf.commander.send_position_setpoint(*wp, 0.0)
        time.sleep(0.02)


def test_setpoint_watchdog_levels_out_then_locks(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        _fly_stream(scf, s, (0.0, 0.0, 0.5), 2.0)
        assert s.truth().motors_on[0]
        t_stop = time.monotonic()
        # Between 0.5 s and 2 s without setpoints: motors on, height held.
        assert wait_until(lambda: time.monotonic() - t_stop > 1.0, 2)
        tr = s.truth()
        if time.monotonic() - t_stop < 1.8:   # only meaningful if this thread was not starved
            assert tr.motors_on[0] and abs(tr.position[0, 2] - 0.5) < 0.1
        # After 2 s: motors off and locked until reboot.
        assert wait_until(lambda: not s.truth().motors_on[0], 5)
        assert s.truth().locked[0]
        bits = scf.cf.supervisor.read_bitfield()
        assert bits & (1 << 6), f"locked bit not set in {bits:#x}"
        _fly_stream(scf, s, (0.0, 0.0, 0.5), 0.3)
        assert not s.truth().motors_on[0], "a locked drone ignores setpoints"
    s.reboot(1)
    assert not s.truth().locked[0]


def test_land_stops_motors(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        hl = scf.cf.high_level_commander
        hl.takeoff(0.4, 1.0)
        assert wait_until(lambda: s.truth().position[0, 2] > 0.35, 5)
        assert scf.cf.supervisor.is_flying
        hl.land(0.0, 1.0)
        assert wait_until(lambda: not s.truth().motors_on[0], 5)
        assert s.truth().position[0, 2] < 0.05
        assert not s.truth().locked[0], "a normal landing does not lock"
        assert wait_until(lambda: not (scf.cf.supervisor.read_bitfield() & (1 << 4)), 3)
        hl.takeoff(0.3, 1.0)                  # and it can take off again
        assert wait_until(lambda: s.truth().position[0, 2] > 0.25, 5)


def test_emergency_stop_cuts_motors_and_locks(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        hl = scf.cf.high_level_commander
        hl.takeoff(0.5, 1.0)
        assert wait_until(lambda: s.truth().position[0, 2] > 0.4, 5)
        scf.cf.supervisor.send_emergency_stop()
        assert wait_until(lambda: not s.truth().motors_on[0], 3)
        assert wait_until(lambda: s.truth().position[0, 2] <= 0.01, 3), "motors off: it falls"
        assert s.truth().locked[0]
        hl.takeoff(0.5, 1.0)
        time.sleep(0.3)
        assert not s.truth().motors_on[0], "locked until reboot"


def test_vibration_edges_follow_buzzer_params(sim):
    s = sim(1)
    edges = []
    s.add_edge_listener(edges.append)
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        p = scf.cf.param
        p.set_value("sound.freq", 100)
        p.set_value("sound.effect", 12)
        assert wait_until(lambda: len(edges) >= 1, 3)
        p.set_value("sound.effect", 0)
        assert wait_until(lambda: len(edges) >= 2, 3)
        p.set_value("sound.freq", 3)          # below what the 16-bit prescaler can make
        p.set_value("sound.effect", 12)
        assert wait_until(lambda: len(edges) >= 3, 3)
    assert [(e.on, round(e.freq_hz, 1)) for e in edges[:2]] == [(True, 100.0), (False, 0.0)]
    assert edges[2].on and edges[2].requested_hz == 3 and edges[2].freq_hz > 5.0
    assert edges[0].time_s < edges[1].time_s < edges[2].time_s
    assert s.vibration_edges(1) == edges[:len(s.vibration_edges(1))]


def test_scan_probe_is_answered(sim):
    import socket
    s = sim(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
        c.settimeout(2)
        c.connect(("127.0.0.1", s.ports[0]))
        c.send(b"\xff")
        assert c.recv(64)


def test_dandelion_firmware_vibro_param_through_cflib(sim, tmp_path):
    """cflib sees the vibro group only on the modified firmware (TOCs cached by CRC side by side), writes
    render at once, and a clamped value comes back to cflib's cache as the firmware's push."""
    stock, dand = sim(1, firmware="stock"), sim(1, firmware="dandelion")
    edges = []
    dand.add_edge_listener(edges.append)
    for s, has in ((stock, False), (dand, True), (stock, False), (dand, True)):   # 2nd round: from the cache
        cf = Crazyflie(rw_cache=str(tmp_path))
        with SyncCrazyflie(s.uris[0], cf=cf) as scf:
            scf.wait_for_params()
            assert ("freq" in scf.cf.param.toc.toc.get("vibro", {})) is has
            if has and not edges:
                p = scf.cf.param
                t0 = time.monotonic()
                p.set_value("vibro.freq", 3.3)
                assert wait_until(lambda: len(edges) >= 1, 3)
                p.set_value("vibro.freq", 1000)
                assert wait_until(lambda: p.get_value("vibro.freq") == "500.0", 3), p.get_value("vibro.freq")
                p.set_value("vibro.freq", 0)
                assert wait_until(lambda: len(edges) >= 3, 3)
    assert len(glob.glob(str(tmp_path / "*.json"))) == 3       # one log TOC, two param TOCs (CRCs differ)
    assert [(e.on, round(e.freq_hz, 3), e.source) for e in edges] == \
        [(True, 3.3, "vibro"), (True, 500.0, "vibro"), (False, 0.0, "sound")]
    assert edges[0].time_s >= t0 and edges[0].time_s < edges[1].time_s < edges[2].time_s
