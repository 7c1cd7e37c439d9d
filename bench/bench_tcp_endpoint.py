"""The ROS-TCP-Connector endpoint next to the websocket path, in one run on one bridge. Prints measured
figures and ratios; never fails on time.

  1. ping-pong round trip client -> bridge -> rospy echo node -> bridge -> client (std_msgs/String), p50/p99
     and the bridge's CPU time per round trip, the two transports alternating in batches so that both see the
     same moments of this shared machine. Websocket client: websockets' synchronous client (rosbridge JSON);
     TCP client: a blocking socket speaking the connector's frames (tests/bridge/tcp_unity.py). Both are
     plain blocking clients with Nagle off, so the difference is the bridge's.
  2. end-to-end messages per second: one connection publishes /bench/tp_in at paced rates (--rates), then
     as fast as the socket takes it; a second connection of the same transport counts what comes back on /bench/tp_out (through the echo
     node; it runs in a process of its own); received, lost, the rate between the first and the last message received, and what the
     bridge's own counters say it dropped (a subscriber lane holds the newest 1000 on both transports).

Usage: python bench/bench_tcp_endpoint.py [--pings 5000] [--batches 10] [--rates 2000,4000,6000] [--step-s 3]
       [--flood 20000] [--bridge-args ...]
(starts its own roscore, the echo node of bench_bridge.py and the bridge; stops them afterwards)
"""
import argparse
import io
import json
import os
import re
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [HERE, os.path.join(ROOT, "tests", "bridge")]

from bench_bridge import Bench  # noqa: E402
from tcp_unity import TcpUnity  # noqa: E402  (the protocol client the endpoint tests use)
from dandelion.testing.processes import free_port  # noqa: E402


def ser_string(text):
    from std_msgs.msg import String
    b = io.BytesIO()
    String(text).serialize(b)
    return b.getvalue()


def de_string(payload):
    from std_msgs.msg import String
    return String().deserialize(payload).data


def p50_p99(ms):
    ms = sorted(ms)
    if not ms:
        return float("nan"), float("nan")
    return statistics.median(ms), ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]


# ---------------------------------------------------------------------------- the two clients
class WsClient:
    def __init__(self, port):
        from websockets.sync.client import connect
        self._cm = connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None)
        self.ws = self._cm.__enter__()
        self.ws.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def sub(self, topic, queue_length=1000):
        self.ws.send(json.dumps({"op": "subscribe", "topic": topic, "type": "std_msgs/String",
                                 "queue_length": queue_length}))

    def pub(self, topic, queue_size=1000):
        self.ws.send(json.dumps({"op": "advertise", "topic": topic, "type": "std_msgs/String",
                                 "queue_size": queue_size}))

    def send(self, topic, text):
        self.ws.send('{"op":"publish","topic":"%s","msg":{"data":"%s"}}' % (topic, text))

    def recv(self, timeout_s):
        """-> the data of the next String message, or None (timeout or not a publish)."""
        try:
            m = json.loads(self.ws.recv(timeout_s))
        except TimeoutError:
            return None
        return m.get("msg", {}).get("data") if m.get("op") == "publish" else None

    def close(self):
        self._cm.__exit__(None, None, None)


class TcpClient:
    def __init__(self, port):
        self.c = TcpUnity(port)
        dest, _ = self.c.recv()
        assert dest == "__handshake", dest

    def sub(self, topic, queue_length=None):
        self.c.command("__subscribe", {"topic": topic, "message_name": "std_msgs/String"})

    def pub(self, topic, queue_size=1000):
        self.c.command("__publish", {"topic": topic, "message_name": "std_msgs/String", "queue_size": queue_size,
                                     "latch": False})

    def send(self, topic, text):
        self.c.send(topic, ser_string(text))

    def recv(self, timeout_s):
        try:
            dest, payload = self.c.recv(timeout_s)
        except TimeoutError:
            return None
        return None if dest.startswith("__") else de_string(payload)

    def close(self):
        self.c.close()


# ---------------------------------------------------------------------------- measurements
def ping(client, tag, n):
    """n pings; -> round trips in ms (a lost pong is skipped after 1 s and not counted)."""
    out = []
    for i in range(n):
        text = f"{tag}{i}"
        t0 = time.perf_counter()
        client.send("/bench/ping", text)
        deadline = t0 + 1.0
        while time.perf_counter() < deadline:
            if client.recv(max(0.0, deadline - time.perf_counter())) == text:
                out.append((time.perf_counter() - t0) * 1e3)
                break
    return out


