"""Hostile or broken clients over real sockets, each its own process
(dandelion.testing.hostile_client): one that vanishes without a close (SIGSTOPped: its kernel still holds the TCP connection, nothing answers)
and one that stops reading while it is sent a stream (its TCP window fills). Both must be dropped within
a stated bound and everything they registered with the ROS master removed, while another client is served
all along. Bounds here are liveness limits (generous), not timings: the measured times are in
bench/bench_bridge_hostile.py."""
import asyncio
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
import rosgraph

from bridge_support import Raw, run, start_bridge
from websockets.asyncio.client import connect

# This bridge's ping_interval_s (and so its ping timeout) and stalled_client_timeout_s. The ping period is
# the longer one so that the stalled client is dropped by the stall watchdog: websockets' keep-alive ping
# waits behind a full send buffer and would never fire for it (without the watchdog that client stays
# connected for good: seen with pings every 4 s, still registered after 60 s).
PING_S = 3.0
STALL_S = 1.0


@pytest.fixture(scope="module")
def hbridge(roscore, peer):
    # No inbound rate bound here: a flood the bridge does not slow is the harder case for the bystander (the
    # bound has its own test below).
    b = start_bridge("--ping-interval-s", str(PING_S), "--stalled-client-timeout-s", str(STALL_S),
                     "--max-inbound-rate-hz", "0", "--name", "unity_bridge_hostile")
    try:
        yield b
    finally:
        b.stop()


def registered(tag):
    """What the master holds for a hostile client's registrations: {'pub', 'sub', 'srv'} present."""
    pubs, subs, srvs = rosgraph.Master("/test_hostile").getSystemState()
    got = set()
    if any(t == f"/hostile/{tag}/out" and "/unity_bridge_hostile" in n for t, n in pubs):
        got.add("pub")
    if any(t == f"/hostile/{tag}/in" and "/unity_bridge_hostile" in n for t, n in subs):
        got.add("sub")
    if any(s == f"/hostile/{tag}/srv" for s, _ in srvs):
        got.add("srv")
    return got


def wait_until(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        time.sleep(0.05)
    return time.monotonic()


class Client:
    def __init__(self, port, mode, tag, *subscribe):
        args = [sys.executable, "-m", "dandelion.testing.hostile_client", str(port), "--mode", mode, "--tag", tag,
                "--subscribe", f"/hostile/{tag}/in:std_msgs/String"]
        for s in subscribe:
            args += ["--subscribe", s]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        assert line.startswith("ready"), line

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)
        self.proc.stdout.close()


async def echo_is_up(pub, sub):
    """Publish warm-up messages on /peer/echo_in until ``sub`` gets the peer's echo (ROS connections up)."""
    for _ in range(100):
        await pub.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": "warm-up"}})
        try:
            await sub.recv_until(lambda f: f["op"] == "publish", 0.2)
            return
        except AssertionError:
            pass


async def echo_pair(port):
    """A client subscribed to the peer's echo and one advertising its input, the echo already working."""
    sub = Raw(await connect(f"ws://127.0.0.1:{port}"))
    pub = Raw(await connect(f"ws://127.0.0.1:{port}"))
    await sub.send({"op": "subscribe", "topic": "/peer/echo_out", "type": "std_msgs/String", "queue_length": 100000})
    await pub.send({"op": "advertise", "topic": "/peer/echo_in", "type": "std_msgs/String"})
    await echo_is_up(pub, sub)
    return sub, pub


def left_lines(bridge):
    return re.findall(r"client \d+ \(\S+\) left .*", bridge.output())


