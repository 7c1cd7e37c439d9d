"""How the whole simulated stack scales with the number of drones (figures and ratios; never pass/fail).

For each N in --n (default 3,6,10,20) the bench starts launch/sim.launch on a private roscore with N software
Crazyflies (config/sim/crazyflies_N.yaml where the package ships one, else a file generated into a temp dir by
dandelion.sim.swarm_sizes: 5 drones per radio), one sim and one crazyflie node process per radio, the swarm
node, the haptics node, the Unity bridge and the scripted hand (script `hold`: the hand stays at the object, the
drones follow). Once the swarm reports FOLLOW it measures, over --seconds:
  (a) mocap -> setpoint, in two legs, since the sim node keeps no per-datagram times:
      ROS leg (whole stack): the hand sample's stamp (/vicon/hand/hand) -> the first /cf<i>/cmd_full_state
      stamped at or after it, received by this process (as the crazyflie node receives it); run once per
      --loop-trigger side by side: with the loop on the timer it includes the loop's phase (up to one 10 ms
      tick), on the hand the tick starts when the sample arrives;
      driver leg at the same N and radios: bench_driver.ros_latency (cmd_full_state published -> setpoint
      datagram read by a recording software Crazyflie), run after the stack is stopped;
      their p99s added = the bound reported against the target. Superseded: commands this process saw
      minus setpoints the sims' firmware counted (~stats), and the driver leg's offered minus delivered.
  (b) the swarm node's tick: the pure Supervisor stepped in-process at N drones in FOLLOW
      (bench_swarm_tick.bench; the node itself does not expose its tick time);
  (c) CPU seconds per wall second (/proc/<pid>/stat utime+stime) of the sim processes, the crazyflie nodes,
      the swarm node, the bridge, the haptics node and the scripted hand;
  (d) /dandelion/state to two websocket clients (rosbridge v2, this process): header stamp -> receive, over
      --state-s (default 600); growth = p99 of the last tenth of the window / p99 of the first tenth.
Prints a table with each figure and its ratio to its target, writes --json and plots figure vs N (--plot).

Usage (after `source .ws/devel/setup.bash`):
  python bench/bench_scale.py [--n 3,6,10,20] [--seconds 30] [--state-s 600] [--quick] [--loop-trigger hand,timer]
  --quick: --seconds 10 --state-s 15 --driver-s 3 (a smoke of a few minutes)
  --from-json docs/scaling.json [--plot docs/scaling.png]: the table (and plot) of an earlier run
"""
import argparse
import asyncio
import bisect
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

import bench_driver  # noqa: E402  (bench/ is not a package)
import bench_swarm_tick  # noqa: E402

STATE_RATE_HZ = 100.0
TICK_TARGET_MS = 2.0
SIM_CPU_TARGET = 1.0           # cores, for 10 drones
ROLES = ("sim_crazyflies", "crazyflie", "swarm", "unity_bridge", "haptics", "hand_source")


def latency_target_ms(n):
    """mocap -> setpoint datagram p99: 5 ms at 3 drones, 10 ms at 10 (and, for the plot, above)."""
    return 5.0 if n <= 3 else 10.0


def config_for(n, tmp):
    """The shipped config/sim/crazyflies_N.yaml when it serves the one default hand, else one generated for it
    (config/sim/crazyflies_10.yaml is the two-hand file: this bench scripts one hand, so every drone serves it)."""
    shipped = os.path.join(ROOT, "config", "sim", f"crazyflies_{n}.yaml")
    if os.path.exists(shipped):
        from dandelion.drivers.config import load_crazyflies
        if not any(c.hand for c in load_crazyflies(shipped).crazyflies):
            return shipped, "shipped"
    from dandelion.sim.swarm_sizes import write_crazyflies
    return write_crazyflies(n, tmp), "generated"


# ---- (c) CPU from /proc ---------------------------------------------------------------------------------------
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid):
    """utime + stime of a process (s), None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            s = f.read()
    except OSError:
        return None
    rest = s[s.rindex(")") + 2:].split()       # rest[0] is field 3 (state); utime, stime are fields 14, 15
    return (int(rest[11]) + int(rest[12])) / CLK_TCK


def node_pids(root_pid):
    """{role: [pid]} of the launch's node processes, by the executable each runs."""
    import psutil
    out = {r: [] for r in ROLES}
    for p in psutil.Process(root_pid).children(recursive=True):
        try:
            args = p.cmdline()
        except psutil.Error:
            continue
        names = {os.path.basename(a) for a in args[:3]}
        for r in ROLES:
            if r in names:
                out[r].append(p.pid)
                break
    return out


