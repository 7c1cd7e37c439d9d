"""Over a raw websocket (websockets' client): the recorded ROS# frames replayed exactly as ROS# sends them
(ASCII JSON in binary messages split into 1024-byte continuation frames, "id": null, fragment_size
2147483647, ROS 2 type names), and bad input: each answered with a status frame or a clean close, the
server and other clients unaffected. Limits: max frame size, max clients, auth token, bind address."""
import asyncio
import json
import math
import os
import time

import pytest
import rosgraph
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from bridge_support import Raw, run, start_bridge, thread_cpus

FIXTURES = os.environ.get("DANDELION_FIXTURES",
                          os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixtures"))
ROWS = [json.loads(line) for line in open(os.path.join(FIXTURES, "client-frames.jsonl"))]
ROSSHARP = [r["frame"] for r in ROWS if r["client"] == "ros#"]


def ros_sharp(frame, chunk=1024):
    """ROS# serialization: ASCII JSON (non-ASCII escaped), sent binary in ``chunk``-byte frames."""
    return json.dumps(frame, ensure_ascii=True).encode("ascii"), chunk


async def open_raw(bridge, path=""):
    return Raw(await connect(f"ws://127.0.0.1:{bridge.port}{path}", max_size=None, compression=None))


async def rs_send(raw, frame):
    data, chunk = ros_sharp(frame)
    await raw.send(data, binary=True, chunk=chunk)


def frame_of(op, **match):
    return next(f for f in ROSSHARP if f["op"] == op and all(f.get(k) == v for k, v in match.items()))


def test_rossharp_recorded_frames(bridge):
    async def main():
        unity, probe = await open_raw(bridge), await open_raw(bridge)
        # probe: a second client that watches what Unity publishes and feeds what Unity subscribes to.
        await probe.send({"op": "subscribe", "id": "probe:hand", "topic": "/unity/hand",
                          "type": "geometry_msgs/PoseStamped"})
        await probe.send({"op": "advertise", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
        await probe.send({"op": "subscribe", "topic": "/peer/call_result", "type": "std_msgs/String"})
        await probe.send({"op": "advertise", "topic": "/peer/call", "type": "std_msgs/String"})

        for f in (frame_of("advertise", type="geometry_msgs/msg/PoseStamped"), frame_of("advertise")):
            await rs_send(unity, f)  # both name forms; the same type, so no conflict
        pub = json.loads(json.dumps(frame_of("publish")))
        pub["msg"]["header"]["frame_id"] = "Unity/" + "x" * 2500  # > 1024 bytes: several continuation frames
        got = None
        for _ in range(50):  # until the ROS connection between publisher and subscriber is up
            await rs_send(unity, pub)
            try:
                got, _ = await probe.recv_until(lambda f: f["op"] == "publish", 0.2)
                break
            except AssertionError:
                pass
        assert got and got["topic"] == "/unity/hand" and got["msg"]["header"]["frame_id"].startswith("Unity/xxx")
        assert got["msg"]["pose"]["position"] == {"x": 0.1, "y": 0.0, "z": 1.2}
        assert got["msg"]["header"]["stamp"] == {"secs": 1700000000, "nsecs": 500000000}

        # subscribe as ROS# does: throttle 20 ms, queue_length 1, fragment_size 2147483647, "none".
        sub = frame_of("subscribe")
        await rs_send(unity, sub)
        state = {"header": {"frame_id": "world"}, "state": "FOLLOW", "drones": [{"name": "cf1", "id": 1}]}
        msg = None
        for _ in range(50):
            await probe.send({"op": "publish", "topic": "/dandelion/state", "msg": state})
            try:
                msg, _ = await unity.recv_until(lambda f: f["op"] == "publish", 0.2)
                break
            except AssertionError:
                pass
        assert msg and msg["topic"] == sub["topic"] and msg["msg"]["state"] == "FOLLOW"
        assert msg["msg"]["drones"][0]["name"] == "cf1" and msg["msg"]["header"]["stamp"]["secs"] > 0  # "now"
        await rs_send(unity, frame_of("unsubscribe"))

        # call_service with id as ROS# names it: the id comes back exactly.
        await probe.send({"op": "call_service", "service": "/rosapi/set_param", "id": "p",
                          "args": {"name": "/robot_description", "value": json.dumps("<robot/>")}})
        await probe.recv_until(lambda f: f.get("id") == "p")
        await rs_send(unity, frame_of("call_service"))
        resp, _ = await unity.recv_until(lambda f: f["op"] == "service_response")
        assert resp["id"] == "/rosapi/get_param:0" and resp["service"] == "/rosapi/get_param"
        assert resp["result"] is True and json.loads(resp["values"]["value"]) == "<robot/>"

        # advertise_service with "id": null; a ROS node calls it; Unity answers with its recorded frame.
        await rs_send(unity, frame_of("advertise_service"))
        master = rosgraph.Master("/bridge_test")
        for _ in range(100):
            if any(s == "/unity/reset_scene" for s, _ in master.getSystemState()[2]):
                break
            await asyncio.sleep(0.05)
        out = None
        for _ in range(50):  # until the peer's subscriber to /peer/call is connected
            await probe.send({"op": "publish", "topic": "/peer/call", "msg": {"data": "/unity/reset_scene"}})
            try:
                req, _ = await unity.recv_until(lambda f: f["op"] == "call_service", 0.3)
                break
            except AssertionError:
                continue
        assert req["service"] == "/unity/reset_scene" and req["id"].startswith("service_request:/unity/reset_scene:")
        await rs_send(unity, dict(frame_of("service_response"), id=req["id"]))  # ROS# echoes the id it got
        res, _ = await probe.recv_until(lambda f: f["op"] == "publish" and f["topic"] == "/peer/call_result"
                                        and json.loads(f["msg"]["data"])["ok"], 5)
        out = json.loads(res["msg"]["data"])
        assert out and out["ok"] and out["success"] is True and out["message"] == "done"
        await rs_send(unity, frame_of("unadvertise_service"))
        await rs_send(unity, frame_of("unadvertise"))
        # ROS# ignores status frames, but none of its frames may have been rejected.
        await unity.send({"op": "call_service", "service": "/rosapi/get_time", "id": "end"})
        _, before = await unity.recv_until(lambda f: f.get("id") == "end")
        assert [f for f in before if f["op"] == "status"] == []
        await unity.ws.close()
        await probe.ws.close()
    run(main())
    master = rosgraph.Master("/bridge_test")
    deadline = time.monotonic() + 5
    while any(s == "/unity/reset_scene" for s, _ in master.getSystemState()[2]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(s == "/unity/reset_scene" for s, _ in master.getSystemState()[2])


def test_other_clients_recorded_frames_are_accepted(bridge):
    async def main():
        for client in ("roslibjs 2.1.0", "roslibpy 2.1.0"):
            raw = await open_raw(bridge)
            for row in ROWS:
                if row["client"] == client and row["frame"]["op"] != "service_response":
                    await raw.send(row["frame"])
            if client.startswith("roslibjs"):  # calls run concurrently: wait for this one before the marker
                await raw.recv_until(lambda f: f.get("id") == "call_service:rosapi/topics:3f2d")
            await raw.send({"op": "call_service", "service": "/rosapi/get_time", "id": "end"})
            end, before = await raw.recv_until(lambda f: f.get("id") == "end")
            before += raw.seen
            errors = [f for f in before if f["op"] == "status" and f["level"] == "error"]
            assert not errors, (client, errors)
            rel = [f for f in before if f.get("service") == "rosapi/topics"]  # relative name, echoed as sent
            if client.startswith("roslibjs"):
                assert rel and rel[0]["result"] and "/rosout" in rel[0]["values"]["topics"]
            await raw.ws.close()
    run(main())


BAD = [
    ("{not json", "invalid JSON"),
    (json.dumps({"id": "m1"}), "no 'op' field"),
    (json.dumps({"op": "launch_missiles", "id": "u1"}), "unknown op 'launch_missiles'"),
    (json.dumps({"op": "subscribe", "id": "w1", "topic": ["x"], "type": "std_msgs/String"}), "field 'topic'"),
    (json.dumps({"op": "subscribe", "id": "w2", "topic": "/x", "type": "nope_msgs/Nope"}), "unknown message type"),
    (json.dumps({"op": "subscribe", "id": "w3", "topic": "/no/such/topic"}), "cannot infer the type"),
    (json.dumps({"op": "publish", "id": "w4", "topic": "/peer/echo_in", "msg": {"data": 3}}),
     "data: expected a string, got an integer"),
    (json.dumps({"op": "publish", "id": "w5", "topic": "/peer/echo_in", "msg": {"text": "x"}}),
     "text: unknown field of std_msgs/String"),
    (json.dumps({"op": "call_service", "id": "w6", "service": "/peer/set_bool", "args": {"data": "yes"}}),
     "data: expected a boolean"),
]


def test_bad_input_gets_status_frames_and_hurts_nobody(bridge):
    async def main():
        bystander = await open_raw(bridge)
        await bystander.send({"op": "subscribe", "topic": "/peer/echo_out", "type": "std_msgs/String"})
        bad = await open_raw(bridge)
        await bad.send({"op": "advertise", "topic": "/peer/echo_in", "type": "std_msgs/String"})
        for text, expect in BAD:
            await bad.send(text)
            f, _ = await bad.recv_until(lambda f: f["op"] in ("status", "service_response"))
            body = f["msg"] if f["op"] == "status" else f["values"]
            assert expect in body, (text, f)
            fid = json.loads(text).get("id") if text.startswith("{\"") else None
            assert f.get("id") == fid
        for _ in range(100):  # the ROS connections (bridge -> peer -> bridge) are up before the flood
            await bad.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": "warm-up"}})
            try:
                await bystander.recv_until(lambda f: f["op"] == "publish", 0.2)
                break
            except AssertionError:
                pass
        # A flood: 3000 frames as fast as possible, half of them broken; the bystander is still served.
        await bad.send({"op": "set_level", "level": "none"})
        for i in range(3000):
            await bad.ws.send(json.dumps({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"f{i}"}})
                              if i % 2 else "{garbage")
        await bad.send({"op": "advertise", "topic": "/peer/echo_in", "type": "std_msgs/String"})
        got, _ = await bystander.recv_until(lambda f: f["op"] == "publish" and f["msg"]["data"] == "echo:f2999", 30)
        assert got
        # An oversized frame: a clean close (1009) for that client only.
        await bad.ws.send("x" * 2_000_001)  # the module's bridge allows 2 MB
        with pytest.raises(ConnectionClosed) as e:
            for _ in range(100):
                await bad.recv(5)
        assert e.value.rcvd.code == 1009
        # A client that leaves in the middle of a call.
        quitter = await open_raw(bridge)
        await quitter.send({"op": "call_service", "service": "/peer/slow", "id": "slow"})
        await quitter.ws.close()
        await bystander.send({"op": "call_service", "service": "/peer/set_bool", "args": {"data": False},
                              "id": "after"})
        r, _ = await bystander.recv_until(lambda f: f.get("id") == "after", 10)
        assert r["result"] is True and r["values"]["message"] == "peer got False", r
        await bystander.ws.close()
    run(main())


def test_pending_ros_call_fails_at_once_when_the_client_leaves(bridge):
    async def main():
        probe, svc = await open_raw(bridge), await open_raw(bridge)
        await probe.send({"op": "subscribe", "topic": "/peer/call_result", "type": "std_msgs/String"})
        await probe.send({"op": "advertise", "topic": "/peer/call", "type": "std_msgs/String"})
        await svc.send({"op": "advertise_service", "service": "/mid/call", "type": "std_srvs/Trigger"})
        for _ in range(50):
            await probe.send({"op": "publish", "topic": "/peer/call", "msg": {"data": "/mid/call"}})
            try:
                await svc.recv_until(lambda f: f["op"] == "call_service", 0.3)
                break
            except AssertionError:
                pass
        await svc.ws.close()  # never answers
        res, _ = await probe.recv_until(lambda f: f["op"] == "publish", 10)
        out = json.loads(res["msg"]["data"])
        assert out["ok"] is False and "disconnected" in out["error"], out
        # generous bound, ordering not speed: well below the 3 s client_service_timeout_s of this bridge
        assert out["elapsed_s"] < 2.5
        await probe.ws.close()
    run(main())


def test_max_clients(bridge):
    async def main():
        clients = []
        try:
            with pytest.raises(InvalidStatus) as e:
                for _ in range(25):
                    clients.append(await open_raw(bridge))
            assert e.value.response.status_code == 503 and len(clients) <= 20
            await clients[0].ws.close()
            await asyncio.sleep(0.5)
            clients[0] = await open_raw(bridge)  # a freed slot is usable again
        finally:
            for c in clients:
                await c.ws.close()
    run(main())


def test_token_and_bind_address(roscore):
    b = start_bridge("--token", "s3cret", "--address", "127.0.0.2", "--client-count-topic", "",
                     "--name", "unity_bridge_token")  # the module's bridge keeps its name and runs on
    try:
        assert b.url.startswith("ws://127.0.0.2:")

        async def main():
            with pytest.raises(OSError):  # bound to 127.0.0.2 only, as asked (rosbridge binds everywhere)
                await connect(f"ws://127.0.0.1:{b.port}", open_timeout=3)
            raw = Raw(await connect(f"ws://127.0.0.2:{b.port}"))
            await raw.send({"op": "subscribe", "topic": "/rosout", "type": "rosgraph_msgs/Log", "id": "s"})
            f = await raw.recv()
            assert f["op"] == "status" and "not authenticated" in f["msg"] and f["id"] == "s"
            with pytest.raises(ConnectionClosed):
                await raw.recv()
            assert raw.ws.close_code == 1008
            raw = Raw(await connect(f"ws://127.0.0.2:{b.port}"))
            await raw.send({"op": "auth", "token": "s3cret"})
            await raw.send({"op": "call_service", "service": "/rosapi/get_time", "id": "t"})
            r, _ = await raw.recv_until(lambda f: f.get("id") == "t")
            assert r["result"] is True
            await raw.ws.close()
            raw = Raw(await connect(f"ws://127.0.0.2:{b.port}/?token=s3cret"))  # for ROS#: token in the URL
            await raw.send({"op": "call_service", "service": "/rosapi/get_time", "id": "t"})
            r, _ = await raw.recv_until(lambda f: f.get("id") == "t")
            assert r["result"] is True
            await raw.ws.close()
        run(main())
    finally:
        b.stop()


def test_call_timeout_as_roslibjs_sends_it(bridge):
    async def main():
        raw = await open_raw(bridge)
        await raw.send({"op": "call_service", "service": "/peer/slow", "id": "t", "args": {}, "timeout": 0.5})
        r, _ = await raw.recv_until(lambda f: f.get("id") == "t" and f["op"] == "service_response", 10)
        assert r["result"] is False and "did not answer within 0.5 s" in r["values"]
        await raw.ws.close()
    run(main())


def test_a_slow_client_does_not_slow_a_fast_one(bridge):
    """Over real sockets: a client that stops reading (tiny receive buffer) while 300 x 100 KB messages go
    out; the fast client gets every one, the slow one afterwards gets a bounded, newest-last subset."""
    import socket

    async def main():
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(("127.0.0.1", bridge.port))
        slow = Raw(await connect(f"ws://127.0.0.1:{bridge.port}", sock=s, max_size=None, compression=None))
        fast, pub = await open_raw(bridge), await open_raw(bridge)
        # The fast client's lane holds all 300 (so a scheduling hiccup on this shared machine cannot drop
        # any); the slow one's holds 10.
        for c, qlen in ((slow, 10), (fast, 300)):
            await c.send({"op": "subscribe", "topic": "/peer/echo_out", "type": "std_msgs/String",
                          "queue_length": qlen})
        await pub.send({"op": "advertise", "topic": "/peer/echo_in", "type": "std_msgs/String"})
        for _ in range(100):  # ROS connections up
            await pub.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": "warm-up"}})
            try:
                await fast.recv_until(lambda f: f["op"] == "publish", 0.2)
                break
            except AssertionError:
                pass
        pad = "p" * 100_000
        got = []

        async def read_fast():
            while len(got) < 300:
                f = await fast.recv(30)
                if f["op"] == "publish" and f["msg"]["data"].startswith("echo:n"):
                    got.append(int(f["msg"]["data"][6:].split(":")[0]))
        reader = asyncio.create_task(read_fast())
        for i in range(300):
            await pub.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"n{i}:{pad}"}})
            await asyncio.sleep(0.002)  # a 500 Hz stream of 100 KB messages (~50 MB/s), not a burst
        await asyncio.wait_for(reader, 60)
        assert got == list(range(300))  # the fast client lost nothing while the slow one sat on its socket
        slow_got = []
        while True:
            try:
                f = await slow.recv(2.0)
            except (asyncio.TimeoutError, TimeoutError):
                break
            if f["op"] == "publish" and f["msg"]["data"].startswith("echo:n"):
                slow_got.append(int(f["msg"]["data"][6:].split(":")[0]))
        assert slow_got and slow_got[-1] == 299, slow_got[-5:]  # newest wins
        assert len(slow_got) < 300 and slow_got == sorted(slow_got)  # dropped, bounded, never reordered
        for c in (slow, fast, pub):
            await c.ws.close()
    run(main())


