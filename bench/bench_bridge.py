"""unity_bridge benchmark (docs/rosbridge-protocol.md "rosbridge_suite for comparison": reference figures measured
on this machine with rosbridge_suite + roslibpy). Prints measured figures and ratios; never fails on time.

  1. ping-pong round trip roslibpy -> bridge -> rospy echo node -> bridge -> roslibpy, p50/p99, idle, with
     only a 90 Hz PoseStamped stream from the client, and with four 100 Hz PoseStamped streams from ROS
     (subscribed by the client) plus that 90 Hz stream (all on the pinging client's one connection). The
     idle pings alternate in batches with baselines (bridge_baselines.py): roslibpy against a server that
     only echoes, the least a rospy bridge can do on this path, and that least bridge pinned to the bridge's
     CPUs; with the host's steal time, they tell what the bridge adds from what the machine gives at that
     moment
  2. end-to-end messages per second, roslibpy publisher -> bridge -> ROS -> bridge -> roslibpy subscriber: a
     ladder of paced rates and an unpaced flood, each step counted where the publisher's reactor writes the
     frames, at the ROS echo node and at the subscriber; the figure is the highest lossless end-to-end rate
  3. the bridge's resident memory before and after a soak of roslibpy clients connecting, subscribing,
     publishing, advertising a service and leaving (10 minutes by default)

Usage: python bench/bench_bridge.py [--soak-s 600] [--pings 10000] [--throughput-s 3] [--rates 2000,4000,...]
(the script starts its own roscore, echo node and bridge on free ports and stops them afterwards)
"""
import argparse
import json
import os
import contextlib
import shlex
import statistics
import subprocess
import sys
import threading
import time

import rosgraph

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
REFERENCE = {"p50_idle_ms": 0.5, "p99_idle_ms": 0.7, "p99_load_ms": 3.7, "throughput_msg_s": 3000.0, "rss_mb": 90.0}
TARGET = {"throughput_msg_s": 6000.0}


# ---------------------------------------------------------------------------- the ROS side (subprocess)
def echo_node():
    import rospy
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Bool, String
    rospy.init_node("bench_bridge_echo")
    pong = rospy.Publisher("/bench/pong", String, queue_size=100, tcp_nodelay=True)
    tp_out = rospy.Publisher("/bench/tp_out", String, queue_size=10000)
    poses = [rospy.Publisher(f"/bench/pose{i}", PoseStamped, queue_size=10) for i in range(4)]
    rospy.Subscriber("/bench/ping", String, pong.publish, queue_size=100, tcp_nodelay=True)
    tp_counts = {}
    tp_stats = rospy.Publisher("/bench/tp_stats", String, queue_size=1, latch=True)

    def on_tp_in(m):
        tp_out.publish(m)
        step = m.data.split(":", 1)[0]
        tp_counts[step] = tp_counts.get(step, 0) + 1
    rospy.Subscriber("/bench/tp_in", String, on_tp_in, queue_size=10000)

    def stats():
        last = None
        while not rospy.is_shutdown():
            if tp_counts != last:
                last = dict(tp_counts)
                tp_stats.publish(json.dumps(last))
            time.sleep(0.5)
    threading.Thread(target=stats, daemon=True).start()
    hand_count = [0]
    rospy.Subscriber("/bench/hand", PoseStamped, lambda m: hand_count.__setitem__(0, hand_count[0] + 1))
    load = threading.Event()
    rospy.Subscriber("/bench/load", Bool, lambda m: load.set() if m.data else load.clear())

    def streams():
        rate = rospy.Rate(100)
        seq = 0
        while not rospy.is_shutdown():
            if load.is_set():
                seq += 1
                for i, p in enumerate(poses):
                    m = PoseStamped()
                    m.header.seq, m.header.stamp, m.header.frame_id = seq, rospy.Time.now(), "world"
                    m.pose.position.x, m.pose.orientation.w = 0.01 * seq + i, 1.0
                    p.publish(m)
            rate.sleep()
    threading.Thread(target=streams, daemon=True).start()
    print("echo ready", flush=True)
    rospy.spin()
    print(f"echo: received {hand_count[0]} client poses", flush=True)


