"""roslibpy 2.1.0 (a real rosbridge client, from PyPI) against unity_bridge, with a real ROS peer node on
the other side: topics both ways, services both ways, params, /rosapi, cleanup when clients leave."""
import json
import math
import queue
import time

import pytest
import rosgraph
import roslibpy

from bridge_support import run, start_bridge  # noqa: F401  (fixtures: roscore, peer, bridge)


def connect(bridge):
    ros = roslibpy.Ros("127.0.0.1", bridge.port)
    ros.run(timeout=10)
    assert ros.is_connected
    return ros


def close(ros):
    # Never ros.terminate(): it stops twisted's reactor, which cannot restart in this process.
    ros.close()


@pytest.fixture
def ros(bridge):
    r = connect(bridge)
    try:
        yield r
    finally:
        close(r)


def get(q, timeout_s=10.0):
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"nothing arrived within {timeout_s} s") from None


def subscribe(ros, topic, type_name, **kw):
    q = queue.Queue()
    t = roslibpy.Topic(ros, topic, type_name, **kw)
    t.subscribe(q.put)
    return t, q


def wait_subscribed(topic, min_subs=1, timeout_s=10.0):
    """Until the master lists a subscriber on ``topic`` (so a publish is not lost to connection set-up)."""
    m = rosgraph.Master("/bridge_test")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        subs = dict((t, n) for t, n in m.getSystemState()[1])
        if len(subs.get(topic, [])) >= min_subs:
            return
        time.sleep(0.05)
    raise AssertionError(f"no subscriber on {topic} after {timeout_s} s")