def test_a_client_that_vanishes_is_pinged_out_and_unregistered(hbridge):
    c = Client(hbridge.port, "live", "gone")
    try:
        wait_until(lambda: registered("gone") == {"pub", "sub", "srv"}, 30, "the client's registrations")
        n_left = len(left_lines(hbridge))
        c.proc.send_signal(signal.SIGSTOP)     # no FIN, no RST: the connection just goes quiet
        # Bound: ping_interval_s to the next ping + ping_interval_s without a pong + the 2 s close timeout.
        wait_until(lambda: not registered("gone"), 3 * (2 * PING_S + 2.0) + 10, f"cleanup: {registered('gone')}")
        assert len(left_lines(hbridge)) == n_left + 1, left_lines(hbridge)
        assert re.search(r"went without a close: .*keepalive ping timeout", hbridge.output()), hbridge.output()[-3000:]

        async def bystander():
            raw = Raw(await connect(f"ws://127.0.0.1:{hbridge.port}"))
            await raw.send({"op": "call_service", "service": "/rosapi/get_time", "id": "t"})
            r, _ = await raw.recv_until(lambda f: f.get("id") == "t")
            assert r["result"] is True
            await raw.ws.close()
        run(bystander())
    finally:
        c.kill()


def test_a_client_that_stops_reading_is_bounded_and_dropped(hbridge):
    """The stalled client subscribes to a stream of 10 KB messages and never reads: its socket buffers fill,
    its outbox keeps the newest 10 and counts the rest as dropped; after stalled_client_timeout_s of a
    socket that does not drain it is dropped. Meanwhile a bystander gets every message of the stream."""
    c = Client(hbridge.port, "stall", "stall", "/peer/echo_out:std_msgs/String")

    async def main():
        bystander = Raw(await connect(f"ws://127.0.0.1:{hbridge.port}", max_size=None))
        pub = Raw(await connect(f"ws://127.0.0.1:{hbridge.port}"))
        await bystander.send({"op": "subscribe", "topic": "/peer/echo_out", "type": "std_msgs/String",
                              "queue_length": 100000})
        await pub.send({"op": "advertise", "topic": "/peer/echo_in", "type": "std_msgs/String"})
        await echo_is_up(pub, bystander)
        assert registered("stall") == {"pub", "sub", "srv"}
        pad = "p" * 10_000
        got, sent = [], 0

        async def read():
            while True:
                f = await bystander.recv(30)
                if f["op"] == "publish" and f["msg"]["data"].startswith("echo:n"):
                    got.append(int(f["msg"]["data"][6:].split(":")[0]))
        reader = asyncio.create_task(read())
        # The stream goes on until the stalled client is gone (a liveness bound: far above STALL_S).
        deadline = time.monotonic() + 60
        while registered("stall"):
            assert time.monotonic() < deadline, f"the stalled client was never dropped: {registered('stall')}"
            for _ in range(10):
                await pub.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"n{sent}:{pad}"}})
                sent += 1
                await asyncio.sleep(0.005)
        for _ in range(50):   # and a little after it
            await pub.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"n{sent}:{pad}"}})
            sent += 1
            await asyncio.sleep(0.005)
        deadline = time.monotonic() + 30
        while len(got) < sent and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        reader.cancel()
        assert got == list(range(sent)), (len(got), sent)   # the bystander lost nothing, in order
        for r in (bystander, pub):
            await r.ws.close()
    try:
        run(main())
        out = hbridge.output()
        stalled = re.search(r"client (\d+) \(\S+\) stopped reading: its socket has not drained", out)
        assert stalled, out[-3000:]
        # The stalled client's own "left" line (the bystander and the publisher leave after it).
        line = [x for x in left_lines(hbridge) if x.startswith(f"client {stalled.group(1)} (")][-1]
        m = re.search(r"it had (\d+) frames dropped, at most (\d+) queued", line)
        assert m, line
        dropped, peak = map(int, m.groups())
        assert dropped > 0 and peak <= 10 + 1, line      # its lane's queue_length (10) + one control frame
    finally:
        c.kill()


