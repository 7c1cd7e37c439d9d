"""The pure part of the mocap node: frame validation, presence, warning throttle, rate cap, stats,
backoff, parameter validation and the fault-injecting source (dandelion.mocap, no ROS, no library)."""
import math
import subprocess
import sys

import pytest

from dandelion.config import ConfigError
from dandelion.mocap.config import MocapConfig, mock_rigid_bodies
from dandelion.mocap.faults import FaultInjectingSource
from dandelion.mocap.frame import Body, Frame, Presence, RateCap, WarnThrottle, name_problem, pose_problem, validate
from dandelion.mocap.source import Backoff, ConnectionLost, MocapSource, encode, frame_from_message
from dandelion.mocap.stats import FrameStats

NAN = float("nan")
UNIT = (0.0, 0.0, 0.0, 1.0)


def frame(*bodies, t_s=100.0):
    return Frame(t_s, tuple(Body(n, p, q) for n, p, q in bodies))


def test_validate_keeps_good_bodies_in_order_and_normalises():
    q = (0.0, 0.0, 0.7, 0.72)     # norm 1.004: inside the 5 % tolerance, published normalised
    poses, rejected = validate(frame(("cf1", (0.1, 0.2, 1.0), UNIT), ("hand", (1, 2, 3), q)))
    assert rejected == []
    assert [b.name for b in poses] == ["cf1", "hand"]
    assert poses[1].position == (1.0, 2.0, 3.0)
    assert math.isclose(math.sqrt(sum(v * v for v in poses[1].quaternion)), 1.0)
    assert poses[1].quaternion[2] == pytest.approx(0.7 / math.hypot(0.7, 0.72))


@pytest.mark.parametrize("body,reason", [
    (("cf1", (NAN, 0, 1), UNIT), "non-finite"),
    (("cf1", (0, 0, 1), (0, 0, 0, NAN)), "non-finite"),
    (("cf1", (0, 0, float("inf")), UNIT), "non-finite"),
    (("cf1", (0, 0, 1), (0, 0, 0, 0)), "quaternion norm 0.000"),   # the all-zero 'occluded' quaternion
    (("cf1", (0, 0, 1), (0, 0, 0, 2)), "quaternion norm 2.000"),
    (("Rigid Body 1", (0, 0, 1), UNIT), "not a valid ROS name"),
    (("1cf", (0, 0, 1), UNIT), "not a valid ROS name"),
    (("", (0, 0, 1), UNIT), "not a valid ROS name"),
    (("a/b", (0, 0, 1), UNIT), "not a valid ROS name"),
])
def test_validate_drops_bad_bodies_naming_them(body, reason):
    poses, rejected = validate(frame(body, ("hand", (0, 0, 1), UNIT)))
    assert [b.name for b in poses] == ["hand"]
    assert len(rejected) == 1 and rejected[0][0] == body[0] and reason in rejected[0][1]


def test_validate_refuses_a_name_reported_twice():
    poses, rejected = validate(frame(("cf1", (0, 0, 1), UNIT), ("cf1", (5, 5, 5), UNIT)))
    assert [b.position for b in poses] == [(0.0, 0.0, 1.0)]
    assert rejected == [("cf1", "reported twice in one frame")]


def test_pose_and_name_problem():
    assert pose_problem((0, 0, 0), UNIT) == "" and name_problem("cf_12") == ""
    assert "expected 3 position" in pose_problem((0, 0), UNIT)


def test_presence_reports_appearing_and_vanishing_bodies():
    p = Presence()
    assert p.update(["hand", "cf1"]) == (["cf1", "hand"], [])
    assert p.update(["hand", "cf1"]) == ([], [])
    assert p.update(["hand"]) == ([], ["cf1"])
    assert p.update(["hand", "cf1", "cf2"]) == (["cf1", "cf2"], [])
    p.forget()
    assert p.update(["cf2"]) == (["cf2"], [])


def test_warn_throttle_counts_what_it_suppressed_per_key():
    now = [0.0]
    t = WarnThrottle(5.0, lambda: now[0])
    assert t.allow("cf1") == 0
    assert t.allow("cf1") is None and t.allow("cf1") is None
    assert t.allow("cf2") == 0          # another body is not held back by cf1
    now[0] = 5.0
    assert t.allow("cf1") == 2
    assert t.allow("cf1") is None


def test_rate_cap_keeps_every_third_frame_of_300_hz_at_100_hz():
    cap = RateCap(100.0)
    times = [k / 300.0 + (0.0004 if k % 2 else -0.0004) for k in range(300)]   # 300 Hz with jitter
    kept = [k for k, t in enumerate(times) if cap.admit(t)]
    assert kept == list(range(0, 300, 3))
    every = RateCap(0.0)
    assert all(every.admit(t) for t in times)


def test_frame_stats_over_the_window():
    s = FrameStats(window_s=1.0)
    assert s.snapshot(0.0)["frame_rate_hz"] == 0.0 and s.snapshot(0.0)["latency_p50_ms"] == 0.0
    for k in range(200):                      # 100 Hz for 2 s, latency 1 ms, one 9 ms outlier at the end
        s.add(k / 100.0, 0.009 if k == 199 else 0.001)
    snap = s.snapshot(1.995)
    assert snap["frames"] == 200
    assert 99 <= snap["frame_rate_hz"] * 1.0 <= 101
    assert snap["latency_p50_ms"] == pytest.approx(1.0) and snap["latency_max_ms"] == pytest.approx(9.0)
    s.reject("ghost")
    s.reject("ghost")
    s.reject("a/b")
    assert s.snapshot(2.0)["rejected"] == [["a/b", 1], ["ghost", 2]]


