"""unity_bridge under hostile or broken clients. Prints measured figures; never fails on time.

  1. flood: one client publishes as fast as it can; meanwhile a bystander's 100 Hz subscription (gaps
     between arrivals: max, p99; messages lost) and a third client's ping-pong round trip (p50, p99) are
     measured, and the same without the flood; the flooder as a process of its own (dandelion.testing.
     hostile_client, as a second lab client would be) and, side by side, as a coroutine on the measuring
     process's own event loop (its round trips then also wait for the flooding coroutine)
  1b. rates: the flood from a process of its own against one bridge per max_inbound_rate_hz (--inbound-rates,
     0 = no bound), in turn: ping-pong, the bystander's stream and the rate the flood reaches ROS at
  2. stalled reader: a client subscribed to a 100 Hz stream of --stall-kb KB messages never reads; the time
     until the bridge drops it (stalled_client_timeout_s) and its outbox counters from the bridge's log
  3. vanished client: a client with a publisher, a subscription and a service is SIGSTOPped; the time until
     the master has none of them (websocket pings)
  4. CPU contention: a busy process pinned to the CPU the bridge runs on; ping-pong and the 100 Hz stream
     with and without, for the bridge pinned (cpu_affinity auto) and free (off)
  5. churn soak (--soak-s, 3600 for the hour): clients connect, subscribe, advertise, call a service and
     leave abruptly (TCP abort, no close); the bridge's memory and open files before and after, and what
     is still registered with the master at the end

Usage: python bench/bench_bridge_hostile.py [--soak-s 3600] [--phase-s 10] [--ping-interval-s 20]
       [--stalled-client-timeout-s 10] [--stall-kb 10] [--only flood,rates,stall,vanish,cpu,soak]
       [--inbound-rates 0,500,1000,2000,5000]
(its own roscore, ROS node and bridges on free ports; all stopped afterwards)
"""
import argparse
import asyncio
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

import rosgraph

from bench_bridge import Bench

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


# ---------------------------------------------------------------------------- the ROS side (subprocess)
def ros_node(big_kb):
    import rospy
    from std_msgs.msg import String
    from std_srvs.srv import Trigger, TriggerResponse
    rospy.init_node("bench_hostile_node")
    tick = rospy.Publisher("/hb/tick", String, queue_size=100, tcp_nodelay=True)
    big = rospy.Publisher("/hb/big", String, queue_size=100)
    pong = rospy.Publisher("/hb/pong", String, queue_size=100, tcp_nodelay=True)
    rospy.Subscriber("/hb/ping", String, pong.publish, queue_size=100, tcp_nodelay=True)
    pad = "b" * (big_kb * 1000)

    def stream():
        t0, k = time.monotonic(), 0
        while not rospy.is_shutdown():
            k += 1
            tick.publish(String(str(k)))
            big.publish(String(f"{k}:{pad}"))
            time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))   # 100 Hz on a fixed grid
    threading.Thread(target=stream, daemon=True).start()
    print("node ready", flush=True)
    rospy.spin()


def flood_sink():
    """What the floods publish is received here, in a process of its own: the echo node above, whose pong is
    the round trip measured, must not spend its core deserializing the flood."""
    import rospy
    from std_msgs.msg import String
    from std_srvs.srv import Trigger, TriggerResponse
    rospy.init_node("bench_hostile_sink")
    flood_n = [0]
    for topic in ("/hb/flood", "/hostile/flood/out"):     # the in-loop flood's topic, the flood process's
        rospy.Subscriber(topic, String, lambda m: flood_n.__setitem__(0, flood_n[0] + 1), queue_size=10000)
    rospy.Service("/hb/flood_count", Trigger, lambda r: TriggerResponse(True, str(flood_n[0])))
    print("sink ready", flush=True)
    rospy.spin()


# ---------------------------------------------------------------------------- helpers
def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


class Procs(Bench):
    """bench_bridge.py's process starter (ready line, then its output drained), plus stopping one process."""

    def __init__(self):
        super().__init__(None)

    def start(self, cmd, ready, stderr=subprocess.DEVNULL):
        return super().start(cmd, ready, dict(os.environ), stderr=stderr)

    def stop(self, p):
        from dandelion.testing.processes import stop_process_group
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGCONT)
            stop_process_group(p, timeout_s=10)


