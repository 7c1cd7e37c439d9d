"""Browser lab benchmark: the page's frame rate in headless Chromium with 10 drones in /dandelion/state at
100 Hz, and a ROS#-style client's ping-pong round trip through the bridge with and without the page
connected. Prints measured figures and ratios; never fails on time.

  1. fps: frames the page's three.js view rendered per second of wall time (window.lab.view.frames), and
     /dandelion/state messages it received per second, over --window-s, with a ROS node publishing a
     10-drone SwarmState at 100 Hz (plus /dandelion/markers at 10 Hz);
     and the CPU the browser used (the page driver and Chromium, from /proc), with the view's software
     cap (10 fps without a GPU), with ?max_fps=60, and with the software cap and Chromium's own compositing
     (in the GPU process, SwiftShader without a GPU) where the tests composite on the CPU;
  2. ping-pong: a websockets client sending ROS#'s frames (binary JSON) publishes /bench/ping, a rospy
     node echoes it on /bench/pong, p50/p99 over --pings, in alternating batches without the page, with
     the page connected (its subscriptions and its 50 Hz hand stream) at each cap, and without it again.
Targets (the issue): >= 30 frames/s; p99 with the page no more than 0.2 ms above without.
Software WebGL (no GPU) renders on the CPU: on a shared 2-core machine the fps mostly measures the load.

Usage: python bench/bench_browser_lab.py [--pings 3000] [--batches 3] [--window-s 10]
(starts its own roscore, publisher/echo node and bridge on free ports, stops them afterwards)
"""
import argparse
import asyncio
import json
import os
import re
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "bridge"))
TARGET = {"fps": 30.0, "p99_rise_ms": 0.2}