def publish_until(pub, msg, q, timeout_s=10.0):
    """Publish until the first message arrives (ROS connections take a moment), then return it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pub.publish(roslibpy.Message(msg))
        try:
            return q.get(timeout=0.2)
        except queue.Empty:
            pass
    raise AssertionError("nothing came back")


def test_topics_both_ways_through_a_ros_node(ros):
    echo, q = subscribe(ros, "/peer/echo_out", "std_msgs/String")
    pub = roslibpy.Topic(ros, "/peer/echo_in", "std_msgs/String")
    pub.advertise()
    first = publish_until(pub, {"data": "warm-up"}, q)
    assert first["data"] == "echo:warm-up"
    for i in range(20):
        pub.publish(roslibpy.Message({"data": f"n{i}"}))
    got = []
    while len(got) < 20:
        d = get(q)["data"]
        if d != "echo:warm-up":  # late echoes of the repeated warm-up
            got.append(d)
    assert got == [f"echo:n{i}" for i in range(20)]  # all of them, in order
    # Nested types with stamps survive the trip ROS -> client exactly.
    pose_out, pq = subscribe(ros, "/peer/pose_out", "geometry_msgs/PoseStamped")
    pose_in = roslibpy.Topic(ros, "/peer/pose_in", "geometry_msgs/PoseStamped")
    pose_in.advertise()
    msg = {"header": {"seq": 0, "stamp": {"secs": 1700000000, "nsecs": 123}, "frame_id": "Unity"},
           "pose": {"position": {"x": 0.25, "y": -1, "z": 1.5}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    back = publish_until(pose_in, msg, pq)
    assert back["header"]["stamp"] == {"secs": 1700000000, "nsecs": 123}
    assert back["header"]["frame_id"] == "Unity" and back["pose"]["position"] == {"x": 0.25, "y": -1.0, "z": 1.5}
    for t in (echo, pub, pose_out, pose_in):
        t.unsubscribe() if t.is_subscribed else t.unadvertise()


def test_services_both_ways(ros):
    svc = roslibpy.Service(ros, "/peer/set_bool", "std_srvs/SetBool")
    r = svc.call(roslibpy.ServiceRequest({"data": True}), timeout=10)
    assert r["success"] is True and r["message"] == "peer got True"
    with pytest.raises(roslibpy.core.ServiceException, match="does not exist"):
        roslibpy.Service(ros, "/nobody/here", "std_srvs/Trigger").call(roslibpy.ServiceRequest({}), timeout=10)

    # A client-advertised service, called by a ROS node; True and False answers.
    answers = {"ok": True}

    def handler(request, response):
        response["success"] = answers["ok"]
        response["message"] = "from roslibpy"
        return answers["ok"]
    mine = roslibpy.Service(ros, "/py_svc", "std_srvs/Trigger")
    mine.advertise(handler)
    results, rq = subscribe(ros, "/peer/call_result", "std_msgs/String")
    call = roslibpy.Topic(ros, "/peer/call", "std_msgs/String")
    call.advertise()
    wait_subscribed("/peer/call_result", 1)
    out = json.loads(publish_until(call, {"data": "/py_svc"}, rq)["data"])
    assert out == {**out, "ok": True, "success": True, "message": "from roslibpy"}
    answers["ok"] = False  # result:false must be a failure for the ROS caller
    call.publish(roslibpy.Message({"data": "/py_svc"}))
    out = json.loads(get(rq)["data"])
    assert out["ok"] is False and "failed in the client" in out["error"]
    mine.unadvertise()
    results.unsubscribe()
    call.unadvertise()


def test_params_and_rosapi(ros):
    p = roslibpy.Param(ros, "/bridge_test/gains")
    p.set({"kp": 1.5, "names": ["a", "b"]}, timeout=10)
    assert p.get(timeout=10) == {"kp": 1.5, "names": ["a", "b"]}
    assert "/bridge_test/gains/kp" in ros.get_params()
    p.delete(timeout=10)
    assert roslibpy.Param(ros, "/bridge_test/gains").get(timeout=10) is None  # missing -> "null"
    topics = ros.get_topics()
    assert "/peer/echo_out" in topics and "/client_count" in topics
    assert ros.get_topic_type("/peer/echo_out") == "std_msgs/String"
    assert "/peer/set_bool" in ros.get_services()
    assert ros.get_service_type("/peer/set_bool") == "std_srvs/SetBool"
    nodes = ros.get_nodes()
    assert "/bridge_test_peer" in nodes and "/unity_bridge" in nodes
    t = ros.get_time()
    assert abs(t["secs"] + t["nsecs"] * 1e-9 - time.time()) < 60  # wall-clock ROS time (no /use_sim_time)
    details = ros.get_message_details("geometry_msgs/PoseStamped")
    types = {d["type"]: d for d in details["typedefs"]}
    assert types["geometry_msgs/PoseStamped"]["fieldnames"] == ["header", "pose"]
    assert "geometry_msgs/Point" in types


def test_latched_topics_reach_every_client(bridge, ros):
    _, q = subscribe(ros, "/peer/latched", "std_msgs/String")
    assert get(q)["data"] == "latched hello"
    other = connect(bridge)
    try:
        _, q2 = subscribe(other, "/peer/latched", "std_msgs/String")  # the bridge's subscriber exists already
        assert get(q2)["data"] == "latched hello"
    finally:
        close(other)


def test_nan_goes_out_as_null_and_is_logged(bridge, ros):
    _, q = subscribe(ros, "/peer/nan", "std_msgs/Float64")
    req = roslibpy.Topic(ros, "/peer/nan_req", "std_msgs/Empty")
    req.advertise()
    m = publish_until(req, {}, q)
    assert m == {"data": None}
    deadline = time.monotonic() + 5
    while "NaN/Inf" not in bridge.output() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "std_msgs/Float64.data is NaN/Inf" in bridge.output()


def test_client_count_and_cleanup_when_a_client_leaves(bridge, ros):
    _, cq = subscribe(ros, "/client_count", "std_msgs/Int32")
    # This test's client is the only one meant to be connected now; a client an earlier test closed may still
    # be leaving (roslibpy's close does not wait for the bridge), so wait for the count to come down to it.
    base, deadline = get(cq)["data"], time.monotonic() + 10
    while base != 1 and time.monotonic() < deadline:
        base = get(cq)["data"]
    assert base == 1
    other = connect(bridge)
    assert get(cq)["data"] == base + 1
    svc = roslibpy.Service(other, "/leaving/svc", "std_srvs/Trigger")
    svc.advertise(lambda req, resp: True)
    pub = roslibpy.Topic(other, "/leaving/topic", "std_msgs/String")
    pub.advertise()
    master = rosgraph.Master("/bridge_test")
    deadline = time.monotonic() + 10

    def registered():
        pubs, _, srvs = master.getSystemState()
        return any(t == "/leaving/topic" for t, _ in pubs), any(s == "/leaving/svc" for s, _ in srvs)
    while registered() != (True, True) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert registered() == (True, True)
    close(other)
    assert get(cq)["data"] == base
    deadline = time.monotonic() + 10
    while registered() != (False, False) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert registered() == (False, False), "the client's publisher/service outlived it"