def test_cpu_affinity(bridge, roscore):
    # The module's bridge runs with the default (auto): every thread, rospy's and the event loop's, on one
    # CPU, the last this process may use; with off (or '') the scheduler may move it anywhere; a CPU the machine
    # lacks is a warning, not a failure.
    allowed = os.sched_getaffinity(0)
    want = {max(allowed)}
    threads = thread_cpus(bridge.proc.pid)
    assert len(threads) >= 5, threads  # rospy's xmlrpc, registration, receive threads and the loop
    assert all(c == want for c in threads.values()), threads
    if len(allowed) > 1:
        assert "pinned to CPU %d of" % max(allowed) in bridge.output()
    last = max(allowed)
    for opt, cpus, log_text in (("off", allowed, None), ("", allowed, None),
                                ("9999", allowed, "cpu_affinity 9999: none of these CPUs is available here"),
                                (f"{last},9999", want, f"cpu_affinity {last},9999: CPUs 9999 are not available here")):
        b = start_bridge("--cpu-affinity", opt, "--client-count-topic", "", "--name", "unity_bridge_cpus")
        try:
            assert all(c == cpus for c in thread_cpus(b.proc.pid).values()), opt
            if log_text:
                assert log_text in b.output(), b.output()
        finally:
            b.stop()