def test_backoff_doubles_to_the_cap_and_resets():
    b = Backoff(0.5, 3.0)
    assert [b.next() for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]
    b.reset()
    assert b.next() == 0.5


def test_worker_messages_round_trip():
    msg = ("frame", 12.5, [("cf1", 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0)])
    data = encode(msg)
    assert int.from_bytes(data[:4], "little") == len(data) - 4
    f = frame_from_message(msg)
    assert f.t_s == 12.5 and f.bodies == (Body("cf1", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0)),)


# --- parameters ------------------------------------------------------------------------------------------

def test_config_defaults_and_connect_options():
    c = MocapConfig.from_params({"type": "Vicon", "hostname": "192.168.1.5"})
    assert (c.type, c.rate_hz, c.frame_id, c.frame_timeout_s, c.direct_write) == ("vicon", 0.0, "world", 1.0, True)
    assert c.connect_options == {"hostname": "192.168.1.5"} and c.description == "vicon at 192.168.1.5"
    c = MocapConfig.from_params({"type": "optitrack", "options": {"hostname": "10.0.0.2", "port_command": 1510,
                                                                  "enable_objects": True}, "rate": 100})
    assert c.connect_options == {"hostname": "10.0.0.2", "port_command": "1510", "enable_objects": "true"}
    assert c.rate_hz == 100.0


@pytest.mark.parametrize("params,key,text", [
    ({}, "type", "is required"),
    ({"type": "phasespace"}, "type", "unknown motion capture type 'phasespace'"),
    ({"type": "vicon", "hostname": ""}, "hostname", "non-empty"),
    ({"type": "vicon", "options": "hostname=x"}, "options", "must be a mapping"),
    ({"type": "vicon", "options": {"a": [1, 2]}}, "options.a", "string, number or boolean"),
    ({"type": "vicon", "rate": -1}, "rate", ">= 0"),
    ({"type": "vicon", "frame_timeout_s": 0}, "frame_timeout_s", "> 0"),
    ({"type": "vicon", "backoff_s": 2, "backoff_max_s": 1}, "backoff_max_s", ">= backoff_s"),
    ({"type": "vicon", "hostnmae": "x"}, "hostnmae", "unknown"),
    ({"type": "vicon", "direct_write": "yes"}, "direct_write", "true or false"),
])
def test_config_errors_name_the_key(params, key, text):
    with pytest.raises(ConfigError) as e:
        MocapConfig.from_params(params, source="/mocap private params")
    assert e.value.key == key and text in str(e.value) and "/mocap private params" in str(e.value)


def test_mock_rigid_bodies_separators():
    want = "hand(0,0,1,1,0,0,0);cf1(0.1,0.3,1.3,1,0,0,0)"
    for text in ("hand(0,0,1,1,0,0,0) cf1(0.1,0.3,1.3,1,0,0,0)", "hand(0,0,1,1,0,0,0);cf1(0.1,0.3,1.3,1,0,0,0)",
                 " hand(0,0,1,1,0,0,0), cf1(0.1,0.3,1.3,1,0,0,0) "):
        assert mock_rigid_bodies(text) == want
    c = MocapConfig.from_params({"type": "mock", "options": {"rigid_bodies": "a(0,0,1,1,0,0,0) b(1,1,1,1,0,0,0)"}})
    assert c.options["rigid_bodies"] == "a(0,0,1,1,0,0,0);b(1,1,1,1,0,0,0)"


# --- the fault-injecting wrapper over a scripted source -------------------------------------------------

class Scripted(MocapSource):
    description = "scripted"

    def __init__(self):
        self.t, self.opened, self.closed = 0.0, 0, 0

    def open(self, timeout_s):
        self.opened += 1

    def next_frame(self, timeout_s):
        self.t += 0.01
        return frame(("hand", (0, 0, 1), UNIT), ("cf1", (1, 0, 1), UNIT), t_s=self.t)

    def close(self):
        self.closed += 1


def names(f):
    return [b.name for b in f.bodies]


def test_faults_hide_corrupt_show_and_disconnect():
    inner = Scripted()
    s = FaultInjectingSource(inner)
    s.open(1.0)
    assert names(s.next_frame(1.0)) == ["hand", "cf1"]
    assert s.command("hide cf1") == ""
    assert names(s.next_frame(1.0)) == ["hand"]
    assert s.command("corrupt hand") == ""
    f = s.next_frame(1.0)
    assert names(f) == ["hand"] and math.isnan(f.bodies[0].position[0])
    assert validate(f)[0] == []
    s.command("show cf1")
    s.command("show hand")
    assert names(s.next_frame(1.0)) == ["hand", "cf1"]
    s.command("disconnect")
    with pytest.raises(ConnectionLost, match="injected"):
        s.next_frame(1.0)
    assert inner.closed == 1
    s.open(1.0)
    assert inner.opened == 2 and s.opens == 2 and names(s.next_frame(1.0)) == ["hand", "cf1"]
    assert "unknown fault" in s.command("explode cf1")


def test_nothing_imports_motioncapture_but_the_worker_at_run_time():
    code = ("import sys\nimport dandelion.mocap.config, dandelion.mocap.frame, dandelion.mocap.source, "
            "dandelion.mocap.faults, dandelion.mocap.stats, dandelion.mocap.worker\n"
            "sys.exit(1 if 'motioncapture' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