def cpu_snapshot(pids):
    return {r: sum(cpu_s(p) or 0.0 for p in ps) for r, ps in pids.items()}


# ---- (d) /dandelion/state over the bridge ---------------------------------------------------------------------
async def _state_client(port, topic, seconds, out):
    from websockets.asyncio.client import connect
    async with connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None) as ws:
        await ws.send(json.dumps({"op": "subscribe", "topic": topic, "type": "dandelion/SwarmState"}))
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            now = time.time()
            m = json.loads(raw)
            if m.get("op") == "publish":
                st = m["msg"]["header"]["stamp"]
                out.append((now, (now - (st["secs"] + st["nsecs"] * 1e-9)) * 1e3))


def state_clients(port, topic, seconds, n_clients=2):
    """Start n websocket clients in a thread; returns (thread, [samples per client])."""
    outs = [[] for _ in range(n_clients)]

    def run():
        async def both():
            await asyncio.gather(*(_state_client(port, topic, seconds, o) for o in outs))
        asyncio.run(both())
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, outs


def state_figures(outs, seconds):
    lat = [x for o in outs for _, x in o]
    tenth = []
    for o in outs:
        if len(o) >= 20:
            k = max(1, len(o) // 10)
            tenth.append((pct([x for _, x in o[:k]], 99), pct([x for _, x in o[-k:]], 99)))
    first = max((a for a, _ in tenth), default=float("nan"))
    last = max((b for _, b in tenth), default=float("nan"))
    return {"p50_ms": pct(lat, 50), "p99_ms": pct(lat, 99), "max_ms": max(lat) if lat else float("nan"),
            "rate_hz": [len(o) / seconds for o in outs], "p99_first_tenth_ms": first, "p99_last_tenth_ms": last,
            "growth": last / first if first and first == first else float("nan")}


pct = bench_driver.pct


# ---- one N ------------------------------------------------------------------------------------------------------
def wait_for(cond, timeout_s, what, log):
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise RuntimeError(f"{what} within {timeout_s:.0f} s; see {log}")
        time.sleep(0.2)


def stack_case(master, n, seconds, state_s, tmp, trigger="hand", follow_timeout_s=90.0):
    import rospy
    from geometry_msgs.msg import TransformStamped
    from std_srvs.srv import Trigger
    from dandelion.drivers.config import load_crazyflies
    from dandelion.msg import DroneCommand, SwarmState
    from dandelion.ros import contract
    from dandelion.testing.processes import stop_process_group
    path, origin = config_for(n, tmp)
    cfg = load_crazyflies(path)
    n_radios = len(cfg.radios)
    log = os.path.join(master.logdir, f"stack{n}_{trigger}.out")
    before = set(rospy.get_param_names())
    launch = subprocess.Popen(
        ["roslaunch", "dandelion", "sim.launch", f"crazyflies_yaml:={path}", f"n_radios:={n_radios}",
         "bridge_port:=0", "base_port:=0", "bag:=false", "script:=hold", "headless:=true",
         f"loop_trigger:={trigger}"],
        env=master.env, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
    subs = []
    try:
        last = {}
        subs.append(rospy.Subscriber(contract.STATE, SwarmState,
                                     lambda m: last.__setitem__("state", m.state), queue_size=1))
        wait_for(lambda: rospy.has_param("/unity_bridge/bound_port"), 120, "the bridge did not come up", log)
        port = int(rospy.get_param("/unity_bridge/bound_port"))
        # Past what the machine carries the swarm never follows (stale mocap, link watchdogs: it lands);
        # the window is then measured as it is, and the result says so.
        end = time.monotonic() + follow_timeout_s
        while last.get("state") != "FOLLOW" and time.monotonic() < end:
            time.sleep(0.2)
        reached = last.get("state") == "FOLLOW"
        hand, cmds = [], {i: [] for i in range(n)}
        recording = threading.Event()

        def on_hand(m):
            if recording.is_set():
                hand.append(m.header.stamp.to_sec())

        def on_cmd(m, i):
            if recording.is_set():
                cmds[i].append((m.header.stamp.to_sec(), time.time()))
        subs.append(rospy.Subscriber(contract.vicon_topic("hand"), TransformStamped, on_hand, queue_size=100,
                                     tcp_nodelay=True))
        for i, c in enumerate(cfg.crazyflies):
            subs.append(rospy.Subscriber(contract.drone_cmd_topic(c.id), DroneCommand, on_cmd, callback_args=i,
                                         queue_size=100, tcp_nodelay=True))
        radios = [None] if n_radios == 1 else list(range(n_radios))
        stats = [rospy.ServiceProxy(contract.sim_stats_service(r), Trigger) for r in radios]

        def delivered():
            return sum(d["setpoints"] for s in stats for d in json.loads(s().message).values())
        time.sleep(1.0)                    # subscriptions connected
        pids = node_pids(launch.pid)
        th, outs = state_clients(port, contract.STATE, max(state_s, seconds))
        time.sleep(0.5)
        d0, c0, t0, l0 = delivered(), cpu_snapshot(pids), time.monotonic(), os.getloadavg()[0]
        recording.set()
        time.sleep(seconds)
        recording.clear()
        d1, c1, t1 = delivered(), cpu_snapshot(pids), time.monotonic()
        followed = last.get("state")
        th.join(max(state_s, seconds) + 30)
        load = [l0, os.getloadavg()[0]]
    finally:
        for s in subs:
            s.unregister()
        stop_process_group(launch, 30)
        # the launch's params would configure the driver leg's nodes of the same names: drop them
        for name in set(rospy.get_param_names()) - before:
            try:
                rospy.delete_param(name)
            except KeyError:
                pass
    lat = []
    for i in range(n):
        if not cmds[i]:
            continue
        st = [s for s, _ in cmds[i]]
        for h in hand:
            j = bisect.bisect_left(st, h)
            if j < len(st):
                lat.append((cmds[i][j][1] - h) * 1e3)
    published = sum(len(v) for v in cmds.values())
    wall = t1 - t0
    return {"n": n, "loop_trigger": trigger, "config": origin, "n_radios": n_radios, "seconds": wall,
            "reached_follow": reached,
            "state_at_end": followed,
            "loadavg": load, "hand_samples": len(hand),
            "ros_leg_ms": {"p50": pct(lat, 50), "p99": pct(lat, 99), "count": len(lat)},
            "commands_seen": published, "setpoints_delivered": d1 - d0,
            "superseded_stack": max(0, published - (d1 - d0)),
            "cpu_cores": {r: (c1[r] - c0[r]) / wall for r in ROLES},
            "processes": {r: len(p) for r, p in pids.items()},
            "state": state_figures(outs, max(state_s, seconds))}


def driver_leg(master, n, n_radios, seconds):
    try:
        r = bench_driver.ros_latency(master, n, seconds, n_radios=n_radios)
    except (AssertionError, RuntimeError) as e:      # e.g. drones that do not connect on a saturated machine
        print(f"  N={n}: driver leg failed: {e}", flush=True)
        nan = float("nan")
        return {"p50": nan, "p99": nan, "count": 0, "offered": 0, "superseded": 0, "error": str(e)}
    sp = r["setpoint_ms"]
    return {"p50": pct(sp, 50), "p99": pct(sp, 99), "count": len(sp), "offered": r["offered"],
            "superseded": r["offered"] - len(sp)}


def tick_p99_ms(n):
    c = bench_swarm_tick.bench(n, bench_swarm_tick.SwarmState.FOLLOW)
    return float(np.percentile(c, 99) * 1e3), float(np.median(c) * 1e3)


# ---- report ----------------------------------------------------------------------------------------------------
def table(results):
    rows = []
    for r in results:
        n = f"{r['n']} ({r.get('loop_trigger', 'timer')})"
        tgt = latency_target_ms(r["n"])
        bound = r["ros_leg_ms"]["p99"] + r["driver_leg_ms"]["p99"]
        cpu = r["cpu_cores"]
        sim_target = SIM_CPU_TARGET * r["n"] / 10.0
        rows += [
            (n, "mocap -> cmd_full_state (whole stack) p50/p99 ms",
             f"{r['ros_leg_ms']['p50']:.2f} / {r['ros_leg_ms']['p99']:.2f}", ""),
            (n, "cmd_full_state -> setpoint datagram (driver leg) p50/p99 ms",
             f"{r['driver_leg_ms']['p50']:.2f} / {r['driver_leg_ms']['p99']:.2f}", ""),
            (n, f"mocap -> datagram p99 bound (sum) vs {tgt:.0f} ms", f"{bound:.2f}", f"{bound / tgt:.2f}"),
            (n, "superseded: stack (seen - delivered) / driver leg (of offered)",
             f"{r['superseded_stack']} of {r['commands_seen']} / {r['driver_leg_ms']['superseded']} of "
             f"{r['driver_leg_ms']['offered']}", ""),
            (n, f"swarm tick p50/p99 ms (Supervisor in-process) vs {TICK_TARGET_MS:.0f} ms",
             f"{r['tick_p50_ms']:.3f} / {r['tick_p99_ms']:.3f}",
             f"{r['tick_p99_ms'] / TICK_TARGET_MS:.2f}"),
            (n, f"sim CPU cores ({r['processes']['sim_crazyflies']} proc) vs {sim_target:.2f} (1 per 10 drones)",
             f"{cpu['sim_crazyflies']:.2f}", f"{cpu['sim_crazyflies'] / sim_target:.2f}"),
            (n, f"crazyflie nodes CPU cores ({r['processes']['crazyflie']} proc)", f"{cpu['crazyflie']:.2f}", ""),
            (n, "swarm / bridge / haptics / hand CPU cores",
             f"{cpu['swarm']:.2f} / {cpu['unity_bridge']:.2f} / {cpu['haptics']:.2f} / {cpu['hand_source']:.2f}", ""),
            (n, "stack CPU cores in total (of 2)", f"{sum(cpu.values()):.2f}", f"{sum(cpu.values()) / 2:.2f}"),
            (n, "SwarmState to 2 ws clients p50/p99 ms; rate Hz",
             f"{r['state']['p50_ms']:.2f} / {r['state']['p99_ms']:.2f}; "
             f"{' '.join(f'{x:.0f}' for x in r['state']['rate_hz'])}",
             f"{min(r['state']['rate_hz']) / STATE_RATE_HZ:.2f}"),
            (n, "SwarmState p99 growth (last / first tenth)", f"{r['state']['growth']:.2f}", ""),
            (n, "swarm reached FOLLOW / state at the end of the window",
             f"{r['reached_follow']} / {r['state_at_end']}", ""),
            (n, "load average (start, end of window)", " ".join(f"{x:.1f}" for x in r["loadavg"]), ""),
        ]
    print("| N | figure | measured | ratio to target |")
    print("|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(str(x) for x in row) + " |")


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    triggers = list(dict.fromkeys(r.get("loop_trigger", "timer") for r in results))
    every = results
    results = [r for r in every if r.get("loop_trigger", "timer") == triggers[0]]
    ns = [r["n"] for r in results]
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    a = ax[0][0]
    for t in triggers[1:]:
        other = [r for r in every if r.get("loop_trigger", "timer") == t]
        a.plot([r["n"] for r in other], [r["ros_leg_ms"]["p99"] for r in other], "x:",
               label=f"mocap -> cmd (stack), loop on the {t}")
    a.plot(ns, [r["ros_leg_ms"]["p99"] for r in results], "o-", label=f"mocap -> cmd (stack), loop on the {triggers[0]}")
    a.plot(ns, [r["driver_leg_ms"]["p99"] for r in results], "s-", label="cmd -> datagram (driver)")
    a.plot(ns, [r["ros_leg_ms"]["p99"] + r["driver_leg_ms"]["p99"] for r in results], "^-", label="sum")
    a.plot(ns, [latency_target_ms(n) for n in ns], "k--", label="target")
    a.set_title("mocap -> setpoint p99 (ms)")
    a.set_yscale("log")
    a.legend(fontsize=7)
    a = ax[0][1]
    a.plot(ns, [r["tick_p99_ms"] for r in results], "o-", label="Supervisor tick p99")
    a.axhline(TICK_TARGET_MS, color="k", ls="--", label="target")
    a.plot(ns, [r["tick_p50_ms"] for r in results], "s-", label="median")
    a.set_title("swarm tick (ms)")
    a.set_yscale("log")
    a.legend(fontsize=7)
    a = ax[1][0]
    for role in ROLES:
        a.plot(ns, [r["cpu_cores"][role] for r in results], "o-", label=role)
    a.plot(ns, [sum(r["cpu_cores"].values()) for r in results], "k^-", label="total")
    a.axhline(2.0, color="r", ls=":", label="2 cores")
    a.set_title("CPU (cores)")
    a.legend(fontsize=7)
    a = ax[1][1]
    a.plot(ns, [r["state"]["p99_ms"] for r in results], "o-", label="p99")
    a.plot(ns, [r["state"]["p50_ms"] for r in results], "s-", label="p50")
    a.set_title("SwarmState to 2 ws clients (ms)")
    a.set_yscale("log")
    a.legend(fontsize=7)
    for a in ax.flat:
        a.set_xlabel("drones")
        a.set_xticks(ns)
        a.grid(alpha=0.3)
    fig.suptitle(f"dandelion scaling, {os.cpu_count()} cores, load avg "
                 f"{np.mean([x for r in results for x in r['loadavg']]):.1f} during the runs")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv=None):
    import logging
    from dandelion.testing.processes import exit_on_sigterm
    exit_on_sigterm()
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("cflib").setLevel(logging.CRITICAL)
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", default="3,6,10,20", help="drone counts, comma separated")
    ap.add_argument("--seconds", type=float, default=30.0, help="measurement window with the drones following")
    ap.add_argument("--state-s", type=float, default=600.0, help="how long the two bridge clients listen")
    ap.add_argument("--driver-s", type=float, default=10.0, help="driver leg (bench_driver.ros_latency) seconds")
    ap.add_argument("--quick", action="store_true", help="--seconds 10 --state-s 15 --driver-s 3")
    ap.add_argument("--loop-trigger", default="hand,timer",
                    help="the swarm loop's trigger(s), side by side per N: hand (a tick on each hand sample, the "
                         "default) and/or timer (a tick every period, the paper's loop)")
    ap.add_argument("--json", default=os.path.join(tempfile.gettempdir(), "dandelion_scale.json"))
    ap.add_argument("--plot", default="", help="PNG path for the figure-vs-N plot (docs/scaling.png)")
    ap.add_argument("--from-json", default="", help="print the table (and --plot) of an earlier run's JSON")
    a = ap.parse_args(argv)
    if a.from_json:
        with open(a.from_json) as f:
            results = json.load(f)
        table(results)
        if a.plot:
            plot(results, a.plot)
        return 0
    if a.quick:
        a.seconds, a.state_s, a.driver_s = 10.0, 15.0, 3.0
    ns = [int(x) for x in a.n.split(",") if x.strip()]
    triggers = [t.strip() for t in a.loop_trigger.split(",") if t.strip()]
    for t in triggers:
        if t not in ("hand", "timer"):
            raise SystemExit(f"--loop-trigger: unknown trigger {t!r} (hand, timer)")
    print(f"scaling: N = {ns}, window {a.seconds:.0f} s, state clients {max(a.state_s, a.seconds):.0f} s, driver "
          f"leg {a.driver_s:.0f} s; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}", flush=True)
    tmp = tempfile.mkdtemp(prefix="bench-scale-")
    master = bench_driver.RosMaster()
    results = []
    try:
        for n in ns:
            per_n = []
            for trigger in triggers:
                r = stack_case(master, n, a.seconds, a.state_s, tmp, trigger)
                print(f"  N={n}, loop on the {trigger}: stack leg p50/p99 {r['ros_leg_ms']['p50']:.2f} / "
                      f"{r['ros_leg_ms']['p99']:.2f} ms ({r['n_radios']} radios, reached FOLLOW "
                      f"{r['reached_follow']}, state at the end {r['state_at_end']}, load {r['loadavg'][1]:.1f})",
                      flush=True)
                per_n.append(r)
            leg = driver_leg(master, n, per_n[0]["n_radios"], a.driver_s)     # the same for every trigger
            tick = tick_p99_ms(n)
            for r in per_n:
                r["driver_leg_ms"] = leg
                r["tick_p99_ms"], r["tick_p50_ms"] = tick
            print(f"  N={n}: driver leg p99 {leg['p99']:.2f} ms", flush=True)
            results += per_n
    finally:
        master.close()
    table(results)
    with open(a.json, "w") as f:
        json.dump(results, f, indent=1)
    print(f"json: {a.json}")
    if a.plot:
        plot(results, a.plot)
        print(f"plot: {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
