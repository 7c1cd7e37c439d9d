"""The websocket transport's prompt ACKs, direct writes and direct reads, and the bridge's options (no ROS
needed)."""
import asyncio
import json
import socket
import time

import pytest
from websockets.asyncio.client import connect
from websockets.asyncio.server import serve
from websockets.exceptions import ConnectionClosed

from unity_bridge.config import BridgeConfig, cpus_from_text
from unity_bridge.node import build_config, flag, parse_args
from unity_bridge.protocol.outbox import Outbox
from unity_bridge.transport import BridgeConnection


async def _quickack_after_each_read(create_connection, n=20):
    """Round trips through a server that reports, for every message it reads, whether its socket is in
    quick-ACK mode (TCP_QUICKACK reads 1) or delayed-ACK "pingpong" mode (0)."""
    async def handler(ws):
        sock = ws.transport.get_extra_info("socket")
        async for _ in ws:
            await ws.send(json.dumps(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK)))
    async with serve(handler, "127.0.0.1", 0, create_connection=create_connection) as srv:
        port = next(iter(srv.sockets)).getsockname()[1]
        async with connect(f"ws://127.0.0.1:{port}") as c:
            out = []
            for _ in range(n):
                await c.send("x")
                out.append(json.loads(await c.recv()))
            return out


@pytest.mark.skipif(not hasattr(socket, "TCP_QUICKACK"), reason="TCP_QUICKACK is Linux-only")
def test_every_read_is_acknowledged_at_once():
    # Without it the kernel sees a request/response socket and delays its ACKs (pingpong mode): a client
    # with Nagle on then holds its next small frame until that ACK (up to 40 ms). With it, the socket is out
    # of pingpong mode after every read the server makes.
    plain = asyncio.run(_quickack_after_each_read(None))
    prompt = asyncio.run(_quickack_after_each_read(BridgeConnection))
    assert prompt == [1] * len(prompt)
    assert 0 in plain, "this kernel never delays ACKs here: the contrast the option exists for is gone"


@pytest.mark.parametrize("key", ["tcp_quickack", "direct_write", "direct_read", "web"])
def test_boolean_options_from_cli_params_and_validation(key):
    opt = "--" + key.replace("_", "-")
    assert getattr(build_config(parse_args([]), lambda name, d: d), key) is True
    assert getattr(build_config(parse_args([opt, "false"]), lambda name, d: d), key) is False
    params = {"~" + key: "off"}
    assert getattr(build_config(parse_args([]), lambda name, d: params.get(name, d)), key) is False
    params = {"~" + key: False}
    assert getattr(build_config(parse_args([]), lambda name, d: params.get(name, d)), key) is False
    for text, want in (("yes", True), ("1", True), ("No", False), ("0", False)):
        assert flag(text) is want
    with pytest.raises(SystemExit):
        parse_args([opt, "maybe"])
    params = {"~" + key: "maybe"}
    with pytest.raises(ValueError, match=f"{key}.*'maybe'"):
        build_config(parse_args([]), lambda name, d: params.get(name, d)).validate("unity_bridge")


def test_cpu_affinity_option():
    assert build_config(parse_args([]), lambda name, d: d).cpu_affinity == "auto"
    assert build_config(parse_args(["--cpu-affinity", "3"]), lambda name, d: d).cpu_affinity == "3"
    params = {"~cpu_affinity": 2}  # a launch file's <param value="2"/> arrives as an int
    assert build_config(parse_args([]), lambda name, d: params.get(name, d)).cpu_affinity == "2"
    for text, want in (("auto", "auto"), ("AUTO", "auto"), ("", None), ("off", None), ("none", None),
                       ("3", {3}), ("2,3", {2, 3}), (" 1, 4 ", {1, 4}), ("0-3", {0, 1, 2, 3}), ("0-1,5", {0, 1, 5})):
        assert cpus_from_text(text) == want, text
    for bad in ("x", "3-", "-1", "1.5", ",", 3):
        with pytest.raises(ValueError):
            cpus_from_text(bad)
    with pytest.raises(ValueError, match="cpu_affinity.*'two'"):
        BridgeConfig(cpu_affinity="two").validate("/bridge_under_test")


