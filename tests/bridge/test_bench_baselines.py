"""bench/bridge_baselines.py: the idle baselines bench_bridge.py prints next to the bridge's figures (the
floor, and the least bridge, also pinned with --cpus) answer the bench's ping with the pong frame roslibpy
waits for (the least bridge through a real rospy echo node), and ignore the other ops. If they did not, the bench would compare the bridge with nothing."""
import asyncio
import json
import os
import sys

from websockets.asyncio.client import connect

from bridge_support import ROOT, Proc, run, thread_cpus

BASELINES = os.path.join(ROOT, "bench", "bridge_baselines.py")


def _url(proc):
    return proc.lines[-1].strip().split()[-1]


async def _ping(url, tokens):
    async with connect(url) as ws:
        # roslibpy's frames before a ping: ignored without an answer or a close
        await ws.send(json.dumps({"op": "advertise", "topic": "/bench/ping", "type": "std_msgs/String"}))
        await ws.send(json.dumps({"op": "subscribe", "topic": "/bench/pong", "type": "std_msgs/String"}))
        await ws.send("not json")
        got = []
        for t in tokens:
            await ws.send(json.dumps({"op": "publish", "topic": "/bench/ping", "msg": {"data": t}}))
            while True:
                frame = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if frame["msg"]["data"] == t:
                    got.append(frame)
                    break
        return got


def _check(frames, tokens):
    assert [f["msg"]["data"] for f in frames] == tokens
    assert all(f["op"] == "publish" and f["topic"] == "/bench/pong" for f in frames)


def test_floor_echoes_each_ping_as_a_pong():
    p = Proc([sys.executable, BASELINES, "floor"], "floor", "listening on ws://")
    try:
        tokens = [f"t{i}" for i in range(20)]
        _check(run(_ping(_url(p), tokens)), tokens)
    finally:
        p.stop()


def test_least_bridge_goes_through_the_rospy_echo_node(roscore):
    echo = Proc([sys.executable, os.path.join(ROOT, "bench", "bench_bridge.py"), "--echo-node"], "echo", "echo ready")
    cpu = max(os.sched_getaffinity(0))  # pinned as the bench pins it next to the bridge (--cpus)
    least = Proc([sys.executable, BASELINES, "least", "--cpus", str(cpu)], "least", "listening on ws://")
    try:
        tokens = [f"t{i}" for i in range(20)]

        async def first_then_rest():
            # The first ping may go before the echo node's TCPROS link is up; retry it until one comes back.
            for _ in range(50):
                try:
                    return await asyncio.wait_for(_ping(_url(least), ["warm"]), 1.0)
                except (asyncio.TimeoutError, TimeoutError):
                    continue
            raise AssertionError("the least bridge never answered through the echo node")
        run(first_then_rest())
        _check(run(_ping(_url(least), tokens)), tokens)
        assert all(c == {cpu} for c in thread_cpus(least.proc.pid).values())
    finally:
        least.stop()
        echo.stop()