class Bridge:
    def __init__(self, procs, name, *args):
        self.log = tempfile.TemporaryFile("w+")
        self.name = name
        self.proc, line = procs.start([sys.executable, "-m", "unity_bridge", "--port", "0", "--name", name,
                                       *args], "listening on ws://", stderr=self.log)
        self.port = int(re.search(r"ws://[0-9.]+:([0-9]+)", line).group(1))
        self.url = f"ws://127.0.0.1:{self.port}"

    def output(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def registrations(self, prefix):
        pubs, subs, srvs = rosgraph.Master("/bench_hostile").getSystemState()
        node = "/" + self.name
        return sorted([("pub", t) for t, n in pubs if t.startswith(prefix) and node in n] +
                      [("sub", t) for t, n in subs if t.startswith(prefix) and node in n] +
                      [("srv", s) for s, n in srvs if s.startswith(prefix) and node in n])


async def client(url, **kw):
    from websockets.asyncio.client import connect
    return await connect(url, max_size=None, compression=None, **kw)


async def send(ws, **frame):
    await ws.send(json.dumps(frame))


class Bystander:
    """Subscribed to /hb/tick (100 Hz): arrival gaps and sequence holes."""

    def __init__(self, ws):
        self.ws, self.t, self.seq = ws, [], []

    async def run(self):
        async for m in self.ws:
            f = json.loads(m)
            if f.get("op") == "publish" and f.get("topic") == "/hb/tick":
                self.t.append(time.monotonic())
                self.seq.append(int(f["msg"]["data"]))

    def figures(self, t0, t1):
        ts = [t for t in self.t if t0 <= t <= t1]
        seq = [s for t, s in zip(self.t, self.seq) if t0 <= t <= t1]
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        lost = (seq[-1] - seq[0] + 1 - len(seq)) if seq else 0
        return {"n": len(ts), "max_gap_ms": 1e3 * max(gaps, default=float("nan")),
                "p99_gap_ms": 1e3 * pct(gaps, 0.99), "lost": lost}


PING_HZ = [400.0]  # --ping-hz: the pinger's rate (0 = back to back)


async def ping_pong(ws, n, queue, rtts):
    """``n`` round trips at PING_HZ: paced, like a lab client's probe, and below every inbound bound compared
    (back to back, a fast pinger is itself a flood of several thousand messages a second)."""
    period = 1.0 / PING_HZ[0] if PING_HZ[0] > 0 else 0.0
    due = time.perf_counter()
    for i in range(n):
        if period:
            due += period
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
        t = time.perf_counter()
        await send(ws, op="publish", topic="/hb/ping", msg={"data": f"p{i}"})
        while True:
            f = await asyncio.wait_for(queue.get(), 10)
            if f == f"p{i}":
                break
        rtts.append(1e3 * (time.perf_counter() - t))


async def pinger(url):
    ws = await client(url)
    await send(ws, op="advertise", topic="/hb/ping", type="std_msgs/String")
    await send(ws, op="subscribe", topic="/hb/pong", type="std_msgs/String")
    q = asyncio.Queue()

    async def rd():
        async for m in ws:
            f = json.loads(m)
            if f.get("op") == "publish":
                q.put_nowait(f["msg"]["data"])
    task = asyncio.create_task(rd())
    for _ in range(200):   # ROS connections up
        await send(ws, op="publish", topic="/hb/ping", msg={"data": "warm"})
        try:
            await asyncio.wait_for(q.get(), 0.1)
            break
        except asyncio.TimeoutError:
            pass
    await asyncio.sleep(0.3)
    while not q.empty():
        q.get_nowait()
    return ws, q, task


async def serve_phase(url, seconds, pings, during=None):
    """Bystander + pinger for ``seconds`` while ``during()`` (a coroutine) runs; their figures."""
    by_ws = await client(url)
    await send(by_ws, op="subscribe", topic="/hb/tick", type="std_msgs/String", queue_length=1000)
    by = Bystander(by_ws)
    by_task = asyncio.create_task(by.run())
    ws, q, task = await pinger(url)
    await asyncio.sleep(1.0)
    extra = asyncio.create_task(during()) if during else None
    t0 = time.monotonic()
    rtts = []
    while time.monotonic() - t0 < seconds:
        await ping_pong(ws, pings, q, rtts)
    t1 = time.monotonic()
    pp = {"n": len(rtts), "p50_ms": pct(rtts, 0.5), "p99_ms": pct(rtts, 0.99), "max_ms": max(rtts)}
    out = {"stream": by.figures(t0, t1), "ping": pp, "seconds": t1 - t0}
    if extra:
        extra.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            out["during"] = await extra
    for w, t in ((by_ws, by_task), (ws, task)):
        t.cancel()
        await w.close()
    return out


# ---------------------------------------------------------------------------- the phases
async def flood_apart(bridge, procs, args):
    """A serve_phase while a client process of its own floods ``bridge``; with the rate ROS got the flood at."""
    def flooded():
        return int(call_trigger("/hb/flood_count").message)
    p, _ = procs.start([sys.executable, "-m", "dandelion.testing.hostile_client", str(bridge.port), "--mode",
                        "flood", "--tag", "flood", "--count", str(10 ** 9)], "ready")
    try:
        n0, t0 = flooded(), time.monotonic()
        out = await serve_phase(bridge.url, args.phase_s, 200)
        out["flood_delivered_hz"] = (flooded() - n0) / (time.monotonic() - t0)
    finally:
        procs.stop(p)
    # The sink may still be working through what an unbounded flood queued: wait until it is done, so the
    # next phase's idle figures are not measured beside it.
    last, deadline = -1, time.monotonic() + 30
    while time.monotonic() < deadline:
        n = flooded()
        if n == last:
            break
        last = n
        await asyncio.sleep(0.5)
    return out


def phase_flood_rates(procs, common, args):
    """The flood from a process of its own, against one bridge per ``max_inbound_rate_hz`` (0 = no bound),
    started in turn in this one run: what the bound buys the other clients, and what it costs the flooder."""
    rows = {}
    for rate in args.inbound_rates:
        br = Bridge(procs, f"bridge_rate_{int(rate)}", *common, "--max-inbound-rate-hz", str(rate))

        async def main():
            return await serve_phase(br.url, args.phase_s / 2, 200), await flood_apart(br, procs, args)
        try:
            base, load = asyncio.run(main())
        finally:
            procs.stop(br.proc)
        held = re.findall(r"reading paused (\d+) times", br.output())
        rows[rate] = {"idle": base, "flood": load, "holds_logged": int(held[-1]) if held else 0}
    print("\nflood from its own process, per max_inbound_rate_hz (one bridge each, in turn, this run):")
    print(f"{'rate':>7} | {'idle p50/p99 ms':>16} | {'flood p50/p99/max ms':>22} | {'p99 ratio to 5 ms':>17} | "
          f"{'stream max gap ms, lost':>23} | {'delivered msg/s':>15}")
    for rate, r in rows.items():
        i, f = r["idle"]["ping"], r["flood"]["ping"]
        st = r["flood"]["stream"]
        print(f"{'off' if not rate else int(rate):>7} | {i['p50_ms']:7.2f} / {i['p99_ms']:6.2f} | "
              f"{f['p50_ms']:6.2f} / {f['p99_ms']:6.2f} / {f['max_ms']:6.1f} | {f['p99_ms'] / 5.0:17.2f} | "
              f"{st['max_gap_ms']:15.1f}, {st['lost']:5d} | {r['flood']['flood_delivered_hz']:15.0f}")
    return rows


def phase_flood(bridge, procs, args):
    """Idle, then two floods side by side: from a client process of its own (a real second client: the
    measuring process's loop is not the flooder's), and from a coroutine on this process's own loop (the
    measuring client then shares its loop with the flood, so its round trips carry that too)."""
    async def main():
        base = await serve_phase(bridge.url, args.phase_s, 200)
        apart = await flood_apart(bridge, procs, args)
        sent = [0]

        async def flood():
            ws = await client(bridge.url)
            await send(ws, op="advertise", topic="/hb/flood", type="std_msgs/String")
            await send(ws, op="set_level", level="none")
            frame = json.dumps({"op": "publish", "topic": "/hb/flood", "msg": {"data": "x" * 100}})
            try:
                while True:
                    await ws.send(frame)
                    sent[0] += 1
                    if sent[0] % 64 == 0:
                        await asyncio.sleep(0)
            finally:
                ws.transport.abort()
        t0 = time.monotonic()
        load = await serve_phase(bridge.url, args.phase_s, 200, flood)
        load["flood_sent"] = sent[0]
        load["flood_sent_hz"] = sent[0] / (time.monotonic() - t0)
        return {"idle": base, "flood from its own process": apart, "flood on the measuring loop": load}
    return asyncio.run(main())


def call_trigger(name):
    import rospy
    from std_srvs.srv import Trigger
    rospy.wait_for_service(name, 10)
    return rospy.ServiceProxy(name, Trigger)()


def phase_stall(bridge, procs, args):
    p, _ = procs.start([sys.executable, "-m", "dandelion.testing.hostile_client", str(bridge.port), "--mode",
                        "stall", "--tag", "stall", "--subscribe", "/hostile/stall/in:std_msgs/String",
                        "--subscribe", "/hb/big:std_msgs/String", "--subscribe", "/hb/tick:std_msgs/String"],
                       "ready")
    t0 = time.monotonic()   # it stops reading from here on
    while len(bridge.registrations("/hostile/stall")) < 3 and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    limit = args.stalled_client_timeout_s + 120
    while bridge.registrations("/hostile/stall") and time.monotonic() - t0 < limit:
        time.sleep(0.05)
    dt = time.monotonic() - t0
    procs.stop(p)
    out = bridge.output()
    m = re.findall(r"stopped reading: its socket has not drained for ([0-9.]+) s", out)
    left = re.findall(r"it had (\d+) frames dropped, at most (\d+) queued", out)
    return {"dropped_after_s": dt, "dropped": bool(not bridge.registrations("/hostile/stall")),
            "paused_s": float(m[-1]) if m else None, "by": "stall watchdog" if m else "ping or not at all",
            "frames_dropped": int(left[-1][0]) if left else None, "peak_queued": int(left[-1][1]) if left else None}


def phase_vanish(bridge, procs, args):
    p, _ = procs.start([sys.executable, "-m", "dandelion.testing.hostile_client", str(bridge.port), "--mode",
                        "live", "--tag", "gone", "--subscribe", "/hostile/gone/in:std_msgs/String"], "ready")
    deadline = time.monotonic() + 30
    while len(bridge.registrations("/hostile/gone")) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    before = bridge.registrations("/hostile/gone")
    os.kill(p.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    limit = 2 * args.ping_interval_s + 60
    while bridge.registrations("/hostile/gone") and time.monotonic() - t0 < limit:
        time.sleep(0.05)
    dt = time.monotonic() - t0
    procs.stop(p)
    return {"registered_before": before, "cleaned_after_s": dt,
            "left": bridge.registrations("/hostile/gone"),
            "bound_s": 2 * args.ping_interval_s + 2.0,
            "why": (re.findall(r"went without a close: (.*)", bridge.output()) or ["?"])[-1]}


def phase_cpu(bridge, args):
    cpus = sorted(os.sched_getaffinity(bridge.proc.pid))
    target = cpus[-1] if len(cpus) == 1 else sorted(os.sched_getaffinity(0))[-1]
    res = {"bridge_cpus": cpus, "hog_cpu": target}

    async def main():
        return await serve_phase(bridge.url, args.phase_s, 200)
    res["without"] = asyncio.run(main())
    hog = subprocess.Popen([sys.executable, "-c", "import os,sys; os.sched_setaffinity(0, {%d})\nwhile True: pass"
                            % target])
    try:
        time.sleep(0.5)
        res["with_hog"] = asyncio.run(main())
    finally:
        hog.kill()
        hog.wait()
    return res


def phase_soak(bridge, args):
    import psutil
    proc = psutil.Process(bridge.proc.pid)

    def sample():
        return {"rss_mb": proc.memory_info().rss / 1e6, "fds": proc.num_fds(), "threads": proc.num_threads()}

    async def one(i):
        ws = await client(bridge.url)
        tag = f"/churn/c{i % 50}"
        await send(ws, op="subscribe", topic="/hb/tick", type="std_msgs/String", queue_length=5)
        await send(ws, op="advertise", topic=tag + "/out", type="std_msgs/String")
        await send(ws, op="publish", topic=tag + "/out", msg={"data": "hi"})
        await send(ws, op="advertise_service", service=tag + "/srv", type="std_srvs/Trigger")
        await send(ws, op="call_service", service="/rosapi/get_time", id="t")
        with contextlib.suppress(asyncio.TimeoutError):
            async with asyncio.timeout(5):
                async for m in ws:
                    if json.loads(m).get("id") == "t":
                        break
        ws.transport.abort()   # leaves without a close

    async def main():
        t0, i = time.monotonic(), 0
        while time.monotonic() - t0 < args.soak_s:
            await asyncio.gather(*(one(i + k) for k in range(4)))
            i += 4
            if i == 40:
                res["after_warmup"] = sample()
        return i
    res = {"before": sample()}
    res["clients"] = asyncio.run(main())
    time.sleep(2.0)
    res["after"] = sample()
    res["left_registered"] = bridge.registrations("/churn")
    return res


# ---------------------------------------------------------------------------- report
def show(name, r):
    print(f"\n== {name}")
    print(json.dumps(r, indent=1, default=str))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--soak-s", type=float, default=3600.0)
    ap.add_argument("--phase-s", type=float, default=10.0, help="seconds of each measured phase (flood, cpu)")
    ap.add_argument("--ping-interval-s", type=float, default=20.0, help="the bridge's ping_interval_s")
    ap.add_argument("--stalled-client-timeout-s", type=float, default=10.0)
    ap.add_argument("--stall-kb", type=int, default=10, help="size of the 100 Hz stream the stalled client gets")
    ap.add_argument("--only", default="flood,rates,stall,vanish,cpu,soak")
    ap.add_argument("--ping-hz", type=float, default=PING_HZ[0],
                    help="the pinger's round trips a second (0 = back to back, as before this option)")
    ap.add_argument("--inbound-rates", default="0,500,1000,2000,5000",
                    type=lambda t: [float(x) for x in t.split(",")],
                    help="max_inbound_rate_hz values the rates phase compares (0 = no bound)")
    ap.add_argument("--ros-node", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--flood-sink", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.ros_node is not None:
        ros_node(args.ros_node)
        return 0
    if args.flood_sink:
        flood_sink()
        return 0
    PING_HZ[0] = args.ping_hz
    phases = args.only.split(",")
    from dandelion.testing.roscore import private_roscore
    procs = Procs()
    with private_roscore():
        try:
            procs.start([sys.executable, os.path.abspath(__file__), "--ros-node", str(args.stall_kb)], "node ready")
            if "flood" in phases or "cpu" in phases or "rates" in phases:
                procs.start([sys.executable, os.path.abspath(__file__), "--flood-sink"], "sink ready")
            common = ["--ping-interval-s", str(args.ping_interval_s),
                      "--stalled-client-timeout-s", str(args.stalled_client_timeout_s)]
            b = Bridge(procs, "bridge_auto", *common)
            print(f"bridge (cpu_affinity auto) on CPUs {sorted(os.sched_getaffinity(b.proc.pid))}; machine "
                  f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}", flush=True)
            if "flood" in phases:
                show("flood (cpu_affinity auto)", phase_flood(b, procs, args))
            if "rates" in phases:
                phase_flood_rates(procs, common, args)
            if "stall" in phases:
                show("stalled reader", phase_stall(b, procs, args))
            if "vanish" in phases:
                show("vanished client (SIGSTOP)", phase_vanish(b, procs, args))
            if "cpu" in phases:
                show("CPU contention, cpu_affinity auto", phase_cpu(b, args))
                free = Bridge(procs, "bridge_off", *common, "--cpu-affinity", "off")
                show("CPU contention, cpu_affinity off", phase_cpu(free, args))
                show("flood (cpu_affinity off)", phase_flood(free, procs, args))
                procs.stop(free.proc)
            if "soak" in phases:
                show(f"churn soak {args.soak_s:.0f} s", phase_soak(b, args))
        finally:
            procs.stop_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