# ---------------------------------------------------------------------------- direct writes: the outbox side
class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _outbox(accept=True):
    sent, wakes = [], []

    def send_now(text):
        if accept:
            sent.append(text)
        return accept
    clock = Clock()
    ob = Outbox(clock, lambda: wakes.append(1), send_now=send_now)
    return ob, sent, wakes, clock


def _drain(ob):
    out = []
    while True:
        frames, _ = ob.pop()
        if not frames:
            return out
        out += frames


def test_an_idle_outbox_offers_the_frame_to_the_fast_path_first():
    ob, sent, wakes, _ = _outbox()
    ob.configure_lane("a", 10, 0.0)
    assert ob.push("a", "m1") is True
    ob.push_control("status1")
    assert sent == ["m1", "status1"] and wakes == [] and _drain(ob) == []
    assert ob.sent == 2


def test_frames_queue_behind_what_is_queued_and_keep_their_order():
    ob, sent, wakes, _ = _outbox()
    ob.configure_lane("a", 10, 0.0)
    ob.push("a", ["frag1", "frag2"])   # fragment lists always queue
    ob.push("a", "m2")                 # not idle any more: queued behind the fragments
    ob.push_control("status")
    assert sent == [] and wakes == [1]
    assert _drain(ob) == ["status", "frag1", "frag2", "m2"]
    ob.push("a", "m3")                 # idle again (the writer found nothing): fast path
    assert sent == ["m3"]


def test_a_refused_fast_path_queues_and_wakes_the_writer():
    ob, sent, wakes, _ = _outbox(accept=False)
    ob.configure_lane("a", 10, 0.0)
    ob.push("a", "m1")
    assert wakes == [1] and _drain(ob) == ["m1"] and ob.sent == 1


def test_the_fast_path_respects_throttle_rate_and_close():
    ob, sent, wakes, clock = _outbox()
    ob.configure_lane("t", 1, 0.5)    # throttle_rate 500 ms, queue_length 1
    ob.push("t", "m1")                # due: goes out at once
    clock.t += 0.1
    ob.push("t", "m2")                # 0.1 s later: held back by the throttle, queued
    ob.push("t", "m3")                # newest wins
    assert sent == ["m1"] and ob.dropped == 1
    assert ob.pop() == ([], pytest.approx(0.4))
    clock.t += 0.4
    assert _drain(ob) == ["m3"]
    ob.close(1000, "bye")
    ob.push_control("late status")    # a close is pending: the writer sends it in order, then closes
    assert sent == ["m1"] and _drain(ob) == ["late status"]


# ---------------------------------------------------------------------------- direct writes: real sockets
async def _direct_write_server(handler_extra, client_rcvbuf=None, frames=None):
    """A server on BridgeConnection whose handler hands its connection to ``handler_extra`` (run in a
    thread, as rospy's would); the client reads ``frames`` messages and returns them."""
    done = asyncio.Event()

    async def handler(ws):
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, handler_extra, ws, loop)
        await done.wait()
    async with serve(handler, "127.0.0.1", 0, create_connection=BridgeConnection, compression=None,
                     max_size=None) as srv:
        port = next(iter(srv.sockets)).getsockname()[1]
        sock = None
        if client_rcvbuf:
            sock = socket.socket()
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, client_rcvbuf)
            sock.connect(("127.0.0.1", port))
        async with connect(f"ws://127.0.0.1:{port}", sock=sock, max_size=None, compression=None) as c:
            if client_rcvbuf:
                await asyncio.sleep(0.5)  # let the server fill the small buffer before reading
            got = [await asyncio.wait_for(c.recv(), 20) for _ in range(frames)]
            done.set()
            return got


def test_direct_writes_from_another_thread_interleave_whole_frames_with_the_loops():
    # rospy's thread writes frames directly while the event loop sends its own (status frames, pings):
    # every frame arrives whole, and each producer's frames in order.
    n = 300

    def producer(ws, loop):
        ok = 0

        def loop_side(i):
            asyncio.ensure_future(ws.send(json.dumps({"from": "loop", "i": i})))
        for i in range(n):
            ok += ws.try_send_now(json.dumps({"from": "thread", "i": i, "pad": "x" * (i % 50)}))
            loop.call_soon_threadsafe(loop_side, i)
        assert ok == n  # an idle local socket takes every frame at once
    got = [json.loads(f) for f in asyncio.run(_direct_write_server(producer, frames=2 * n))]
    for who in ("thread", "loop"):
        assert [m["i"] for m in got if m["from"] == who] == list(range(n))