def warm(client, tag):
    """Until a pong comes back (the ROS connections between bridge and echo node come up)."""
    for i in range(200):
        client.send("/bench/ping", f"{tag}w{i}")
        deadline = time.perf_counter() + 0.1
        while time.perf_counter() < deadline:
            got = client.recv(0.1)
            if got and got.startswith(f"{tag}w"):
                return
    raise RuntimeError(f"{tag}: no pong")


QUEUE = 1000  # both transports' per-subscription bound: the websocket's queue_length, the bridge's
# default_queue_length for the TCP endpoint (which has no per-subscription setting)


TRANSPORTS = {"websocket": WsClient, "tcp": TcpClient}


def subscriber(transport, port, tag, n):
    """The flood's subscriber, in a process of its own (a reader thread beside the publisher's tight send
    loop would wait for the GIL and measure that): prints "warm" when the first marker arrives, then a JSON
    line with what it received."""
    sub = TRANSPORTS[transport](port)
    sub.sub("/bench/tp_out", QUEUE)
    print("subscribed", flush=True)
    while sub.recv(5.0) != f"{tag}warm":
        pass
    print("warm", flush=True)
    times, seen = [], []
    idle_until = time.perf_counter() + 30
    while len(seen) < n and time.perf_counter() < idle_until:
        got = sub.recv(0.5)
        if got is None or not got.startswith(tag + ":"):
            continue
        times.append(time.perf_counter())
        seen.append(int(got.split(":", 1)[1]))
        idle_until = time.perf_counter() + 3  # give up 3 s after the last message
    sub.close()
    rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
    print(json.dumps({"received": len(seen), "in_order": seen == sorted(seen), "rate_msg_s": rate}), flush=True)


def flood(transport, port, tag, n, rate_msg_s=None):
    """-> dict(sent, received, in_order, send_s, rate_msg_s) for one publisher connection (here) and one
    subscriber connection (a child process); ``rate_msg_s`` paces the publisher (None: as fast as the
    socket takes it)."""
    child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--subscriber", transport, str(port), tag,
                              str(n)], stdout=subprocess.PIPE, text=True)
    lines = []
    threading.Thread(target=lambda: [lines.append(line) for line in child.stdout], daemon=True).start()
    pub = TRANSPORTS[transport](port)
    pub.pub("/bench/tp_in", n)
    deadline = time.monotonic() + 30
    while "warm\n" not in lines:  # the path is up when the subscriber has seen a marker
        if time.monotonic() > deadline or child.poll() is not None:
            child.kill()
            raise RuntimeError(f"{transport}: the flood's subscriber never got a marker: {lines}")
        pub.send("/bench/tp_in", f"{tag}warm")
        time.sleep(0.05)
    time.sleep(0.5)  # the last markers drain
    t0 = time.perf_counter()
    for i in range(n):
        if rate_msg_s:
            while time.perf_counter() < t0 + i / rate_msg_s:
                time.sleep(0.0002)
        pub.send("/bench/tp_in", f"{tag}:{i}")
    send_s = time.perf_counter() - t0
    child.wait(60)
    pub.close()
    out = json.loads(lines[-1])
    return {"sent": n, "send_s": send_s, **out}


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(args):
    bench = Bench(args)  # bench_bridge's process handling: stopped at the end, the roscore last
    try:
        return _measure(bench, args)
    finally:
        bench.stop_all()


