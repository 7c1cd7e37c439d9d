"""The protocol core on its own (no sockets, no master): ops, status frames, fragments, queues, cleanup,
and a hypothesis fuzz over frames. Clients' real frames come from the recorded
tests/bridge/fixtures/client-frames.jsonl ($DANDELION_FIXTURES overrides the directory), the same file the
real-socket replay uses."""
import base64
import hashlib
import json
import os
import threading
import time

import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from std_msgs.msg import String
from std_srvs.srv import SetBoolResponse, TriggerRequest

from unity_bridge.config import BridgeConfig, parse_globs
from unity_bridge.protocol import frames
from unity_bridge.protocol.core import OPS, Bridge
from unity_bridge.protocol.outbox import Outbox

from loopback import LoopbackGraph

FIXTURES = os.environ.get("DANDELION_FIXTURES",
                          os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures"))
HERE = os.path.dirname(os.path.abspath(__file__))


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Client:
    def __init__(self, bridge, token=None):
        self.outbox = Outbox(bridge.clock, control_limit=bridge.config.control_queue_length,
                             default_queue_length=bridge.config.default_queue_length)
        self.session = bridge.open_session(self.outbox, "test", token)

    def send(self, frame):
        self.session.receive(frame if isinstance(frame, (str, bytes)) else json.dumps(frame))

    def frames(self):
        out = []
        while True:
            got, _ = self.outbox.pop()
            if not got:
                return out
            out.extend(json.loads(f) for f in got)

    def statuses(self):
        return [f for f in self.frames() if f["op"] == "status"]


def make(**cfg):
    graph = LoopbackGraph()
    clock = Clock()
    b = Bridge(graph, BridgeConfig(**cfg).validate(), clock=clock, spawn=lambda fn: fn())
    b.test_clock = clock
    return graph, b


def test_topics_both_ways_and_echoed_names():
    graph, b = make()
    c = Client(b)
    c.send({"op": "subscribe", "topic": "chatter", "type": "std_msgs/msg/String", "id": "s1"})
    c.send({"op": "advertise", "topic": "/chatter", "type": "std_msgs/String", "id": "a1"})
    c.send({"op": "publish", "topic": "/chatter", "msg": {"data": "hi"}, "id": "p1"})
    out = c.frames()
    assert out == [{"op": "publish", "topic": "chatter", "msg": {"data": "hi"}}]  # as subscribed: relative
    assert graph.published[0][1] == String("hi")
    graph.ros_publish("/chatter", String("from ros"))
    assert c.frames()[0]["msg"] == {"data": "from ros"}


def test_every_rejected_frame_gets_a_status_with_its_id():
    graph, b = make(max_frame_bytes=2000)
    c = Client(b)
    bad = [
        ("{not json", None, "invalid JSON"),
        ("[1, 2]", None, "must be a JSON object"),
        ({"id": "x1"}, "x1", "no 'op'"),
        ({"op": 5, "id": "x2"}, "x2", "'op' must be a string"),
        ({"op": "explode", "id": "x3"}, "x3", "unknown op 'explode'"),
        ({"op": "advertise", "id": "x4", "topic": 7, "type": "std_msgs/String"}, "x4", "field 'topic'"),
        ({"op": "advertise", "id": "x5", "topic": "/a"}, "x5", "field 'type' is required"),
        ({"op": "advertise", "id": "x6", "topic": "/a", "type": "nope_msgs/Nope"}, "x6", "unknown message type"),
        ({"op": "advertise", "id": "x7", "topic": "/a", "type": "not a type"}, "x7", "is not a ROS type name"),
        ({"op": "publish", "id": "x8", "topic": "/never"}, "x8", "not advertised and its type is unknown"),
        ({"op": "subscribe", "id": "x9", "topic": "/never"}, "x9", "cannot infer the type"),
        ({"op": "subscribe", "id": "x10", "topic": "/a b", "type": "std_msgs/String"}, "x10", "not a valid ROS name"),
        ({"op": "subscribe", "id": "x11", "topic": "/a", "type": "std_msgs/String", "throttle_rate": "x"}, "x11",
         "throttle_rate"),
        ({"op": "call_service", "id": "x12", "service": "/nobody"}, "x12", "does not exist"),
        ({"op": "service_response", "id": "x13", "service": "/s", "result": True}, "x13", "no call of /s"),
        ({"op": "unadvertise", "id": "x14", "topic": "/a"}, "x14", "not advertised by this client"),
        ({"op": "unadvertise_service", "id": "x15", "service": "/s"}, "x15", "not advertised by this client"),
        ({"op": "set_level", "id": "x16", "level": "loud"}, "x16", "level must be one of"),
        ({"op": "fragment", "id": "x17", "num": 0, "total": 0, "data": "{"}, "x17", "positive integer"),
        ({"op": "advertise_service", "id": "x18", "service": "/rosapi/topics", "type": "std_srvs/Trigger"}, "x18",
         "answered by the bridge"),
        ("x" * 2001, None, "exceeds the maximum of 2000 bytes"),
        (b"\xff\xfe{}", None, "not UTF-8/ASCII JSON"),
    ]
    for frame, fid, text in bad:
        c.send(frame)
        out = c.frames()
        statuses = [f for f in out if f["op"] == "status"]
        replies = [f for f in out if f["op"] == "service_response"]
        assert statuses or replies, f"no answer to {frame!r}"
        if statuses:
            s = statuses[0]
            assert s["level"] == "error" and text in s["msg"], (frame, s)
            assert s.get("id") == fid, (frame, s)
        else:
            assert replies[0]["result"] is False and text in replies[0]["values"] and replies[0]["id"] == fid
    c.send({"op": "advertise", "topic": "/a", "type": "std_msgs/String"})
    c.send({"op": "publish", "topic": "/a", "msg": {"data": 1}, "id": "p"})
    s = c.statuses()[0]
    assert s["id"] == "p" and "data: expected a string, got an integer" in s["msg"]
    c.send({"op": "advertise", "topic": "/a", "type": "std_msgs/Int32", "id": "t"})
    assert "already advertised through this bridge as std_msgs/String" in c.statuses()[0]["msg"]


def test_non_finite_ids_echoed_as_valid_json():
    graph, b = make()
    c = Client(b)
    c.send('{"op": "bogus", "id": [NaN, Infinity, 1.5]}')  # Python's json (roslibpy) writes NaN literals
    assert c.statuses()[0]["id"] == [None, None, 1.5]


def test_binary_ascii_json_and_status_level():
    graph, b = make()
    c = Client(b)
    c.send(json.dumps({"op": "advertise", "topic": "/b", "type": "std_msgs/String", "id": None}).encode("ascii"))
    c.send(json.dumps({"op": "publish", "topic": "/b", "msg": {"data": "bin"}, "id": None}).encode("ascii"))
    assert c.frames() == [] and graph.published[-1][1].data == "bin"
    c.send({"op": "set_level", "level": "none"})
    c.send({"op": "nonsense"})
    assert c.frames() == []  # the client asked for no status frames


def test_protocol_fragments_both_ways():
    graph, b = make()
    c = Client(b)
    text = json.dumps({"op": "publish", "topic": "/f", "type": "std_msgs/String", "msg": {"data": "é" * 300}})
    parts = [text[i:i + 50] for i in range(0, len(text), 50)]
    order = list(range(len(parts)))[::-1]  # out of order: reassembled by num
    c.send({"op": "advertise", "topic": "/f", "type": "std_msgs/String"})
    for i in order:
        c.send({"op": "fragment", "id": "frag1", "num": i, "total": len(parts), "data": parts[i]})
    assert graph.published[-1][1].data == "é" * 300
    c.send({"op": "subscribe", "topic": "/f", "type": "std_msgs/String", "fragment_size": 100})  # no id
    graph.ros_publish("/f", String("x" * 1000))
    out = c.frames()
    assert len(out) > 5 and all(f["op"] == "fragment" for f in out)
    assert all(isinstance(f["total"], int) and f["total"] == len(out) and f["id"] for f in out)
    assert len({f["id"] for f in out}) == 1
    whole = json.loads("".join(f["data"] for f in sorted(out, key=lambda f: f["num"])))
    assert whole == {"op": "publish", "topic": "/f", "msg": {"data": "x" * 1000}}


def test_throttle_and_queue_length_newest_wins():
    graph, b = make()
    c = Client(b)
    c.send({"op": "subscribe", "topic": "/t", "type": "std_msgs/String", "throttle_rate": 100, "queue_length": 1})
    graph.ros_publish("/t", String("m0"))
    assert [f["msg"]["data"] for f in c.frames()] == ["m0"]  # the first one at once, then throttled
    for i in range(1, 5):
        graph.ros_publish("/t", String(f"m{i}"))
    frames_, wait_s = c.outbox.pop()
    assert frames_ == [] and 0 < wait_s <= 0.1
    b.test_clock.t += 0.1
    assert [f["msg"]["data"] for f in c.frames()] == ["m4"]  # the newest, the rest dropped and counted
    assert c.outbox.dropped == 3
    c.send({"op": "subscribe", "topic": "/q", "type": "std_msgs/String", "queue_length": 2})
    for i in range(6):
        graph.ros_publish("/q", String(f"q{i}"))
    assert [f["msg"]["data"] for f in c.frames()] == ["q4", "q5"]


def test_slow_client_does_not_hold_back_another():
    graph, b = make(default_queue_length=10)
    slow, fast = Client(b), Client(b)
    for cl in (slow, fast):
        cl.send({"op": "subscribe", "topic": "/s", "type": "std_msgs/String"})
    for i in range(1000):
        graph.ros_publish("/s", String(str(i)))
        fast.frames()  # the fast client keeps up; the slow one never reads
    assert slow.outbox.pending() == 10 and slow.outbox.dropped == 990
    assert [f["msg"]["data"] for f in slow.frames()] == [str(i) for i in range(990, 1000)]
    assert fast.outbox.dropped == 0


def test_merged_subscriptions_and_unsubscribe_by_id():
    graph, b = make()
    c = Client(b)
    c.send({"op": "subscribe", "topic": "/m", "type": "std_msgs/String", "id": "a"})
    c.send({"op": "subscribe", "topic": "/m", "type": "std_msgs/String", "id": "b"})
    graph.ros_publish("/m", String("once"))
    assert len(c.frames()) == 1  # one message per client, not per id
    c.send({"op": "unsubscribe", "topic": "/m", "id": "a"})
    graph.ros_publish("/m", String("still"))
    assert len(c.frames()) == 1 and len(graph.subs["/m"]) == 1
    c.send({"op": "unsubscribe", "topic": "/m", "id": "b"})
    assert graph.subs["/m"] == [] and "/m" not in b.subscribers


def test_client_services_forwarded_and_cleaned_up_on_close():
    graph, b = make(client_service_timeout_s=5.0)
    c = Client(b)
    c.send({"op": "advertise_service", "service": "/unity/reset", "type": "std_srvs/srv/Trigger"})
    assert "/unity/reset" in graph.services_
    handler = graph.services_["/unity/reset"][1]
    results = []

    def ros_caller():
        try:
            results.append(handler(TriggerRequest()))
        except Exception as e:
            results.append(e)
    t = threading.Thread(target=ros_caller)
    t.start()
    req = None
    for _ in range(500):
        req = next((f for f in c.frames() if f["op"] == "call_service"), None)
        if req:
            break
        time.sleep(0.01)
    assert req["service"] == "/unity/reset" and req["id"].startswith("service_request:/unity/reset:")
    c.send({"op": "service_response", "service": "/unity/reset", "id": req["id"], "result": True,
            "values": {"success": True, "message": "done"}})
    t.join(5)
    assert results[0].success is True and results[0].message == "done"
    # result false -> a failure for the ROS caller
    t = threading.Thread(target=ros_caller)
    t.start()
    for _ in range(500):
        req = next((f for f in c.frames() if f["op"] == "call_service"), None)
        if req:
            break
        time.sleep(0.01)
    c.send({"op": "service_response", "service": "/unity/reset", "id": req["id"], "result": False,
            "values": "scene is locked"})
    t.join(5)
    assert isinstance(results[1], Exception) and "scene is locked" in str(results[1])
    # A call pending when the client leaves fails at once, and the service goes away.
    t = threading.Thread(target=ros_caller)
    t0 = time.monotonic()
    t.start()
    while not c.session.forwarded:
        time.sleep(0.005)
    b.close_session(c.session)
    t.join(5)
    assert isinstance(results[2], Exception) and "disconnected" in str(results[2])
    assert time.monotonic() - t0 < 4.0  # generous: far below the 5 s service timeout it would otherwise take
    assert "/unity/reset" not in graph.services_ and not b.services


def test_close_removes_publishers_and_subscribers():
    graph, b = make()
    c1, c2 = Client(b), Client(b)
    for c in (c1, c2):
        c.send({"op": "advertise", "topic": "/shared", "type": "std_msgs/String", "id": "x"})
        c.send({"op": "subscribe", "topic": "/shared", "type": "std_msgs/String"})
    assert graph.pubs["/shared"][1] == 1 and len(graph.subs["/shared"]) == 1  # one rospy object per topic
    b.close_session(c1.session)
    assert "/shared" in graph.pubs and len(graph.subs["/shared"]) == 1
    b.close_session(c2.session)
    assert "/shared" not in graph.pubs and graph.subs["/shared"] == []
    assert not b.publishers and not b.subscribers and b.client_count() == 0


def test_call_service_args_forms_and_rosapi():
    graph, b = make(params_glob=("/ok/*",))
    graph.services_["/sb"] = ("std_srvs/SetBool", lambda r: SetBoolResponse(r.data, "got"))
    c = Client(b)
    c.send({"op": "call_service", "service": "sb", "args": [True], "id": None})
    r = c.frames()[0]
    assert r == {"op": "service_response", "service": "sb", "values": {"success": True, "message": "got"},
                 "result": True, "id": None}
    c.send({"op": "call_service", "service": "/rosapi/set_param", "args": {"name": "/ok/a", "value": "[1, 2]"},
            "id": "sp"})
    c.send({"op": "call_service", "service": "rosapi/get_param", "args": {"name": "/ok/a"}, "id": "gp"})
    c.send({"op": "call_service", "service": "/rosapi/get_param", "args": {"name": "/ok/missing"}, "id": "gm"})
    c.send({"op": "call_service", "service": "/rosapi/get_param", "args": {"name": "/secret"}, "id": "gs"})
    c.send({"op": "call_service", "service": "/rosapi/get_time", "args": {}, "id": "t"})
    out = {f["id"]: f for f in c.frames() if f["op"] == "service_response"}
    assert out["sp"]["result"] and graph.params["/ok/a"] == [1, 2]
    assert json.loads(out["gp"]["values"]["value"]) == [1, 2] and out["gp"]["service"] == "rosapi/get_param"
    assert out["gm"]["values"]["value"] == "null"
    assert out["gs"]["result"] is False and "params_glob" in out["gs"]["values"]
    assert out["t"]["values"]["time"] == {"secs": 1000, "nsecs": 0}


def test_allow_lists():
    graph, b = make(topics_glob=parse_globs("['/dandelion/*']"), services_glob=("/dandelion/*",))
    c = Client(b)
    c.send({"op": "subscribe", "topic": "/secret", "type": "std_msgs/String", "id": "s"})
    assert "not allowed by topics_glob" in c.statuses()[0]["msg"]
    c.send({"op": "advertise", "topic": "/dandelion/contact", "type": "std_msgs/String"})
    c.send({"op": "call_service", "service": "/other", "id": "c"})
    assert "not allowed by services_glob" in c.statuses()[0]["msg"]
    c.send({"op": "call_service", "service": "/rosapi/topics", "id": "t"})
    topics = c.frames()[0]["values"]["topics"]
    assert topics == ["/dandelion/contact"]


def test_auth_token_and_rosauth():
    graph, b = make(token="s3cret")
    c = Client(b)
    c.send({"op": "subscribe", "topic": "/x", "type": "std_msgs/String"})
    assert "not authenticated" in c.statuses()[0]["msg"] and c.outbox.close_code[0] == 1008
    c = Client(b)
    c.send({"op": "auth", "token": "wrong"})
    assert "authentication failed" in c.statuses()[0]["msg"] and c.outbox.close_code is not None
    c = Client(b)
    c.send({"op": "auth", "token": "s3cret"})
    c.send({"op": "advertise", "topic": "/x", "type": "std_msgs/String"})
    assert c.statuses() == [] and c.session.authenticated
    now = time.time()
    parts = ["client", "dest", "rand", now - 5, "admin", now + 60]
    mac = hashlib.sha512(("s3cret" + "".join(str(p) for p in parts)).encode()).hexdigest()
    c = Client(b)
    c.send({"op": "auth", "mac": mac, "client": "client", "dest": "dest", "rand": "rand", "t": parts[3],
            "level": "admin", "end": parts[5]})
    assert c.session.authenticated
    assert Client(b, token="s3cret").session.authenticated  # ?token= in the URL
    assert not Client(b, token="nope").session.authenticated


def test_fixture_frames_replayed_through_the_core():
    """Every recorded client frame is accepted (order as recorded; the service_response answers a call
    the test makes first, with the id the bridge gave it, as a real client echoes it)."""
    graph, b = make()
    rows = [json.loads(line) for line in open(os.path.join(FIXTURES, "client-frames.jsonl"))]
    c = Client(b)
    graph.pubs["/dandelion/state"] = ["dandelion/SwarmState", 1, False, None]
    for row in rows:
        f = dict(row["frame"])
        if f["op"] == "service_response":
            handler = graph.services_[f["service"]][1]
            res = []
            th = threading.Thread(target=lambda: res.append(handler(TriggerRequest())))
            th.start()
            while not c.session.forwarded:
                time.sleep(0.005)
            f["id"] = next(iter(c.session.forwarded))
            c.send(json.dumps(f).encode("ascii") if row["client"] == "ros#" else f)
            th.join(5)
            assert res and res[0].success
            continue
        c.send(json.dumps(f).encode("ascii") if row["client"] == "ros#" else f)
        errors = [s for s in c.statuses() if s["level"] == "error"]
        assert not errors, (row, errors)


# ------------------------------------------------------------------------- hypothesis fuzz
json_values = st.recursive(st.none() | st.booleans() | st.integers(-2 ** 70, 2 ** 70) |
                           st.floats(allow_nan=False) | st.text(max_size=20),
                           lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=8), ch, max_size=4),
                           max_leaves=12)
