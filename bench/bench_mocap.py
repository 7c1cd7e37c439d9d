"""Mocap node latency: frame -> topic with 12 rigid bodies at 100 and 300 Hz (docs/mocap.md).

Frame -> topic latency of a message = the time a subscriber in another process has it (time.time() in the
callback) - its header.stamp, which the node sets to the host time at which waitForNextFrame() returned in
the worker. It holds the worker -> node pipe, validation, serialisation and rospy's TCP hand-off to the
subscriber; the system's own latency (exposure to delivery) comes on top and is not visible here.

Runs, each with its own node process (this script with --node) on a private roscore, for --seconds:
  mock 100 Hz   the real worker on libmotioncapture's mock backend (it sleeps 10 ms per frame);
  paced 100/300 Hz  a stand-in worker (this script with --paced-worker) that reads the same mock
                connection's rigidBodies every frame but is paced by a clock (the mock cannot go faster
                than 100 Hz), speaking the worker's messages through the same pipe.
Figures: p50/p99/max over every body message, the same for the last body of each frame (what a consumer
that needs the whole frame waits for), frames with all 12 bodies received, the node's own ~stats (host
latency up to publish, frames skipped as stale), and the CPU time (user + system) per frame of the node
process and of its worker: unlike the latencies, that figure hardly depends on what else the machine runs. Target: the last body's p99 under 1 ms, a tenth of the swarm node's 100 Hz control period, so a
frame is on the topics well within the tick it arrived in; ratio = measured / target.
Never fails on time: prints figures and ratios. Run under `source .ws/devel/setup.bash`.

Usage: python bench/bench_mocap.py [--seconds S] [--only mock|paced]
"""
import argparse
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import psutil

HERE = os.path.abspath(__file__)
N_BODIES = 12
NAMES = ["hand"] + [f"cf{i}" for i in range(1, N_BODIES)]
RIGID_BODIES = ";".join(f"{n}({0.1 * i:.1f},{0.05 * i:.2f},1.0,1,0,0,0)" for i, n in enumerate(NAMES))
TARGET_P99_MS = 1.0


def paced_worker(rate_hz: float, spec_json: str) -> int:
    """A worker that reads the mock connection at rate_hz by the clock instead of waitForNextFrame()."""
    from dandelion.mocap import worker
    from dandelion.mocap.source import encode
    spec = json.loads(spec_json)
    worker.die_with_parent(int(spec["parent_pid"]))
    fd = worker.stream_fd()
    mc = worker.connect(spec["type"], spec["options"], fd)
    if mc is None:
        return 1
    period, due = 1.0 / rate_hz, time.monotonic()
    try:
        while True:
            due += period
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                due = time.monotonic()        # fell behind: no burst to catch up
            worker.write(fd, encode(worker.frame_message(time.time(), mc.rigidBodies)))
    except BrokenPipeError:
        return 0


def node(mode: str, rate_hz: float, direct_write: bool) -> None:
    """The mocap node (MocapNode, unchanged) over the real worker or the paced one."""
    import rospy
    from dandelion.mocap.config import MocapConfig
    from dandelion.mocap.source import LibmotioncaptureSource
    from dandelion.ros.mocap_node import MocapNode
    rospy.init_node("mocap")
    cfg = MocapConfig.from_params({"type": "mock", "options": {"rigid_bodies": RIGID_BODIES},
                                   "direct_write": direct_write})
    worker = LibmotioncaptureSource.WORKER if mode == "mock" else (sys.executable, HERE, "--paced-worker", str(rate_hz))
    MocapNode(cfg, LibmotioncaptureSource(cfg.type, cfg.connect_options, cfg.description, worker=worker)).spin()


def pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float("nan")