def test_a_flooding_publisher_does_not_stall_another_clients_stream(hbridge):
    """A client publishes 20,000 messages as fast as it can while a bystander gets a 100 Hz stream through the
    bridge: the bystander keeps receiving while the flood goes on, every message, in order."""
    async def main():
        bystander, src = await echo_pair(hbridge.port)
        got = []        # (sequence number, flood phase when it arrived)
        phase = ["before"]
        flooder = subprocess.Popen([sys.executable, "-m", "dandelion.testing.hostile_client", str(hbridge.port),
                                    "--mode", "flood", "--tag", "flood", "--count", "20000"],
                                   stdout=subprocess.PIPE, text=True)

        def follow():
            for line in flooder.stdout:
                if line.startswith("flood start"):
                    phase[0] = "during"
                elif line.startswith("flood done"):
                    phase[0] = "after"
        threading.Thread(target=follow, daemon=True).start()

        async def read():
            while True:
                f = await bystander.recv(30)
                if f["op"] == "publish" and f["msg"]["data"].startswith("echo:n"):
                    got.append((int(f["msg"]["data"][6:]), phase[0]))
        reader = asyncio.create_task(read())
        sent, deadline = 0, time.monotonic() + 120
        try:
            while not (phase[0] == "after" and sent >= 50):      # the stream until the flood is over
                assert time.monotonic() < deadline, f"the flood did not end: {phase[0]}"
                await src.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"n{sent}"}})
                sent += 1
                await asyncio.sleep(0.01)     # 100 Hz
            deadline = time.monotonic() + 30
            while len(got) < sent and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
        finally:
            reader.cancel()
            flooder.kill()
            flooder.wait(10)
        assert [n for n, _ in got] == list(range(sent)), (len(got), sent)   # every one, in order
        during = [n for n, p in got if p == "during"]
        assert during, f"nothing reached the bystander while the flood went on ({len(got)} in all)"
        for r in (bystander, src):
            await r.ws.close()
    run(main())


RATE_HZ, BURST = 400.0, 20


@pytest.fixture(scope="module")
def rbridge(roscore, peer):
    b = start_bridge("--max-inbound-rate-hz", str(RATE_HZ), "--inbound-burst", str(BURST),
                     "--name", "unity_bridge_rate")
    try:
        yield b
    finally:
        b.stop()


def test_a_flood_is_held_to_the_inbound_rate_and_loses_nothing(rbridge):
    """With max_inbound_rate_hz set, a client that publishes as fast as it can is slowed by TCP (the bridge
    reads it less often), not cut off: every message reaches ROS, in order, at no more than the rate, and the
    bridge says which client it held back. (The bound is a floor on the time the flood takes, which a loaded
    machine can only lengthen: the limiter makes it, not the host's speed.)"""
    n = 1200

    async def main():
        sink, src = await echo_pair(rbridge.port)
        got, times = [], []

        async def read():
            while len(got) < n:
                f = await sink.recv(30)
                if f["op"] == "publish" and f["msg"]["data"].startswith("echo:r"):
                    got.append(int(f["msg"]["data"][6:]))
                    times.append(time.monotonic())
        reader = asyncio.create_task(read())
        for i in range(n):                          # as fast as the socket takes them
            await src.send({"op": "publish", "topic": "/peer/echo_in", "msg": {"data": f"r{i}"}})
        try:
            await asyncio.wait_for(reader, 60)
        except asyncio.TimeoutError:
            pass
        assert got == list(range(n)), (len(got), got[-5:], rbridge.output()[-1500:])                # every one, in order
        spread_s = times[-1] - times[0]
        assert spread_s >= (n - 2 * BURST) / RATE_HZ * 0.95, spread_s   # not faster than the rate allows
        for r in (sink, src):
            await r.ws.close()
    run(main())
    wait_until(lambda: re.search(r"client \d+ \(127\.0\.0\.1:\d+\) publishes faster than "
                                 r"max_inbound_rate_hz \(400 messages/s\)", rbridge.output()), 10,
               "the bridge's warning about the held client")
    wait_until(lambda: re.search(r"held to max_inbound_rate_hz 400: reading paused \d+ times",
                                 rbridge.output()), 10, "the summary when the client left")