def publisher(ws_port, duration_s, rates):
    """A roslibpy publisher in its own process: warms the path up, then for each offered rate (msg/s; 0 = as
    fast as roslibpy's publish() returns) publishes tagged messages "<step>:<i>" for duration_s.

    roslibpy's publish() only queues a reactor.callFromThread; the twisted reactor thread does the JSON and
    websocket framing. Counting publish() calls therefore measures the queue, not the wire: an unpaced loop
    that holds the GIL can queue 38,000 msg/s while the reactor writes < 1,000/s (measured, 2026-12-14). So
    the frames are counted where the reactor hands them to the socket (sendMessage), and each step waits
    until every queued frame has been written before it reports "step <k> <queued> <written> <t0> <t1>"
    (t0/t1: first/last write, time.time() seconds) and the next step starts."""
    import roslibpy
    from roslibpy.comm.comm_autobahn import AutobahnRosBridgeProtocol
    from twisted.internet import reactor, threads
    written = [0, None, None]
    proto = [None]
    send = AutobahnRosBridgeProtocol.sendMessage

    def counting_send(self, payload, *a, **kw):  # runs in the reactor thread
        proto[0] = self
        if b'"/bench/tp_in"' in payload and b'"warm"' not in payload:
            now = time.time()
            written[0] += 1
            written[1] = written[1] or now
            written[2] = now
        return send(self, payload, *a, **kw)
    AutobahnRosBridgeProtocol.sendMessage = counting_send
    ros = roslibpy.Ros("127.0.0.1", ws_port)
    ros.run(timeout=10)
    tp = roslibpy.Topic(ros, "/bench/tp_in", "std_msgs/String", queue_size=10000)
    tp.advertise()
    for _ in range(40):
        tp.publish(roslibpy.Message({"data": "warm"}))
        time.sleep(0.05)
    print("warm", flush=True)
    time.sleep(0.5)
    pad = "x" * 24
    for k, rate in enumerate(rates):
        written[:] = [0, None, None]
        queued, t0 = 0, time.perf_counter()
        batch = 100 if rate <= 0 else max(1, int(rate / 200))  # paced: a batch every 5 ms, sleeping between
        while time.perf_counter() - t0 < duration_s:
            for _ in range(batch):
                tp.publish(roslibpy.Message({"data": f"{k}:{queued}:{pad}"}))
                queued += 1
            if rate <= 0:
                time.sleep(0)  # let the reactor thread run
            else:
                time.sleep(max(0.0, t0 + queued / rate - time.perf_counter()))
        t_loop, early, deadline = time.perf_counter(), None, time.perf_counter() + 120
        while time.perf_counter() < deadline:
            # keep the connection open until every queued frame was framed by the reactor and twisted's
            # transport buffer is on the socket (the old bench closed 1 s after its loop: "early")
            if early is None and time.perf_counter() >= t_loop + 1.0:
                early = written[0]
            t = proto[0].transport
            if written[0] >= queued and threads.blockingCallFromThread(
                    reactor, lambda: len(t.dataBuffer) - t.offset + t._tempDataLen) == 0:
                break
            time.sleep(0.005)
        early = written[0] if early is None else early
        written[2] = max(written[2] or 0.0, time.time())
        print(f"step {k} {queued} {written[0]} {written[1]} {written[2]} {early}", flush=True)
        time.sleep(2.0)  # the tail reaches the subscriber before the next step starts
    time.sleep(1.0)
    ros.close()