def ros_side():
    """The ROS side, in a subprocess: SwarmState with 10 drones at 100 Hz, markers at 10 Hz, ping echo."""
    import rospy
    from std_msgs.msg import String
    from visualization_msgs.msg import Marker, MarkerArray
    from geometry_msgs.msg import Point
    from dandelion.msg import DroneState, SwarmState
    from dandelion.ros import contract
    import math
    rospy.init_node("bench_browser_lab_ros")
    pong = rospy.Publisher("/bench/pong", String, queue_size=100, tcp_nodelay=True)
    rospy.Subscriber("/bench/ping", String, pong.publish, queue_size=100, tcp_nodelay=True)
    state = rospy.Publisher(contract.STATE, SwarmState, queue_size=10)
    markers = rospy.Publisher(contract.MARKERS, MarkerArray, queue_size=2)
    rate, k = rospy.Rate(100), 0
    print("ros side ready", flush=True)
    while not rospy.is_shutdown():
        t = k / 100.0
        m = SwarmState(state="FOLLOW", topology="star", last_event="approach_done", hand_valid=True)
        m.header.stamp = rospy.Time.now()
        m.hand.position.x, m.hand.position.y, m.hand.position.z = -0.5, 0.1 * math.sin(t), 0.7
        m.hand.orientation.w = 1.0
        for i in range(10):
            a = 2 * math.pi * i / 10 + 0.2 * t
            d = DroneState(name=f"cf{i + 1}", id=i + 1, finger=f"f{i}", link_up=True, vibrating=(k // 50 + i) % 3 == 0,
                           vibration_freq_hz=8.0)
            d.position.x, d.position.y, d.position.z = -0.5 + 0.4 * math.cos(a), 0.4 * math.sin(a), 0.9
            d.setpoint = d.position
            d.error.x = 0.01 * math.sin(t + i)
            m.drones.append(d)
        state.publish(m)
        if k % 10 == 0:
            links = Marker(ns="links", type=Marker.LINE_LIST)
            for d in m.drones:
                links.points += [Point(-0.5, 0.0, 0.7), d.position]
            markers.publish(MarkerArray(markers=[links]))
        k += 1
        rate.sleep()


def tree_cpu_s(pid):
    """utime + stime (s) of process ``pid`` and every descendant alive now (/proc), e.g. the page driver and
    the Chromium it started."""
    ticks = os.sysconf("SC_CLK_TCK")
    children = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                f = open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            children.setdefault(int(f[1]), []).append((int(d), (int(f[11]) + int(f[12])) / ticks))
    total, todo = 0.0, [pid]
    try:
        f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        total += (int(f[11]) + int(f[12])) / ticks
    except OSError:
        pass
    while todo:
        for child, cpu in children.get(todo.pop(), ()):
            total += cpu
            todo.append(child)
    return total


async def pings(port, n):
    from websockets.asyncio.client import connect
    ws = await connect(f"ws://127.0.0.1:{port}", compression=None)
    send = lambda f: ws.send(json.dumps(f).encode("ascii"))  # ROS#: ASCII JSON in binary messages
    await send({"op": "subscribe", "id": None, "topic": "/bench/pong", "type": "std_msgs/String"})
    await send({"op": "advertise", "id": None, "topic": "/bench/ping", "type": "std_msgs/String"})
    await asyncio.sleep(1.0)
    rtts = []
    for i in range(n + 50):
        t0 = time.perf_counter()
        await send({"op": "publish", "id": None, "topic": "/bench/ping", "msg": {"data": f"p{i}"}})
        while True:
            try:
                m = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
            except asyncio.TimeoutError:
                break
            if m.get("msg", {}).get("data") == f"p{i}":
                if i >= 50:
                    rtts.append((time.perf_counter() - t0) * 1e3)
                break
    await ws.close()
    rtts.sort()
    return rtts


def pct(rtts, q):
    return rtts[min(len(rtts) - 1, int(q * len(rtts)))] if rtts else float("nan")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pings", type=int, default=3000, help="pings per batch")
    p.add_argument("--batches", type=int, default=3, help="batches per condition (alternating)")
    p.add_argument("--window-s", type=float, default=10.0, help="seconds over which fps is measured")
    p.add_argument("--ros-side", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.ros_side:
        ros_side()
        return 0
    from dandelion.testing.processes import ReadyProcess, free_port
    from lab_page import LabPage
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{free_port()}")
    procs = [ReadyProcess(["roscore", "-p", env["ROS_MASTER_URI"].rsplit(":", 1)[1]], "roscore", None, env, cwd=ROOT)]
    time.sleep(3)
    profile = tempfile.TemporaryDirectory()
    page = None
    views = {}
    try:
        procs.append(ReadyProcess([sys.executable, __file__, "--ros-side"], "ros_side", "ros side ready", env,
                                  cwd=ROOT))
        # The pinger goes back to back (thousands a second), which the bridge's default per-client inbound
        # bound would pace; the question here is what the page costs the other client, so the bound is off.
        bridge = ReadyProcess([sys.executable, "-m", "unity_bridge", "--port", "0", "--max-inbound-rate-hz", "0"],
                              "unity_bridge",
                              "listening on ws://", env, cwd=ROOT)
        procs.append(bridge)
        port = int(re.search(r"ws://[0-9.]+:([0-9]+)", bridge.lines[-1]).group(1))
        # name -> (query, compositing): the view's two caps with the page composited on the CPU (the tests'
        # setting), and the software cap with Chromium's default compositing (SwiftShader in the GPU process).
        caps = {"software cap": ("", "software"), "60 fps": ("?max_fps=60", "software"),
                "software cap, GPU-process compositing": ("", "gpu")}
        results = {"without": [], **{name: [] for name in caps}}

        def open_page(query="", compositing="software"):
            pg = LabPage(profile.name, compositing)
            pg.do("goto", url=f"http://127.0.0.1:{port}/{query}")
            pg.wait_text("connection", "connected")
            pg.do("wait", js="window.lab.panels.lastState === 'FOLLOW'", timeout_s=30)
            return pg

        count = "({f: window.lab.view.frames, t: performance.now(), n: window.lab.panels.errors.get('cf1').length})"
        for name, (query, compositing) in caps.items():
            page = open_page(query, compositing)
            c0, f0 = tree_cpu_s(page.proc.pid), page.do("eval", js=count)
            time.sleep(args.window_s)
            c1, f1 = tree_cpu_s(page.proc.pid), page.do("eval", js=count)
            span_s = (f1["t"] - f0["t"]) / 1e3
            views[name] = {"fps": (f1["f"] - f0["f"]) / span_s,
                           "states_hz": (f1["n"] - f0["n"]) / span_s,   # cf1's error samples: one per state
                           "browser_cores": (c1 - c0) / span_s, "info": page.text("render"),
                           "drones": page.do("eval", js="window.lab.view.drones.size"),
                           "render_ms": page.do("eval", js="window.lab.view.renderMs")}
            page.close()
            page = None
        for b in range(args.batches):
            results["without"] += asyncio.run(pings(port, args.pings))
            for name, (query, compositing) in caps.items():
                page = open_page(query, compositing)
                results[name] += asyncio.run(pings(port, args.pings))
                page.close()
                page = None
        results["without"] += asyncio.run(pings(port, args.pings))
    finally:
        if page is not None:
            page.close()
        for pr in reversed(procs):
            pr.stop()
        profile.cleanup()
    load = os.getloadavg()
    print(f"browser lab benchmark (load average {load[0]:.1f} on {os.cpu_count()} CPUs)")
    for name, v in views.items():
        print(f"  page, {name} ({v['info']}), {v['drones']} drones at 100 Hz: {v['fps']:.1f} frames/s (target >= "
              f"{TARGET['fps']:.0f}; ratio {v['fps'] / TARGET['fps']:.2f}), {v['states_hz']:.0f} states/s received, "
              f"browser CPU {v['browser_cores']:.2f} cores, last render call {v['render_ms']:.1f} ms (CPU side)")
    (n0, v0), *others = views.items()
    for n1, v1 in others:
        print(f"  {n1} / {n0}: browser CPU {v1['browser_cores'] / max(v0['browser_cores'], 1e-9):.2f}, "
              f"frames/s {v1['fps'] / max(v0['fps'], 1e-9):.2f}")
    wo = sorted(results["without"])
    print(f"  ROS#-style ping-pong without the page: p50 {pct(wo, 0.5):.3f} ms, p99 {pct(wo, 0.99):.3f} ms "
          f"({len(wo)} pings)")
    for name in views:
        w = sorted(results[name])
        rise = pct(w, 0.99) - pct(wo, 0.99)
        print(f"  with the page ({name}): p50 {pct(w, 0.5):.3f} ms, p99 {pct(w, 0.99):.3f} ms ({len(w)} pings); "
              f"p99 rise {rise:+.3f} ms (target <= {TARGET['p99_rise_ms']} ms; "
              f"ratio {rise / TARGET['p99_rise_ms']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