def measure(mode: str, rate_hz: float, direct_write: bool, seconds: float) -> dict:
    import rospy
    from geometry_msgs.msg import TransformStamped
    from dandelion.ros import contract
    lock = threading.Lock()
    got = []          # (stamp, receive - stamp, name)
    recording = threading.Event()

    def on_msg(m, name):
        now = time.time()
        if recording.is_set():
            with lock:
                got.append((m.header.stamp.to_sec(), now - m.header.stamp.to_sec(), name))

    subs = [rospy.Subscriber(contract.vicon_topic(n), TransformStamped, on_msg, callback_args=n, queue_size=1000,
                             tcp_nodelay=True) for n in NAMES]
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, HERE, "--node", mode, str(rate_hz), str(int(direct_write))], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not all(s.get_num_connections() for s in subs) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)                      # warm-up: connections settled
        node_p = psutil.Process(proc.pid)
        procs = [node_p] + node_p.children(recursive=True)
        cpu0 = [sum(p.cpu_times()[:2]) for p in procs]
        recording.set()
        time.sleep(seconds)
        recording.clear()
        cpu = [sum(p.cpu_times()[:2]) - c for p, c in zip(procs, cpu0)]
        stats = rospy.get_param("/mocap/stats", {})
    finally:
        from dandelion.testing.processes import stop_process_group
        stop_process_group(proc)
        for s in subs:
            s.unregister()
    with lock:
        rows = list(got)
    lat_ms = np.array([r[1] for r in rows]) * 1e3
    by_frame = {}
    for stamp, lat, _ in rows:
        by_frame[stamp] = max(by_frame.get(stamp, 0.0), lat)
    last_ms = np.array(list(by_frame.values())) * 1e3
    complete = sum(1 for stamp in by_frame if sum(1 for r in rows if r[0] == stamp) == N_BODIES) if len(rows) < 200000 else None
    stamps = np.array(sorted(by_frame))
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 1 else 0.0
    return dict(mode=mode + ("" if direct_write else " queued"), rate_hz=rate_hz, measured_rate_hz=rate, frames=len(by_frame), messages=len(rows),
                complete_frames=complete, p50=pct(lat_ms, 50), p99=pct(lat_ms, 99), max=float(lat_ms.max()) if len(lat_ms) else float("nan"),
                last_p50=pct(last_ms, 50), last_p99=pct(last_ms, 99), last_max=float(last_ms.max()) if len(last_ms) else float("nan"),
                node_p50=stats.get("latency_p50_ms"), node_p99=stats.get("latency_p99_ms"),
                stale=stats.get("skipped_stale"),
                node_cpu_us=cpu[0] / max(1, len(by_frame)) * 1e6, worker_cpu_us=sum(cpu[1:]) / max(1, len(by_frame)) * 1e6)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--only", choices=["mock", "paced"])
    ap.add_argument("--node", nargs=3, metavar=("MODE", "RATE_HZ", "DIRECT"), help=argparse.SUPPRESS)
    ap.add_argument("--paced-worker", nargs=2, metavar=("RATE_HZ", "SPEC"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.paced_worker:
        return paced_worker(float(a.paced_worker[0]), a.paced_worker[1])
    if a.node:
        node(a.node[0], float(a.node[1]), a.node[2] == "1")
        return 0
    from dandelion.testing.roscore import private_roscore
    runs = [("mock", 100.0, True), ("paced", 100.0, True), ("paced", 300.0, True),
            ("mock", 100.0, False), ("paced", 300.0, False)]
    runs = [r for r in runs if a.only in (None, r[0])]
    results = []
    with private_roscore():
        import rospy
        rospy.init_node("bench_mocap", disable_signals=True)
        for mode, hz, direct in runs:
            print(f"-- {mode} {hz:g} Hz, {N_BODIES} bodies, direct_write {direct}, {a.seconds:g} s ...", flush=True)
            results.append(measure(mode, hz, direct, a.seconds))
    print(f"\nframe -> topic latency, {N_BODIES} bodies (ms; target last-body p99 <= {TARGET_P99_MS:g} ms)")
    print(f"{'run':<20}{'rate Hz':>9}{'frames':>8}{'complete':>9}{'p50':>8}{'p99':>8}{'max':>8}"
          f"{'last p50':>10}{'last p99':>10}{'last max':>10}{'ratio':>8}{'node p50':>10}{'node p99':>10}{'stale':>7}{'node CPU/frame':>15}{'worker CPU/frame':>17}")
    for r in results:
        print(f"{r['mode'] + ' ' + format(r['rate_hz'], 'g'):<20}{r['measured_rate_hz']:>9.1f}{r['frames']:>8}"
              f"{r['complete_frames']:>9}{r['p50']:>8.3f}{r['p99']:>8.3f}{r['max']:>8.2f}{r['last_p50']:>10.3f}"
              f"{r['last_p99']:>10.3f}{r['last_max']:>10.2f}{r['last_p99'] / TARGET_P99_MS:>8.2f}"
              f"{r['node_p50'] or float('nan'):>10.3f}{r['node_p99'] or float('nan'):>10.3f}{r['stale'] or 0:>7}{r['node_cpu_us']:>12.0f} us{r['worker_cpu_us']:>14.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