async def raw_client_figures(ws_port, pings, n_flood):
    """The same paths with websockets' asyncio client (no roslibpy/twisted thread hand-offs): what the bridge
    itself sustains. -> (p50_ms, p99_ms, msg_rate_hz, received, sent)"""
    import asyncio
    import json
    from websockets.asyncio.client import connect
    ws = await connect(f"ws://127.0.0.1:{ws_port}", compression=None)
    await ws.send(json.dumps({"op": "subscribe", "topic": "/bench/pong", "type": "std_msgs/String"}))
    await ws.send(json.dumps({"op": "advertise", "topic": "/bench/ping", "type": "std_msgs/String"}))
    await asyncio.sleep(1.0)
    rtts = []
    for i in range(pings + 100):
        t0 = time.perf_counter()
        await ws.send('{"op":"publish","topic":"/bench/ping","msg":{"data":"r%d"}}' % i)
        while True:
            try:
                m = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
            except asyncio.TimeoutError:
                break
            if m.get("msg", {}).get("data") == "r%d" % i:
                if i >= 100:
                    rtts.append((time.perf_counter() - t0) * 1e3)
                break
    rtts.sort()
    sub = await connect(f"ws://127.0.0.1:{ws_port}", compression=None)
    await sub.send(json.dumps({"op": "subscribe", "topic": "/bench/tp_out", "type": "std_msgs/String",
                               "queue_length": n_flood}))
    await ws.send(json.dumps({"op": "advertise", "topic": "/bench/tp_in", "type": "std_msgs/String",
                              "queue_size": n_flood}))
    await asyncio.sleep(1.0)
    got, times = 0, []

    async def reader():
        nonlocal got
        while got < n_flood:
            await sub.recv()
            got += 1
            times.append(time.perf_counter())
    r = asyncio.create_task(reader())
    for i in range(n_flood):
        await ws.send('{"op":"publish","topic":"/bench/tp_in","msg":{"data":"xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx"}}')
    try:
        await asyncio.wait_for(r, 20)
    except asyncio.TimeoutError:
        pass
    await ws.close()
    await sub.close()
    rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0
    return (*_p50_p99(rtts), rate, got, n_flood)


def _cpu_jiffies():
    """The machine's CPU time counters (/proc/stat "cpu": user nice system idle iowait irq softirq steal)."""
    with open("/proc/stat") as f:
        return [int(x) for x in f.readline().split()[1:9]]


def _steal_pct(before, after):
    """Percent of the CPU time between two _cpu_jiffies() that the host took (steal)."""
    return 100.0 * (after[7] - before[7]) / max(1, sum(after) - sum(before))


def _p50_p99(rtts):
    """(median, 99th percentile) of sorted round-trip times."""
    return statistics.median(rtts), rtts[int(0.99 * (len(rtts) - 1))]


# ---------------------------------------------------------------------------- the client side
class Pinger:
    """Ping-pong over one roslibpy connection: publish a token on /bench/ping, wait for it on /bench/pong."""

    def __init__(self, ros):
        import roslibpy
        self._roslibpy = roslibpy
        self.pong = threading.Event()
        self.last = None
        roslibpy.Topic(ros, "/bench/pong", "std_msgs/String", queue_length=0).subscribe(self._on_pong)
        self.ping = roslibpy.Topic(ros, "/bench/ping", "std_msgs/String")
        self.ping.advertise()
        self.k = 0

    def _on_pong(self, m):
        self.last = m["data"]
        self.pong.set()

    def ping_pong(self, n):
        """n round trips; returns their times in ms (sorted), leaving out any that was lost (2 s)."""
        rtts = []
        for _ in range(n):
            self.k += 1
            token = f"p{self.k}"
            self.pong.clear()
            t0 = time.perf_counter()
            self.ping.publish(self._roslibpy.Message({"data": token}))
            deadline = t0 + 2.0
            while self.last != token and time.perf_counter() < deadline:
                self.pong.wait(0.5)
                self.pong.clear()
            if self.last == token:
                rtts.append((time.perf_counter() - t0) * 1e3)
        rtts.sort()
        return rtts


