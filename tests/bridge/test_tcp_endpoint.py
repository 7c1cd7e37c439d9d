"""The ROS-TCP-Connector endpoint (unity_bridge/tcp_endpoint/) through a real bridge process, a ROS peer
node and a client written from the protocol (tcp_unity.py): handshake, topics both ways, services both
ways, the topic list, two connections at once, the __remove_* commands, cleanup, a connection dropped
mid-call, and malformed frames and lengths."""
import json
import struct
import threading
import time

import pytest
import rosgraph
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String
from std_srvs.srv import SetBoolRequest, SetBoolResponse, TriggerRequest, TriggerResponse

from bridge_support import start_bridge
from tcp_unity import TcpUnity, frame, ser
from dandelion.testing.processes import free_port

MAX_FRAME = 200_000


@pytest.fixture(scope="module")
def tcp_bridge(roscore, peer):
    port = free_port()
    b = start_bridge("--tcp-endpoint-port", str(port), "--client-service-timeout-s", "20",
                     "--max-frame-bytes", str(MAX_FRAME), "--name", "unity_bridge_tcp",
                     "--topics-glob", "['/peer/*', '/unity/*', '/rosout*']")
    b.tcp_port = port
    try:
        yield b
    finally:
        b.stop()


@pytest.fixture
def unity(tcp_bridge):
    clients = []

    def make():
        c = TcpUnity(tcp_bridge.tcp_port)
        dest, hs = c.recv()
        assert dest == "__handshake", (dest, hs)
        clients.append(c)
        return c
    yield make
    for c in clients:
        c.close()


def is_cmd(name):
    return lambda d, p: d == name


def errors(client):
    return [p["text"] for d, p in client.seen if d == "__error"]


def master():
    return rosgraph.Master("/tcp_test")