def test_a_partial_direct_write_finishes_in_order_before_anything_else():
    # A client with a small receive buffer: the first 2 MB frame fits the socket only in part; the rest goes
    # to the transport, and the next frame must queue (False) rather than jump in between.
    big = "A" * 2_000_000
    results = []

    def producer(ws, loop):
        ws.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        results.append(ws.try_send_now(json.dumps({"i": 0, "data": big})))
        results.append(ws.try_send_now(json.dumps({"i": 1})))
        asyncio.run_coroutine_threadsafe(ws.send(json.dumps({"i": 2})), loop).result(20)
    got = [json.loads(f) for f in asyncio.run(_direct_write_server(producer, client_rcvbuf=4096, frames=2))]
    assert results == [True, False]
    assert [m["i"] for m in got] == [0, 2] and got[0]["data"] == big


def test_no_direct_write_once_the_connection_is_closed():
    held = {}

    async def main():
        async def handler(ws):
            held["ws"] = ws
            await ws.wait_closed()
        async with serve(handler, "127.0.0.1", 0, create_connection=BridgeConnection) as srv:
            port = next(iter(srv.sockets)).getsockname()[1]
            async with connect(f"ws://127.0.0.1:{port}") as c:
                await c.send("hello")
                while "ws" not in held:
                    await asyncio.sleep(0.01)
            for _ in range(200):
                if held["ws"]._direct_sock is None:
                    break
                await asyncio.sleep(0.01)
    asyncio.run(main())
    ws = held["ws"]
    assert ws._direct_sock is None  # closed under the lock in connection_lost, before asyncio's own
    assert ws.try_send_now("too late") is False


@pytest.mark.parametrize("key,value", [
    ("address", "not-an-ip"), ("port", 70000), ("max_clients", 0), ("max_frame_bytes", -1),
    ("client_service_timeout_s", 0), ("ping_interval_s", -1), ("tcp_quickack", "yes"), ("direct_write", 1), ("direct_read", "on"),
    ("token", 5), ("replay_window_s", -0.5), ("replay_window_s", "1 s"),
    ("topics_glob", [1, 2]), ("max_inbound_rate_hz", -1), ("max_inbound_rate_hz", float("nan")),
    ("max_inbound_rate_hz", "fast"), ("inbound_burst", 0),
])
def test_bad_options_are_named(key, value):
    with pytest.raises(ValueError, match=f"/bridge_under_test: {key}:"):
        BridgeConfig(**{key: value}).validate("/bridge_under_test")


# ---------------------------------------------------------------------------- direct reads
def _raw_client_burst(port, frames_after_handshake):
    """A sans-I/O websockets client over a plain socket: the handshake, then all frames in one sendall (so
    the server reads many messages at once); returns after the server closed."""
    from websockets.client import ClientProtocol
    from websockets.uri import parse_uri
    proto = ClientProtocol(parse_uri(f"ws://127.0.0.1:{port}/"))
    sock = socket.create_connection(("127.0.0.1", port))
    sock.settimeout(10)
    proto.send_request(proto.connect())
    sock.sendall(b"".join(proto.data_to_send()))
    while proto.handshake_exc is None and not proto.events_received() and proto.state.name == "CONNECTING":
        proto.receive_data(sock.recv(65536))
    assert proto.state.name == "OPEN"
    for kind, data, fin in frames_after_handshake:
        {"text": proto.send_text, "binary": proto.send_binary, "cont": proto.send_continuation}[kind](
            data.encode(), fin=fin)
    sock.sendall(b"".join(proto.data_to_send()))
    return sock


# One TCP write with 20 whole messages, one message in 3 continuation frames, and 5 more; what arrives.
BURST = ([("text", f"m{i}", True) for i in range(20)] +
         [("text", "f-a", False), ("cont", "f-b", False), ("cont", "f-c", True)] +
         [("text", f"t{i}", True) for i in range(5)])
BURST_MESSAGES = [f"m{i}" for i in range(20)] + ["f-af-bf-c"] + [f"t{i}" for i in range(5)]


