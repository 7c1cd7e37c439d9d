"""The ROS-TCP-Connector command layer (unity_bridge/tcp_endpoint/endpoint.py) on an in-process graph (no
sockets, no master): a Unity service taken over by a newer connection, a caller failed when Unity removes
its service (and only that service's), max_pending_calls, and a subscriber lane that keeps the newest
messages when Unity stalls."""
import json
import threading

from std_msgs.msg import String
from std_srvs.srv import TriggerRequest, TriggerResponse

from unity_bridge.config import BridgeConfig
from unity_bridge.protocol.outbox import Outbox
from unity_bridge.tcp_endpoint import frames
from unity_bridge.tcp_endpoint.endpoint import Endpoint, serialize

from loopback import LoopbackGraph


class Unity:
    """One connection of the endpoint, its outbox read back as (destination, payload) frames."""

    def __init__(self, ep):
        cfg = ep.config
        self.outbox = Outbox(lambda: 0.0, control_limit=cfg.control_queue_length,
                             default_queue_length=cfg.default_queue_length)
        self.conn = ep.open(self.outbox, "test")
        self.decoder = frames.Decoder(cfg.max_frame_bytes)

    def command(self, name, **params):
        self.conn.receive(name, json.dumps(params).encode())

    def frames(self):
        out = []
        while True:
            got, _ = self.outbox.pop()
            if not got:
                return [(d, json.loads(p) if d.startswith("__") else p)
                        for d, p in self.decoder.feed(b"".join(out))]
            out.extend(got)


def make(**cfg):
    graph = LoopbackGraph()
    return graph, Endpoint(graph, BridgeConfig(**cfg).validate(), spawn=lambda fn: fn())


def call_in_thread(graph, service):
    """A ROS caller of the Trigger service ``service`` (blocks until Unity answers): -> (thread, result)."""
    result = {}

    def run():
        try:
            result["response"] = graph.services_[service][1](TriggerRequest())
        except Exception as e:
            result["error"] = str(e)
    t = threading.Thread(target=run)
    t.start()
    return t, result


def wait_request(unity):
    for _ in range(500):
        fs = unity.frames()
        if fs:
            return fs
        threading.Event().wait(0.01)
    raise AssertionError("no __request")


def test_a_newer_connection_takes_over_a_unity_service():
    graph, ep = make(client_service_timeout_s=5.0)
    a, b = Unity(ep), Unity(ep)
    a.frames(), b.frames()  # the handshakes
    a.command("__unity_service", topic="/unity/s", message_name="std_srvs/Trigger")
    b.command("__unity_service", topic="unity/s", message_name="std_srvs/Trigger")
    assert [d for d, _ in a.frames()] == ["__warn"]
    t, result = call_in_thread(graph, "/unity/s")
    (dest, head), (name, payload) = wait_request(b)
    assert dest == "__request" and head == {"srv_id": 1} and name == "unity/s"  # b's own spelling and ids
    assert a.frames() == []
    b.command("__response", srv_id=1)
    b.conn.receive("unity/s", serialize(TriggerResponse(True, "from b")))
    t.join(5)
    assert result["response"].message == "from b"


def test_removing_a_unity_service_fails_its_waiting_caller_only():
    graph, ep = make(client_service_timeout_s=5.0)
    u = Unity(ep)
    u.command("__unity_service", topic="/unity/s", message_name="std_srvs/Trigger")
    u.command("__unity_service", topic="/unity/other", message_name="std_srvs/Trigger")
    u.frames()
    t, result = call_in_thread(graph, "/unity/s")
    wait_request(u)
    t2, result2 = call_in_thread(graph, "/unity/other")
    (_, head), (name, _) = wait_request(u)
    assert head == {"srv_id": 2} and name == "/unity/other"
    u.command("__remove_unity_service", topic="/unity/s")
    t.join(5)
    assert "removed by Unity" in result["error"]
    assert "/unity/s" not in graph.services_
    u.command("__response", srv_id=1)  # a late answer: a warning, nothing else
    u.conn.receive("/unity/s", serialize(TriggerResponse(True, "late")))
    assert [d for d, _ in u.frames()] == ["__warn"]
    assert t2.is_alive()  # the other service's caller still waits, and gets its answer
    u.command("__response", srv_id=2)
    u.conn.receive("/unity/other", serialize(TriggerResponse(True, "other")))
    t2.join(5)
    assert result2["response"].message == "other"


def test_max_pending_calls_answers_the_extra_call_at_once():
    graph, ep = make(max_pending_calls=2)
    release = threading.Event()
    graph.services_["/ros/slow"] = ("std_srvs/Trigger", lambda r: (release.wait(5), TriggerResponse(True, "ok"))[1])
    threads = []
    ep.spawn = lambda fn: threads.append(threading.Thread(target=fn)) or threads[-1].start()
    u = Unity(ep)
    u.frames()
    u.command("__ros_service", topic="/ros/slow", message_name="std_srvs/Trigger")
    for srv_id in (1, 2, 3):
        u.command("__request", srv_id=srv_id)
        u.conn.receive("/ros/slow", serialize(TriggerRequest()))
    got = u.frames()
    assert [d for d, _ in got] == ["__error", "__response", "/ros/slow"]
    assert "max_pending_calls" in got[0][1]["text"] and got[1][1] == {"srv_id": 3} and got[2][1] == b""
    release.set()
    for t in threads:
        t.join(5)
    got = u.frames()
    heads = sorted(p["srv_id"] for d, p in got if d == "__response")
    assert heads == [1, 2]
    assert all(TriggerResponse().deserialize(p).message == "ok" for d, p in got if d == "/ros/slow")


def test_a_stalled_unity_keeps_the_newest_messages_of_each_topic():
    graph, ep = make(default_queue_length=3)
    u = Unity(ep)
    u.frames()
    u.command("__subscribe", topic="/ros/out", message_name="std_msgs/String")
    for i in range(10):
        graph.ros_publish("/ros/out", String(f"m{i}"))
    got = [String().deserialize(p).data for d, p in u.frames()]
    assert got == ["m7", "m8", "m9"]
    assert u.outbox.dropped == 7
    ep.close(u.conn)
    assert not graph.subs["/ros/out"]  # the last subscriber gone: the ROS subscriber too