def test_nan_in_swarm_state_per_client_choice(bridge):
    """A NaN forced into SwarmState fields (a client publishes null, the bridge's inbound form of NaN):
    a ROS# ROS 2 client that asked ?nonfinite=finite gets finite numbers and {sec, nanosec} stamps, the
    default client gets rosbridge's null, a ?nonfinite=literal client NaN tokens."""
    async def main():
        probe = await open_raw(bridge)
        fin, default, lit = (await open_raw(bridge, "/?nonfinite=finite"), await open_raw(bridge),
                             await open_raw(bridge, "/?nonfinite=literal"))
        await rs_send(fin, {"op": "subscribe", "id": None, "topic": "/dandelion/state",
                            "type": "dandelion/msg/SwarmState", "throttle_rate": 0, "queue_length": 1,
                            "fragment_size": 2147483647, "compression": "none"})
        for c in (default, lit):
            await c.send({"op": "subscribe", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
        await probe.send({"op": "advertise", "topic": "/dandelion/state", "type": "dandelion/SwarmState"})
        msg = {"header": {"stamp": {"secs": 1700000000, "nsecs": 5}, "frame_id": "world"}, "state": "FOLLOW",
               "min_hand_separation_m": None, "drones": [{"name": "cf1", "position": {"x": None, "y": 1.5}}]}
        got = {}
        for _ in range(50):  # until the ROS connection through the bridge is up
            await probe.send({"op": "publish", "topic": "/dandelion/state", "msg": msg})
            try:
                for name, c in (("fin", fin), ("default", default), ("lit", lit)):
                    if name not in got:
                        got[name] = (await c.recv_until(lambda f: f["op"] == "publish", 0.2))[0]["msg"]
                break
            except AssertionError:
                continue
        assert set(got) == {"fin", "default", "lit"}, got
        f, d, lt = got["fin"], got["default"], got["lit"]
        assert f["header"]["stamp"] == {"sec": 1700000000, "nanosec": 5}
        assert f["min_hand_separation_m"] == 0.0 and f["drones"][0]["position"] == {"x": 0.0, "y": 1.5, "z": 0.0}
        assert d["header"]["stamp"] == {"secs": 1700000000, "nsecs": 5}
        assert d["min_hand_separation_m"] is None and d["drones"][0]["position"]["x"] is None
        assert math.isnan(lt["min_hand_separation_m"]) and math.isnan(lt["drones"][0]["position"]["x"])
    run(main())
    assert "min_hand_separation_m is NaN/Inf" in bridge.output()