names = st.sampled_from(["/chatter", "chatter", "/a/b", "", "/", "~x", "/rosapi/topics", "rosapi/get_param",
                         "/sb", "/x y", "/peer/set_bool"])
types = st.sampled_from(["std_msgs/String", "std_msgs/msg/String", "geometry_msgs/PoseStamped", "std_msgs/Int32",
                         "std_srvs/SetBool", "std_srvs/srv/Trigger", "nope/Nope", "", "a/b/c/d"])
field = st.sampled_from(["topic", "service", "type", "id", "msg", "args", "throttle_rate", "queue_length",
                         "fragment_size", "latch", "queue_size", "result", "values", "level", "num", "total",
                         "data", "compression", "token"])
frame_st = st.fixed_dictionaries(
    {"op": st.sampled_from(sorted(OPS) + ["fragment", "bogus"])},
    optional={"topic": names, "service": names, "type": types, "id": json_values, "msg": json_values,
              "args": json_values, "extra": st.dictionaries(field, json_values, max_size=4)})


def flatten(f):
    f = dict(f)
    f.update(f.pop("extra", {}))
    return f


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frame_st.map(flatten) | st.binary(max_size=40) | st.text(max_size=40), min_size=1, max_size=12))
def test_fuzz_frames_never_break_the_core(batch):
    graph, b = make(max_frame_bytes=4000)
    graph.services_["/sb"] = ("std_srvs/SetBool", lambda r: SetBoolResponse(r.data, "ok"))
    c, other = Client(b), Client(b)
    other.send({"op": "subscribe", "topic": "/chatter", "type": "std_msgs/String"})
    for f in batch:
        c.send(f if isinstance(f, (str, bytes)) else json.dumps(f))
    out = c.frames()
    for f in out:
        assert f["op"] in ("status", "publish", "service_response", "fragment", "call_service")
        if f["op"] == "status":
            assert f["level"] in ("error", "warning", "info") and isinstance(f["msg"], str) and f["msg"]
    # Every frame was answered or accepted: the session handled all of them, nothing raised.
    assert c.session.frames_in >= len(batch)
    # The other client is unaffected and still served.
    other.frames()
    graph.ros_publish("/chatter", String("still here"))
    assert other.frames()[-1]["msg"] == {"data": "still here"}
    b.close_session(c.session)
    assert all(sid != c.session.id for e in b.subscribers.values() for sid in e.clients)
    assert all(sid != c.session.id for e in b.publishers.values() for sid, _ in e.regs)
    assert not b.services