class Bench:
    def __init__(self, args):
        self.args = args
        self.procs = []
        self.stack = contextlib.ExitStack()  # the private roscore, stopped after every other process

    def start(self, cmd, ready, env, stderr=subprocess.DEVNULL):
        p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=stderr, text=True,
                             start_new_session=True)
        self.procs.append(p)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                raise RuntimeError(f"{cmd} exited")
            if ready in line:
                threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()  # keep draining
                return p, line
        raise RuntimeError(f"{cmd} not ready")

    def stop_all(self):
        from dandelion.testing.processes import stop_process_group
        for p in reversed(self.procs):
            if p.poll() is None:
                stop_process_group(p, timeout_s=10)
        self.stack.close()

    def run(self):
        import psutil
        import roslibpy
        from dandelion.testing.roscore import private_roscore
        self.stack.enter_context(private_roscore())
        cpu_start = _cpu_jiffies()
        env = dict(os.environ)
        env.pop("ROS_HOSTNAME", None)
        self.start([sys.executable, os.path.abspath(__file__), "--echo-node"], "echo ready", env)
        import tempfile
        bridge_log = self.stack.enter_context(tempfile.TemporaryFile("w+"))
        # The throughput ladder and its unpaced flood measure what the bridge can carry, not its per-client
        # inbound bound (max_inbound_rate_hz, 2000 by default): that one is off here unless --bridge-args sets it.
        bridge, line = self.start([sys.executable, "-m", "unity_bridge", "--port", "0", "--log-level", "info",
                                   "--max-inbound-rate-hz", "0", *shlex.split(self.args.bridge_args)],
                                  "listening on ws://", env, stderr=bridge_log)
        ws_port = int(line.strip().rsplit(":", 1)[1].split()[0])
        proc = psutil.Process(bridge.pid)
        ros = roslibpy.Ros("127.0.0.1", ws_port)
        ros.run(timeout=10)
        res = {}
        bridge_pinger = Pinger(ros)
        ping_pong = bridge_pinger.ping_pong
        ping_pong(70)  # connections up

        # Idle, interleaved in batches with the baselines (bridge_baselines.py) so that all see the same moment
        # of this shared machine: roslibpy against a server that only echoes (the client's floor), the least a
        # rospy bridge can do on this path, and, when the bridge pins itself (cpu_affinity, default auto), that
        # least bridge pinned the same way, so that what pinning gives any rospy bridge is told apart from the
        # rest. Each least bridge gets an echo node of its own on other topics (ROS remappings), so that no
        # target receives, converts and forwards another's pongs.
        baselines = {}
        bridge_cpus = os.sched_getaffinity(bridge.pid)
        res["bridge_cpus"] = ",".join(str(c) for c in sorted(bridge_cpus))
        modes = [("floor", "floor", []), ("least", "least", [])]  # (name, bridge_baselines.py mode, options)
        if bridge_cpus != os.sched_getaffinity(0):
            modes.append(("least_pinned", "least", ["--cpus", res["bridge_cpus"]]))
        echoes = []  # stopped after the idle phase: every echo node streams poses under load
        for name, mode, extra in modes:
            remap = [f"/bench/ping:=/bench/{name}/ping", f"/bench/pong:=/bench/{name}/pong"]
            if mode == "least":
                echoes.append(self.start([sys.executable, os.path.abspath(__file__), "--echo-node",
                                          f"__name:=bench_bridge_echo_{name}", *remap], "echo ready", env)[0])
            p, line = self.start([sys.executable, os.path.join(HERE, "bridge_baselines.py"),
                                  mode, *extra, *remap], "listening on ws://", env)
            c = roslibpy.Ros("127.0.0.1", int(line.strip().rsplit(":", 1)[1]))
            c.run(timeout=10)
            baselines[name] = (p, c, Pinger(c))
            baselines[name][2].ping_pong(70)
        idle = {name: [] for name in ("bridge", *baselines)}
        cpu0 = _cpu_jiffies()
        rounds = 10
        for _ in range(rounds):
            idle["bridge"] += ping_pong(max(1, self.args.pings // rounds))
            for name, (_, _, pinger) in baselines.items():
                idle[name] += pinger.ping_pong(max(1, self.args.pings // rounds))
        for name, rtts in idle.items():
            rtts.sort()
            res[f"{name}_idle"] = _p50_p99(rtts)
        res["p50_idle_ms"], res["p99_idle_ms"] = res["bridge_idle"]
        res["pings_idle"] = len(idle["bridge"])
        res["loadavg_idle"] = os.getloadavg()[0]
        res["steal_idle_pct"] = _steal_pct(cpu0, _cpu_jiffies())
        from dandelion.testing.processes import stop_process_group
        for p, c, _ in baselines.values():
            c.close()
            stop_process_group(p, timeout_s=10)
        for p in echoes:
            stop_process_group(p, timeout_s=10)

        # Under load: 4 x 100 Hz poses from ROS to this client, 90 Hz poses from this client to ROS.
        got = [0]
        for i in range(4):
            roslibpy.Topic(ros, f"/bench/pose{i}", "geometry_msgs/PoseStamped").subscribe(
                lambda m: got.__setitem__(0, got[0] + 1))
        hand = roslibpy.Topic(ros, "/bench/hand", "geometry_msgs/PoseStamped")
        hand.advertise()
        load = roslibpy.Topic(ros, "/bench/load", "std_msgs/Bool")
        load.advertise()
        stop = threading.Event()

        def hand_stream():
            k, t_next = 0, time.perf_counter()
            while not stop.is_set():
                k += 1
                hand.publish(roslibpy.Message({"header": {"seq": k, "frame_id": "Unity"},
                                               "pose": {"position": {"x": 0.001 * k, "y": 0.0, "z": 1.2},
                                                        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}))
                t_next += 1 / 90.0
                time.sleep(max(0.0, t_next - time.perf_counter()))
        th = threading.Thread(target=hand_stream, daemon=True)
        th.start()
        time.sleep(1.0)
        # The client's 90 Hz stream alone (as Unity streams the hand while the bridge sends little back): a
        # client that leaves Nagle on (roslibpy does) holds each frame until the previous one is ACKed.
        ping_pong(50)  # warm-up, as every phase
        rtts = ping_pong(self.args.pings)
        res["p50_stream_ms"], res["p99_stream_ms"] = _p50_p99(rtts)
        for _ in range(5):
            load.publish(roslibpy.Message({"data": True}))
            time.sleep(0.1)
        time.sleep(1.0)
        ping_pong(50)
        g0, t0 = got[0], time.monotonic()
        rtts = ping_pong(self.args.pings)
        res["load_rate_hz"] = (got[0] - g0) / (time.monotonic() - t0)
        stop.set()
        th.join()
        for _ in range(3):
            load.publish(roslibpy.Message({"data": False}))
        res["p50_load_ms"], res["p99_load_ms"] = _p50_p99(rtts)
        time.sleep(0.5)

        # Throughput: a ladder of paced rates, then an unpaced flood (the target is 2x rosbridge_suite's
        # 3,000 msg/s). Every message is tagged "<step>:<i>"; the publisher reports what its reactor actually
        # wrote (and when), the echo node what reached ROS, this client what came back.
        steps = {}  # step -> [received, first_s, last_s, out_of_order, last_i]
        echo_counts = {}

        def on_tp(m):
            now = time.time()
            if m["data"] == "warm":
                return
            k, i = m["data"].split(":")[:2]
            st = steps.setdefault(int(k), [0, now, now, 0, -1])
            st[0] += 1
            st[2] = now
            if int(i) < st[4]:
                st[3] += 1
            st[4] = int(i)
        roslibpy.Topic(ros, "/bench/tp_out", "std_msgs/String", queue_length=1000).subscribe(on_tp)
        roslibpy.Topic(ros, "/bench/tp_stats", "std_msgs/String").subscribe(
            lambda m: echo_counts.update(json.loads(m["data"])))
        # The publisher is another roslibpy client in its own process (twisted runs one reactor thread per
        # process; sharing it with the subscriber would measure roslibpy, not the bridge).
        time.sleep(0.5)
        rates = [float(r) for r in self.args.rates.split(",")] + [0.0]
        pub = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--publisher", str(ws_port),
                                str(self.args.throughput_s), ",".join(map(str, rates))],
                               cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
        self.procs.append(pub)
        out = pub.stdout.readline()  # "warm" once the path is connected, then one line per step
        assert out.startswith("warm"), out
        lines = [pub.stdout.readline().split() for _ in rates]
        pub.wait(30)
        last = None
        while last != (sum(st[0] for st in steps.values()), sum(echo_counts.values())):
            last = (sum(st[0] for st in steps.values()), sum(echo_counts.values()))
            time.sleep(1.5)  # until nothing more arrives (the echo node publishes its counts every 0.5 s)
        ladder = []
        for k, (rate, line) in enumerate(zip(rates, lines)):
            queued, written, early = int(line[2]), int(line[3]), int(line[6])
            w0, w1 = (float(line[4]), float(line[5])) if written else (0.0, 0.0)
            got, r0, r1, ooo, _ = steps.get(k, [0, 0.0, 0.0, 0, -1])
            ladder.append({
                "offered": rate, "queued": queued, "written": written, "early": early,
                "written_rate": written / max(1e-9, w1 - w0) if written > 1 else 0.0,
                "at_ros": echo_counts.get(str(k), 0), "received": got, "out_of_order": ooo,
                # end to end: what came back, over the window from the first write to the last receipt
                "e2e_rate": got / max(1e-9, r1 - w0) if got > 1 else 0.0})
        res["ladder"] = ladder
        lossless = [s for s in ladder if s["offered"] > 0 and s["received"] == s["queued"]]
        best = max(lossless, key=lambda s: s["e2e_rate"]) if lossless else None
        res["throughput_msg_s"] = best["e2e_rate"] if best else 0.0
        res["throughput_offered"] = best["offered"] if best else 0.0
        ros.close()
        time.sleep(1.0)
        import re
        bridge_log.seek(0)
        left = re.findall(r"client (\d+) \((\S+)\) left .*?it had (\d+) frames dropped", bridge_log.read())
        res["bridge_drops"] = f"{len(left)} clients left so far; outbox drops: " + (", ".join(
            f"client {c} ({peer}) {n} frames" for c, peer, n in left if int(n)) or "none")
        import asyncio
        (res["raw_p50_ms"], res["raw_p99_ms"], res["raw_msg_s"], res["raw_recv"],
         res["raw_sent"]) = asyncio.run(raw_client_figures(ws_port, self.args.pings, 20000))
        time.sleep(1.0)

        # Soak: clients come and go.
        res["rss_before_mb"] = proc.memory_info().rss / 2 ** 20
        res["threads_before"] = proc.num_threads()
        res["fds_before"] = proc.num_fds()
        t_end = time.monotonic() + self.args.soak_s
        cycles, peak = 0, res["rss_before_mb"]
        while time.monotonic() < t_end:
            c = roslibpy.Ros("127.0.0.1", ws_port)
            c.run(timeout=10)
            topic = roslibpy.Topic(c, f"/bench/pose{cycles % 4}", "geometry_msgs/PoseStamped")
            topic.subscribe(lambda m: None)
            p = roslibpy.Topic(c, "/bench/hand", "geometry_msgs/PoseStamped")
            p.advertise()
            for k in range(20):
                p.publish(roslibpy.Message({"header": {"frame_id": "soak"}}))
            s = roslibpy.Service(c, f"/bench/soak_svc{cycles % 3}", "std_srvs/Trigger")
            s.advertise(lambda req, resp: True)
            time.sleep(0.2)
            c.close()
            cycles += 1
            if cycles % 10 == 0:
                peak = max(peak, proc.memory_info().rss / 2 ** 20)
        time.sleep(2.0)
        res["rss_after_mb"] = proc.memory_info().rss / 2 ** 20
        res["rss_peak_mb"] = max(peak, res["rss_after_mb"])
        res["threads_after"] = proc.num_threads()
        res["fds_after"] = proc.num_fds()
        res["soak_cycles"] = cycles
        res["loadavg"] = os.getloadavg()
        res["steal_pct"] = _steal_pct(cpu_start, _cpu_jiffies())
        return res


def report(res, args):
    print(f"unity_bridge benchmark (roslibpy client, rospy echo node; soak {args.soak_s:g} s; "
          f"{'bridge options ' + args.bridge_args + '; ' if args.bridge_args else ''}"
          f"load average during the run {res['loadavg'][0]:.1f} on {os.cpu_count()} cores, CPU time stolen by the "
          f"host {res['steal_pct']:.1f} %)")
    rows = [
        ("ping-pong p50 idle", res["p50_idle_ms"], "ms", REFERENCE["p50_idle_ms"], True),
        ("ping-pong p99 idle", res["p99_idle_ms"], "ms", REFERENCE["p99_idle_ms"], True),
        ("ping-pong p50, client stream", res["p50_stream_ms"], "ms", None, True),
        ("ping-pong p99, client stream", res["p99_stream_ms"], "ms", None, True),
        ("ping-pong p50 load", res["p50_load_ms"], "ms", None, True),
        ("ping-pong p99 load", res["p99_load_ms"], "ms", REFERENCE["p99_load_ms"], True),
        ("end-to-end throughput, lossless", res["throughput_msg_s"], "msg/s", REFERENCE["throughput_msg_s"], False),
        ("resident memory before soak", res["rss_before_mb"], "MB", REFERENCE["rss_mb"], True),
        ("resident memory after soak", res["rss_after_mb"], "MB", REFERENCE["rss_mb"], True),
    ]
    for name, v, unit, ref, lower_better in rows:
        v_text = f"{v:10.3f}" if unit == "ms" else f"{v:10.2f}"  # 0.704 ms is not "0.70 ms, worse"
        if ref is None:
            print(f"  {name:30s} {v_text} {unit}")
            continue
        better = ref / v if lower_better else v / ref
        print(f"  {name:30s} {v_text} {unit:6s} reference {ref:g} {unit}: {better:.2f}x "
              f"{'better' if better >= 1 else 'WORSE'}")
    (b50, b99), (f50, f99), (l50, l99) = res["bridge_idle"], res["floor_idle"], res["least_idle"]
    print(f"  idle baselines, interleaved with the bridge's pings (bench/bridge_baselines.py; load {res['loadavg_idle']:.1f}, "
          f"CPU time stolen by the host {res['steal_idle_pct']:.1f} %; unity_bridge runs on CPU {res['bridge_cpus']} "
          f"of {os.cpu_count()}):")
    print(f"    roslibpy against a server that only echoes (no ROS): p50 {f50:.2f} ms, p99 {f99:.2f} ms")
    print(f"    the least rospy bridge (no protocol, no hand-off):   p50 {l50:.2f} ms, p99 {l99:.2f} ms")
    if "least_pinned_idle" in res:
        p50, p99 = res["least_pinned_idle"]
        print(f"    the same, pinned to CPU {res['bridge_cpus']} like unity_bridge: p50 {p50:.2f} ms, p99 {p99:.2f} ms")
        print(f"    unity_bridge over the pinned least bridge: p50 {b50 - p50:+.2f} ms, p99 {b99 - p99:+.2f} ms")
    print(f"    unity_bridge over the least bridge: p50 {b50 - l50:+.2f} ms, p99 {b99 - l99:+.2f} ms")
    print(f"    the reference (rosbridge_suite, another day) is p50 {REFERENCE['p50_idle_ms']:g} / p99 "
          f"{REFERENCE['p99_idle_ms']:g} ms; today the least bridge itself is {l50 / REFERENCE['p50_idle_ms']:.2f}x / "
          f"{l99 / REFERENCE['p99_idle_ms']:.2f}x of it, unity_bridge {b50 / l50:.2f}x / {b99 / l99:.2f}x of the least bridge")
    if res["steal_idle_pct"] > 2.0:
        print(f"    WARNING: the host took {res['steal_idle_pct']:.1f} % of the CPU time during these pings: the idle "
              "figures above measure the host, not the bridge (see the floor); run again when it is quiet")
    print(f"  throughput target 2x reference = {TARGET['throughput_msg_s']:g} msg/s: "
          f"{res['throughput_msg_s'] / TARGET['throughput_msg_s']:.2f} of target (highest lossless end-to-end "
          f"rate of the ladder, offered {res['throughput_offered']:g} msg/s)")
    print("  throughput ladder (offered 0 = unpaced flood; written = frames roslibpy's reactor framed, rate up to its buffer drained;"
          " at ROS = received by the echo node; lost client->ROS / ROS->client):")
    for st in res["ladder"]:
        print(f"    offered {st['offered']:7.0f}  queued {st['queued']:6d}  written {st['written']:6d} at "
              f"{st['written_rate']:7.0f}/s  at ROS {st['at_ros']:6d}  received {st['received']:6d}  "
              f"e2e {st['e2e_rate']:7.0f} msg/s  lost {st['written'] - st['at_ros']}/{st['at_ros'] - st['received']}"
              f"  out of order {st['out_of_order']}  (framed 1 s after the loop {st['early']})")
    print(f"  the bridge's own drop counters (client leave log): {res['bridge_drops']}")
    print(f"  bridge alone (websockets asyncio client instead of roslibpy): ping-pong p50 {res['raw_p50_ms']:.2f} ms, "
          f"p99 {res['raw_p99_ms']:.2f} ms; {res['raw_msg_s']:.0f} msg/s end to end "
          f"({res['raw_recv']} of {res['raw_sent']} received)")
    print(f"  load: {res['load_rate_hz']:.0f} pose msgs/s reached the client (4 x 100 Hz expected); "
          f"{res['pings_idle']} pings per phase")
    print(f"  memory: {res['rss_before_mb']:.1f} -> {res['rss_after_mb']:.1f} MB "
          f"(peak {res['rss_peak_mb']:.1f}, growth {res['rss_after_mb'] - res['rss_before_mb']:+.1f} MB) over "
          f"{res['soak_cycles']} client connect/leave cycles; threads {res['threads_before']} -> {res['threads_after']}, "
          f"open files {res['fds_before']} -> {res['fds_after']}")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--soak-s", type=float, default=600.0)
    p.add_argument("--pings", type=int, default=10000, help="pings per phase (idle, client stream, load) and per idle baseline")
    p.add_argument("--throughput-s", type=float, default=3.0, help="seconds per throughput step")
    p.add_argument("--rates", default="2000,4000,6000,8000,10000,14000",
                   help="paced publisher rates (msg/s) of the throughput ladder; an unpaced flood follows")
    p.add_argument("--bridge-args", default="", help="extra options for the bridge, e.g. \"--tcp-quickack false\"")
    p.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--publisher", nargs=3, help=argparse.SUPPRESS)
    args = p.parse_args(rosgraph.myargv(sys.argv)[1:])  # ROS remappings (name:=value) are rospy's
    if args.publisher:
        publisher(int(args.publisher[0]), float(args.publisher[1]), [float(r) for r in args.publisher[2].split(",")])
        return 0
    if args.echo_node:
        echo_node()
        return 0
    b = Bench(args)
    try:
        res = b.run()
    finally:
        b.stop_all()
    report(res, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