async def _serve_burst(connection_class, handler, done):
    """Serve ``handler`` with ``connection_class``, send BURST from a raw client, wait for ``done``."""
    async with serve(handler, "127.0.0.1", 0, create_connection=connection_class) as srv:
        port = next(iter(srv.sockets)).getsockname()[1]
        sock = await asyncio.get_running_loop().run_in_executor(None, _raw_client_burst, port, BURST)
        await asyncio.wait_for(done.wait(), 10)
        sock.close()


def test_direct_reads_keep_the_order_with_fragments_bursts_and_backpressure():
    # The server takes up to 16 messages at once from data_received, the rest (and the fragmented one)
    # through websockets' assembler and the handler task, and never lets a later message overtake an earlier
    # one.
    expected = BURST_MESSAGES
    for ready_after in (None, 5):  # always ready; or backpressure after 5 messages
        got = []
        takes = [0]

        def ready():
            takes[0] += 1
            return ready_after is None or takes[0] <= ready_after

        async def main():
            done = asyncio.Event()

            def take(m):
                got.append(("direct", m))
                if len(got) >= len(expected):
                    done.set()

            async def handler(ws):
                ws.read_directly(take, ready)
                async for m in ws:
                    ws.taken()
                    got.append(("task", m))
                    if len(got) >= len(expected):
                        done.set()
            await _serve_burst(BridgeConnection, handler, done)
        asyncio.run(main())
        assert [m for _, m in got] == expected
        paths = [p for p, _ in got]
        assert paths.index("task") <= 16  # one read: at most 16 taken directly, then the handler's turn
        assert paths[20] == "task"  # the fragmented message goes through the assembler
        assert "direct" in paths and "task" in paths
        if ready_after is not None:
            assert paths.count("direct") <= 5


@pytest.mark.parametrize("dropped", [False, True])
def test_the_inbound_rate_paces_messages_in_order_and_loses_none(dropped):
    # The same burst against a connection held to 200 messages/s after 5 back to back: every message arrives,
    # in order (whole, fragmented, direct or through the task), none sooner than the rate allows (a floor a
    # busy host can only lengthen); and with the connection dropped (as the stall or ping watchdog does) while
    # messages wait for the rate, what was read is still handed on.
    expected = BURST_MESSAGES
    conn = type("Paced", (BridgeConnection,), {"inbound_rate_hz": 200.0, "inbound_burst": 5})
    got, times, held = [], [], {}

    async def main():
        done = asyncio.Event()

        def note(path, m):
            got.append((path, m))
            times.append(time.monotonic())
            if dropped and len(got) == 5:
                def drop():  # after this read: the rest of the burst waits for the rate now
                    held["waiting_at_drop"] = len(held["ws"]._paced)
                    held["ws"].transport.abort()
                asyncio.get_running_loop().call_soon(drop)
            if len(got) >= len(expected):
                done.set()

        async def handler(ws):
            held["ws"] = ws
            ws.read_directly(lambda m: note("direct", m), lambda: True)
            try:
                async for m in ws:
                    ws.taken()
                    note("task", m)
            except ConnectionClosed:
                pass
        await _serve_burst(conn, handler, done)
    asyncio.run(main())
    assert [m for _, m in got] == expected
    ws = held["ws"]
    assert ws.rate.messages == len(expected) and ws.rate_holds >= 1
    if dropped:
        assert held["waiting_at_drop"] > 0
    else:
        assert times[-1] - times[0] >= (len(expected) - 2 * 5) / 200.0 * 0.95, times[-1] - times[0]


def test_direct_reads_off_every_message_goes_through_the_task():
    conn = type("NoDirect", (BridgeConnection,), {"direct_read": False})
    got = []

    async def main():
        done = asyncio.Event()

        async def handler(ws):
            ws.read_directly(lambda m: got.append(("direct", m)), lambda: True)
            async for m in ws:
                ws.taken()
                got.append(("task", m))
                if len(got) == 10:
                    done.set()
        async with serve(handler, "127.0.0.1", 0, create_connection=conn) as srv:
            port = next(iter(srv.sockets)).getsockname()[1]
            async with connect(f"ws://127.0.0.1:{port}") as c:
                for i in range(10):
                    await c.send(f"x{i}")
                await asyncio.wait_for(done.wait(), 10)
    asyncio.run(main())
    assert got == [("task", f"x{i}") for i in range(10)]