def test_fragment_reassembler_is_bounded():
    r = frames.Reassembler(max_bytes=100, max_messages=2)
    r.add({"id": "a", "num": 0, "total": 3, "data": "x"})
    r.add({"id": "b", "num": 0, "total": 3, "data": "x"})
    with pytest.raises(frames.FrameError, match="in flight"):
        r.add({"id": "c", "num": 0, "total": 3, "data": "x"})
    with pytest.raises(frames.FrameError, match="exceeds the maximum"):
        r.add({"id": "a", "num": 1, "total": 3, "data": "y" * 200})
    assert len(r) == 1
    assert r.add({"id": "z", "num": 0, "total": 1.0, "data": "{}"}) == "{}"  # a float total (rosbridge) is read


def test_per_client_nonfinite_and_ros2_stamps():
    import math

    import genpy
    from geometry_msgs.msg import PointStamped
    graph, b = make()
    ros1 = Client(b)
    ros2 = Outbox(b.clock, control_limit=100, default_queue_length=100)
    s2 = b.open_session(ros2, "ros2-finite", None, "finite")
    bad = Outbox(b.clock, control_limit=100, default_queue_length=100)
    b.open_session(bad, "bad", None, "zero")
    got, _ = bad.pop()
    assert "nonfinite='zero' is not one of null, finite, literal" in json.loads(got[0])["msg"]
    ros1.send({"op": "subscribe", "topic": "/p", "type": "geometry_msgs/PointStamped"})
    s2.receive(json.dumps({"op": "subscribe", "topic": "/p", "type": "geometry_msgs/msg/PointStamped"}))
    m = PointStamped()
    m.header.stamp = genpy.Time(10, 20)
    m.point.x, m.point.y = math.nan, 1.0
    graph.ros_publish("/p", m)
    one = ros1.frames()[0]["msg"]
    got, _ = ros2.pop()
    two = json.loads(got[0])["msg"]
    assert one["header"]["stamp"] == {"secs": 10, "nsecs": 20} and one["point"]["x"] is None
    assert two["header"]["stamp"] == {"sec": 10, "nanosec": 20} and two["point"] == {"x": 0.0, "y": 1.0, "z": 0.0}