def wait_for(pred, what, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(0.05)


def nodes_of(kind, name):
    """kind 0 publishers, 1 subscribers, 2 services: the nodes the master lists for ``name``."""
    for n, nodes in master().getSystemState()[kind]:
        if n == name:
            return nodes
    return []


def pump(client, topic, payload, until, attempts=100):
    """Publish ``payload`` on ``topic`` until a frame matching ``until`` comes back (the ROS connection
    between the bridge's publisher and the peer's subscriber takes a moment to come up)."""
    for _ in range(attempts):
        client.send(topic, payload)
        try:
            return client.recv_until(until, 0.2)[0]
        except AssertionError:
            pass
    raise AssertionError(f"nothing came back for {topic}; frames: {client.seen[-10:]}")


def test_handshake_is_first_and_names_ros1(tcp_bridge):
    c = TcpUnity(tcp_bridge.tcp_port)
    try:
        dest, hs = c.recv()
        assert dest == "__handshake"
        assert hs["version"] == "v0.7.0"
        assert isinstance(hs["metadata"], str) and json.loads(hs["metadata"]) == {"protocol": "ROS1"}
    finally:
        c.close()


def test_topics_both_ways(unity):
    u = unity()
    u.command("__publish", {"topic": "/peer/echo_in", "message_name": "std_msgs/String", "queue_size": 10,
                            "latch": False})
    u.command("__subscribe", {"topic": "/peer/echo_out", "message_name": "std_msgs/String"})
    dest, payload = pump(u, "/peer/echo_in", ser(String("hi")), lambda d, p: d == "/peer/echo_out")
    assert String().deserialize(payload).data == "echo:hi"
    u.keepalive()  # ignored, the connection goes on

    # Nested fields and stamps survive; relative names are echoed as Unity wrote them.
    u.command("__publish", {"topic": "peer/pose_in", "message_name": "geometry_msgs/PoseStamped",
                            "queue_size": 10, "latch": False})
    u.command("__subscribe", {"topic": "peer/pose_out", "message_name": "geometry_msgs/msg/PoseStamped"})
    p = PoseStamped()
    p.header.frame_id, p.header.stamp.secs, p.header.stamp.nsecs = "world", 12, 345
    p.pose.position.x, p.pose.orientation.w = 1.25, 1.0
    dest, payload = pump(u, "peer/pose_in", ser(p), lambda d, p: d == "peer/pose_out")
    got = PoseStamped().deserialize(payload)
    got.header.seq = 0  # rospy's publisher numbers the header
    assert ser(got) == ser(p)
    assert errors(u) == []


def test_latched_topic_reaches_a_late_subscriber(unity):
    a, b = unity(), unity()
    for c in (a, b):
        c.command("__subscribe", {"topic": "/peer/latched", "message_name": "std_msgs/String"})
        (_, payload), _ = c.recv_until(lambda d, p: d == "/peer/latched", 10)
        assert String().deserialize(payload).data == "latched hello"


def test_unity_calls_a_ros_service(unity):
    u = unity()
    u.command("__ros_service", {"topic": "/peer/set_bool", "message_name": "std_srvs/SetBool"})
    u.command("__request", {"srv_id": 7})
    u.send("/peer/set_bool", ser(SetBoolRequest(True)))
    (dest, head), _ = u.recv_until(is_cmd("__response"), 10)
    assert head == {"srv_id": 7}
    dest, payload = u.recv()  # the payload frame follows its header at once
    assert dest == "/peer/set_bool"
    r = SetBoolResponse().deserialize(payload)
    assert (r.success, r.message) == (True, "peer got True")


def test_a_failing_ros_call_still_answers_its_srv_id(unity):
    u = unity()
    u.command("__ros_service", {"topic": "/peer/nobody_here", "message_name": "std_srvs/Trigger"})
    u.command("__request", {"srv_id": 3})
    u.send("/peer/nobody_here", ser(TriggerRequest()))
    (dest, head), before = u.recv_until(is_cmd("__response"), 20)
    assert head == {"srv_id": 3}
    assert any("/peer/nobody_here" in t for t in errors(u)), before
    assert u.recv() == ("/peer/nobody_here", b"")
    # Not registered with __ros_service: the same, naming the fix.
    u.command("__request", {"srv_id": 4})
    u.send("/peer/set_bool", ser(SetBoolRequest(True)))
    (dest, head), _ = u.recv_until(is_cmd("__response"), 10)
    assert head == {"srv_id": 4} and u.recv() == ("/peer/set_bool", b"")
    assert any("__ros_service" in t for t in errors(u))


def test_ros_calls_a_service_unity_provides(unity):
    u = unity()
    u.command("__unity_service", {"topic": "/unity/trigger", "message_name": "std_srvs/Trigger"})
    u.command("__subscribe", {"topic": "/peer/call_result", "message_name": "std_msgs/String"})
    u.command("__publish", {"topic": "/peer/call", "message_name": "std_msgs/String", "queue_size": 10,
                            "latch": False})
    wait_for(lambda: nodes_of(2, "/unity/trigger"), "the service on the master")
    srv_id = None
    for _ in range(100):  # until the peer's subscriber is connected and the request comes
        u.send("/peer/call", ser(String("/unity/trigger")))
        try:
            (dest, head), _ = u.recv_until(is_cmd("__request"), 0.3)
        except AssertionError:
            continue
        srv_id = head["srv_id"]
        break
    assert isinstance(srv_id, int)
    dest, payload = u.recv()
    assert dest == "/unity/trigger" and payload == ser(TriggerRequest())
    u.command("__response", {"srv_id": srv_id})
    u.send("/unity/trigger", ser(TriggerResponse(True, "from unity")))
    (_, payload), _ = u.recv_until(lambda d, p: d == "/peer/call_result", 10)
    out = json.loads(String().deserialize(payload).data)
    assert out["ok"] and out["success"] is True and out["message"] == "from unity", out
    # Further requests the peer sent meanwhile (the pump above) are answered too or time out harmlessly.


def test_topic_list_is_filtered_by_the_allow_list(unity):
    u = unity()
    u.command("__topic_list", {})
    (_, lst), _ = u.recv_until(is_cmd("__topic_list"), 10)
    pairs = dict(zip(lst["topics"], lst["types"]))
    assert len(lst["topics"]) == len(lst["types"])
    assert pairs["/peer/echo_out"] == "std_msgs/String"
    assert pairs["/peer/pose_out"] == "geometry_msgs/PoseStamped"
    assert "/client_count" not in pairs  # published, but not in topics_glob


def test_two_connections_each_receive_and_keep_their_own_srv_ids(unity):
    a, b = unity(), unity()
    for c in (a, b):
        c.command("__subscribe", {"topic": "/peer/echo_out", "message_name": "std_msgs/String"})
    a.command("__publish", {"topic": "/peer/echo_in", "message_name": "std_msgs/String"})
    pump(a, "/peer/echo_in", ser(String("both")), lambda d, p: d == "/peer/echo_out")
    (_, payload), _ = b.recv_until(lambda d, p: d == "/peer/echo_out", 10)
    assert String().deserialize(payload).data == "echo:both"  # the older connection still receives

    # Both use srv_id 1 at the same moment: each gets its own answer (ids are per connection).
    for c, value in ((a, True), (b, False)):
        c.command("__ros_service", {"topic": "/peer/set_bool", "message_name": "std_srvs/SetBool"})
        c.send_raw(frame("__request", b'{"srv_id": 1}') + frame("/peer/set_bool", ser(SetBoolRequest(value))))
    for c, value in ((a, True), (b, False)):
        (_, head), _ = c.recv_until(is_cmd("__response"), 10)
        assert head == {"srv_id": 1}
        dest, payload = c.recv()
        assert SetBoolResponse().deserialize(payload).message == f"peer got {value}"


def test_remove_commands_and_cleanup_on_leave(tcp_bridge, unity):
    u = unity()
    u.command("__publish", {"topic": "/unity/out", "message_name": "std_msgs/String"})
    u.command("__subscribe", {"topic": "/unity/in", "message_name": "std_msgs/String"})
    u.command("__unity_service", {"topic": "/unity/svc", "message_name": "std_srvs/Trigger"})
    me = "/unity_bridge_tcp"
    wait_for(lambda: me in nodes_of(0, "/unity/out") and me in nodes_of(1, "/unity/in")
             and nodes_of(2, "/unity/svc"), "registrations on the master")
    u.command("__remove_publisher", {"topic": "/unity/out"})
    u.command("__remove_subscriber", {"topic": "/unity/in"})
    u.command("__remove_unity_service", {"topic": "/unity/svc"})
    wait_for(lambda: me not in nodes_of(0, "/unity/out") and me not in nodes_of(1, "/unity/in")
             and not nodes_of(2, "/unity/svc"), "removals on the master")
    u.command("__remove_subscriber", {"topic": "/unity/in"})  # twice: a warning, nothing else
    (_, w), _ = u.recv_until(is_cmd("__warn"), 5)
    assert "not subscribed" in w["text"]

    v = unity()
    v.command("__publish", {"topic": "/unity/out2", "message_name": "std_msgs/String"})
    v.command("__unity_service", {"topic": "/unity/svc2", "message_name": "std_srvs/Trigger"})
    wait_for(lambda: me in nodes_of(0, "/unity/out2") and nodes_of(2, "/unity/svc2"), "registrations")
    v.close()
    wait_for(lambda: me not in nodes_of(0, "/unity/out2") and not nodes_of(2, "/unity/svc2"),
             "cleanup after the connection left")
    assert errors(u) == []


def _ros_calls(unity_client, service, marker):
    """The peer calls ``service`` (std_srvs/Trigger); -> the __request srv_id Unity got."""
    unity_client.command("__publish", {"topic": "/peer/call", "message_name": "std_msgs/String"})
    for _ in range(100):
        unity_client.send("/peer/call", ser(String(service)))
        try:
            (_, head), _ = unity_client.recv_until(is_cmd("__request"), 0.3)
            return head["srv_id"]
        except AssertionError:
            continue
    raise AssertionError(f"{marker}: no __request")


def test_connection_dropped_mid_call(tcp_bridge, unity):
    # ROS calls Unity, Unity leaves before answering: the ROS caller fails at once, naming the reason.
    watcher = unity()
    watcher.command("__subscribe", {"topic": "/peer/call_result", "message_name": "std_msgs/String"})
    u = unity()
    u.command("__unity_service", {"topic": "/unity/leaving", "message_name": "std_srvs/Trigger"})
    wait_for(lambda: nodes_of(2, "/unity/leaving"), "the service on the master")
    _ros_calls(u, "/unity/leaving", "leaving")
    u.close()
    (_, payload), _ = watcher.recv_until(
        lambda d, p: d == "/peer/call_result" and json.loads(String().deserialize(p).data)["service"]
        == "/unity/leaving", 15)
    out = json.loads(String().deserialize(payload).data)
    assert not out["ok"] and "disconnected" in out["error"], out  # not the 20 s timeout's text

    # Unity calls a slow ROS service and leaves before the answer: nothing breaks, the next one works.
    v = unity()
    v.command("__ros_service", {"topic": "/peer/slow", "message_name": "std_srvs/Trigger"})
    v.command("__request", {"srv_id": 1})
    v.send("/peer/slow", ser(TriggerRequest()))
    time.sleep(0.3)  # let the call start (not a timing assertion: either order must work)
    v.close()
    w = unity()
    w.command("__ros_service", {"topic": "/peer/set_bool", "message_name": "std_srvs/SetBool"})
    w.command("__request", {"srv_id": 1})
    w.send("/peer/set_bool", ser(SetBoolRequest(True)))
    w.recv_until(is_cmd("__response"), 10)
    assert SetBoolResponse().deserialize(w.recv()[1]).success is True
    time.sleep(3.5)  # the slow call finishes for a connection that is gone
    assert "Traceback" not in tcp_bridge.output()


def test_bad_input_gets_errors_and_the_connection_goes_on(unity):
    u = unity()
    cases = [
        (frame("__subscribe", b"{not json"), "not UTF-8 JSON"),
        (frame("__subscribe", b"[1, 2]"), "JSON object"),
        (frame("__nonsense", b"{}"), "unknown system command"),
        (frame("__subscribe", json.dumps({"topic": "/peer/x"}).encode()), "message_name"),
        (frame("__subscribe", json.dumps({"topic": "/peer/x", "message_name": "no_pkg/Nope"}).encode()),
         "no_pkg/Nope"),
        (frame("__subscribe", json.dumps({"topic": "/secret", "message_name": "std_msgs/String"}).encode()),
         "not allowed"),
        (frame("__publish", json.dumps({"topic": "/peer/y", "message_name": "std_msgs/String",
                                        "queue_size": "ten"}).encode()), "queue_size"),
        (frame("__request", b'{"srv_id": "one"}'), "srv_id"),
        (frame("/peer/not_registered", b"\x00\x00\x00\x00"), "not registered to publish"),
        (frame(b"\xff\xfe/bad", b"abc"), "not UTF-8"),
    ]
    for data, text in cases:
        u.send_raw(data)
        (_, err), _ = u.recv_until(is_cmd("__error"), 5)
        assert text in err["text"], (text, err)
    # A message that is not the registered type's serialization.
    u.command("__publish", {"topic": "/peer/pose_in", "message_name": "geometry_msgs/PoseStamped"})
    u.send("/peer/pose_in", b"\x01\x02\x03")
    (_, err), _ = u.recv_until(is_cmd("__error"), 5)
    assert "PoseStamped" in err["text"]
    # Frames split at every byte and several in one write are read the same.
    u.command("__subscribe", {"topic": "/peer/echo_out", "message_name": "std_msgs/String"})
    u.command("__publish", {"topic": "/peer/echo_in", "message_name": "std_msgs/String"})
    pump(u, "/peer/echo_in", ser(String("warm")), lambda d, p: d == "/peer/echo_out")
    data = frame("/peer/echo_in", ser(String("split")))
    for i in range(len(data)):
        u.send_raw(data[i:i + 1])
    u.send_raw(b"\0" * 8 + frame("/peer/echo_in", ser(String("a"))) + frame("/peer/echo_in", ser(String("b"))))
    got = []
    while "echo:b" not in got:
        (_, payload), _ = u.recv_until(lambda d, p: d == "/peer/echo_out", 5)
        got.append(String().deserialize(payload).data)
    assert [g for g in got if g != "echo:warm"] == ["echo:split", "echo:a", "echo:b"]


@pytest.mark.parametrize("data, text", [
    (struct.pack("<I", 1_000_000) + b"x" * 16, "destination length"),
    (frame("/peer/echo_in", b"")[:-4] + struct.pack("<I", MAX_FRAME + 1), "max_frame_bytes"),
])
def test_impossible_lengths_close_the_connection_with_an_error(tcp_bridge, unity, data, text):
    u = unity()
    bystander = unity()
    u.send_raw(data)
    (_, err), _ = u.recv_until(is_cmd("__error"), 5)
    assert text in err["text"]
    with pytest.raises(EOFError):
        u.recv(5)
    bystander.command("__topic_list", {})
    bystander.recv_until(is_cmd("__topic_list"), 10)  # the endpoint serves the others on


def test_bind_address_and_max_clients(roscore):
    port = free_port()
    b = start_bridge("--address", "127.0.0.2", "--max-clients", "2", "--tcp-endpoint-port", str(port),
                     "--client-count-topic", "", "--name", "unity_bridge_tcp_limits")
    clients = []
    try:
        with pytest.raises(OSError):  # bound to 127.0.0.2 only, as the websocket
            TcpUnity(port, host="127.0.0.1")
        for _ in range(2):
            clients.append(TcpUnity(port, host="127.0.0.2"))
            assert clients[-1].recv()[0] == "__handshake"
        extra = TcpUnity(port, host="127.0.0.2")
        dest, err = extra.recv()
        assert dest == "__error" and "max_clients (2)" in err["text"]
        with pytest.raises(EOFError):
            extra.recv()
        clients[0].close()
        for _ in range(100):  # a freed slot is usable again, once the bridge has seen the close
            again = TcpUnity(port, host="127.0.0.2")
            if again.recv()[0] == "__handshake":
                clients[0] = again
                break
            again.close()
            time.sleep(0.05)
        else:
            raise AssertionError("the freed slot was never given out")
    finally:
        for c in clients:
            c.close()
        b.stop()


def test_token_with_the_tcp_endpoint_is_refused_at_start(roscore):
    with pytest.raises(RuntimeError, match="no way to present a token"):
        start_bridge("--token", "s3cret", "--tcp-endpoint-port", str(free_port()), "--name", "unity_bridge_tcp_tok")


def test_a_flooding_unity_is_held_to_the_inbound_rate_and_loses_nothing(roscore, peer):
    """max_inbound_rate_hz bounds a ROS-TCP-Connector client as it does a websocket client: 800 publishes sent
    in one go reach ROS every one, in order, no faster than the rate (a floor on the time they take, which a
    loaded machine can only lengthen), and the bridge names the connection it held back."""
    port, rate, burst, n = free_port(), 400.0, 20, 800
    b = start_bridge("--tcp-endpoint-port", str(port), "--max-inbound-rate-hz", str(rate), "--inbound-burst",
                     str(burst), "--name", "unity_bridge_tcp_rate")
    u = TcpUnity(port)
    try:
        assert u.recv()[0] == "__handshake"
        u.command("__publish", {"topic": "/peer/echo_in", "message_name": "std_msgs/String", "queue_size": 10,
                                "latch": False})
        u.command("__subscribe", {"topic": "/peer/echo_out", "message_name": "std_msgs/String"})
        pump(u, "/peer/echo_in", ser(String("warm")), lambda d, p: d == "/peer/echo_out")
        u.send_raw(b"".join(frame("/peer/echo_in", ser(String(f"r{i}"))) for i in range(n)))
        got, times = [], []
        while len(got) < n:
            dest, payload = u.recv(30)
            text = String().deserialize(payload).data if dest == "/peer/echo_out" else ""
            if text.startswith("echo:r"):
                got.append(int(text[6:]))
                times.append(time.monotonic())
        assert got == list(range(n))
        assert times[-1] - times[0] >= (n - 2 * burst) / rate * 0.95, times[-1] - times[0]
        assert "Unity" in b.output() and "publishes faster than max_inbound_rate_hz (400 messages/s)" in b.output()
    finally:
        u.close()
        b.stop()