def _measure(bench, args):
    from dandelion.testing.roscore import private_roscore
    stack = bench.stack
    stack.enter_context(private_roscore())
    env = dict(os.environ)
    env.pop("ROS_HOSTNAME", None)
    bench.start([sys.executable, os.path.join(HERE, "bench_bridge.py"), "--echo-node"], "echo ready", env)
    tcp_port = free_port()
    log = stack.enter_context(tempfile.TemporaryFile("w+"))
    bridge, line = bench.start([sys.executable, "-m", "unity_bridge", "--port", "0", "--tcp-endpoint-port",
                                str(tcp_port), "--default-queue-length", str(QUEUE),
                                "--max-inbound-rate-hz", "0",   # the ceiling, not the per-client bound
                                *shlex.split(args.bridge_args)], "listening on ws://", env, stderr=log)
    ws_port = int(line.strip().rsplit(":", 1)[1])
    load_before = os.getloadavg()
    clients = {"websocket": WsClient(ws_port), "tcp": TcpClient(tcp_port)}
    for name, c in clients.items():
        c.sub("/bench/pong")
        c.pub("/bench/ping")
        warm(c, name)
    rtts = {name: [] for name in clients}
    cpu = {name: 0.0 for name in clients}
    per_batch = max(1, args.pings // args.batches)
    for batch in range(args.batches):
        order = list(clients) if batch % 2 == 0 else list(reversed(list(clients)))
        for name in order:
            c0 = cpu_s(bridge.pid)
            rtts[name] += ping(clients[name], f"{name}{batch}:", per_batch)
            cpu[name] += cpu_s(bridge.pid) - c0
    for c in clients.values():
        c.close()
    tp = {}  # (transport, offered msg/s or None) -> figures
    steps = [float(r) for r in args.rates.split(",") if r] + [None]
    for rate in steps:
        for name, port in (("websocket", ws_port), ("tcp", tcp_port)):
            mark = log.tell()
            n = int(rate * args.step_s) if rate else args.flood
            fig = tp[name, rate] = flood(name, port, f"{name}{rate}", n, rate)
            time.sleep(1.0)  # the bridge logs each connection's drop count when it has left
            log.seek(mark)
            fig["bridge_dropped"] = sum(int(m) for m in re.findall(r"(\d+) frames dropped", log.read()))
            log.seek(0, 2)
    load_after = os.getloadavg()
    return {"rtts": rtts, "cpu": cpu, "tp": tp, "steps": steps, "load": (load_before[0], load_after[0]), "per_batch": per_batch}


def report(res, args):
    print(f"\nunity_bridge: ROS-TCP-Connector endpoint vs websocket ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"load {res['load'][0]:.1f} -> {res['load'][1]:.1f}, {args.batches} alternating batches of "
          f"{res['per_batch']} pings each way)")
    print(f"{'':12s} {'pongs':>7s} {'p50 ms':>8s} {'p99 ms':>8s} {'bridge CPU us/rt':>17s}")
    figs = {}
    for name in ("websocket", "tcp"):
        p50, p99 = p50_p99(res["rtts"][name])
        n = len(res["rtts"][name])
        cpu_us = res["cpu"][name] / n * 1e6 if n else float("nan")
        figs[name] = (p50, p99, cpu_us)
        print(f"{name:12s} {n:7d} {p50:8.3f} {p99:8.3f} {cpu_us:17.0f}")
    w, t = figs["websocket"], figs["tcp"]
    print(f"tcp / websocket: p50 {t[0] / w[0]:.2f}x, p99 {t[1] / w[1]:.2f}x, CPU per round trip {t[2] / w[2]:.2f}x")
    print(f"\nthroughput, publisher connection -> bridge -> echo node -> bridge -> subscriber connection "
          f"(a subscriber lane holds the newest {QUEUE} on both transports)")
    print(f"{'offered msg/s':>14s} {'':10s} {'received':>14s} {'msg/s':>8s} {'in order':>9s} {'bridge dropped':>15s}")
    best = {}
    for rate in res["steps"]:
        for name in ("websocket", "tcp"):
            f = res["tp"][name, rate]
            if f["received"] == f["sent"]:
                best[name] = max(best.get(name, 0.0), f["rate_msg_s"])
            offered = f"{rate:.0f}" if rate else "unpaced"
            print(f"{offered:>14s} {name:10s} {f['received']:>7d}/{f['sent']:<6d} {f['rate_msg_s']:8.0f} "
                  f"{str(f['in_order']):>9s} {f['bridge_dropped']:>15d}")
    print(f"highest lossless msg/s: websocket {best.get('websocket', 0):.0f}, tcp {best.get('tcp', 0):.0f}"
          + (f" ({best['tcp'] / best['websocket']:.2f}x)" if best.get("websocket") and best.get("tcp") else ""))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pings", type=int, default=5000, help="pings per transport")
    p.add_argument("--batches", type=int, default=10, help="alternating batches the pings are split into")
    p.add_argument("--rates", default="2000,4000,6000", help="paced publisher rates (msg/s); an unpaced flood follows")
    p.add_argument("--step-s", type=float, default=3.0, help="seconds per paced step")
    p.add_argument("--flood", type=int, default=20000, help="messages per transport in the unpaced flood")
    p.add_argument("--bridge-args", default="", help="extra options for the bridge")
    p.add_argument("--subscriber", nargs=4, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.subscriber:
        transport, port, tag, n = args.subscriber
        subscriber(transport, int(port), tag, int(n))
        return 0
    report(run(args), args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
