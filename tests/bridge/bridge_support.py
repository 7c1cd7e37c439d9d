"""Helpers and fixtures for the bridge tests with real clients (imported by name: a module called
``conftest`` would be ambiguous, as tests/ has several): the bridge and a ROS peer node as subprocesses on the
module's private master (tests/conftest.py ``roscore``), on free ports, always killed afterwards."""
import asyncio
import json
import os
import sys
import time

import pytest

from dandelion.testing.processes import ReadyProcess

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def Proc(args, name, ready_text, env=None, timeout_s=30):
    """A helper process started in the repository root (see ReadyProcess)."""
    return ReadyProcess(args, name, ready_text, env=env, timeout_s=timeout_s, cwd=ROOT)


def thread_cpus(pid):
    """{thread id: the CPUs it may run on} for every thread of process ``pid`` (read back from /proc)."""
    return {int(tid): os.sched_getaffinity(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


def start_bridge(*extra):
    p = Proc([sys.executable, "-m", "unity_bridge", "--port", "0", *extra], "unity_bridge", "listening on ws://")
    import re
    p.url = re.search(r"ws://[0-9.]+:[0-9]+", p.lines[-1]).group(0)
    p.port = int(p.url.rsplit(":", 1)[1])
    return p


@pytest.fixture(scope="module")
def peer(roscore):
    p = Proc([sys.executable, os.path.join(HERE, "ros_peer.py")], "ros_peer", "peer ready")
    try:
        yield p
    finally:
        p.stop()


@pytest.fixture(scope="module")
def bridge(roscore, peer):
    """The bridge as `python -m unity_bridge --port 0`; .port, .url, .output()."""
    b = start_bridge("--client-service-timeout-s", "3", "--max-clients", "20", "--max-frame-bytes", "2000000")
    try:
        yield b
    finally:
        b.stop()


# ---------------------------------------------------------------------------- a raw websocket client
class Raw:
    """A raw websocket client (websockets' own client) for replaying recorded frames and bad input."""

    def __init__(self, ws):
        self.ws = ws
        self.seen = []  # every frame recv_until skipped or matched, for assertions over a whole exchange

    async def send(self, frame, binary=False, chunk=None):
        data = frame if isinstance(frame, (str, bytes)) else json.dumps(frame)
        if binary and isinstance(data, str):
            data = data.encode("ascii")
        if chunk:
            # An iterable of chunks: websockets sends one message as continuation frames (as ROS# does).
            await self.ws.send([data[i:i + chunk] for i in range(0, len(data), chunk)])
        else:
            await self.ws.send(data)

    async def recv(self, timeout_s=5.0):
        return json.loads(await asyncio.wait_for(self.ws.recv(), timeout_s))

    async def recv_until(self, pred, timeout_s=5.0):
        """Frames until one matches ``pred``; returns (match, frames seen before it)."""
        seen = []
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no matching frame within {timeout_s} s; got {seen[-10:]}")
            try:
                f = await self.recv(left)
            except (asyncio.TimeoutError, TimeoutError):
                raise AssertionError(f"no matching frame within {timeout_s} s; got {seen[-10:]}") from None
            self.seen.append(f)
            if pred(f):
                return f, seen
            seen.append(f)


def run(coro):
    return asyncio.run(coro)
