"""Tracking through the whole stack, driven over the bridge as Unity drives it (docs/control.md, "Tracking that
keeps up with the hand", "Through the whole stack, from a Unity scene").

For each tracking mode and topology, one run (or --runs): `sim.launch hand:=false` on its own roscore (the
Unity bridge, hand_relay, the swarm node, the crazyflie node flying software Crazyflies over cflib/UDP,
simulated mocap, haptics, rosbag), and a ROS#-framed websocket client (dandelion.testing.ros_sharp) playing the
scene: the hand on /dandelion/hand at --rate-hz, approaching the object, proximity on, the drones' FOLLOW
awaited over the bridge, then the hand on a circle (--radius-m, --speed-m-s, --laps, ramped in and out over
1 s), proximity off, the hand withdrawn, the swarm back in IDLE. The swarm node's own record of the circle
(/dandelion/state in the session's bag: the hand and drone mocap positions every tick) goes through the
experiment's metrics (dandelion.experiment.metrics.run_metrics): errors drone − (hand + offset) in 3-D and
per axis, lag, peak speeds, smallest drone–hand distance; plus whether the swarm stayed in FOLLOW through the
circle (if not: the states and their events) and the 1-minute load average while it ran. The same drones
are also held against the hand the scene streamed (its script at each tick's stamp), which separates what the
bridge and the relay add to the hand (delay, bunched arrivals) from the controllers' tracking.

Prints figures and the ratio feedforward / paper per topology; never passes or fails on them. Run it niced,
alone (one stack at a time):

    nice -n 5 python bench/bench_tracking_stack.py [--topologies star,ring,tree] [--tracking feedforward,paper]
        [--laps 3] [--speed-m-s 0.25] [--radius-m 0.15] [--rate-hz 100] [--runs 1] [--retry-on-leave 1]
        [--out DIR]

Writes DIR/results.json (every run's figures) and keeps each run's bag and roslaunch log under DIR/<run>/.
"""
import argparse
import glob
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace

import numpy as np

from dandelion.demo import stop
from dandelion.experiment.bag2tables import follow_runlog
from dandelion.experiment.metrics import lag_s, run_metrics
from dandelion.ros import contract
from dandelion.sim import session as sessions
from dandelion.sim.hand import Circle
from dandelion.testing.processes import free_port
from dandelion.testing.ros_sharp import RosSharpClient, Scene

GOAL_MEAN_M, GOAL_LAG_S = 0.03, 0.15    # the tracking goal (docs/control.md)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class LoadSampler:
    """The 1-minute load average once a second, from start() to stop()."""

    def __init__(self):
        self.samples = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.samples.append((time.time(), os.getloadavg()[0]))
            self._stop.wait(1.0)

    def start(self):
        self._t.start()
        return self

    def stop(self):
        self._stop.set()
        self._t.join(timeout=2)

    def between(self, t0, t1):
        v = [x for t, x in self.samples if t0 <= t <= t1] or [x for _, x in self.samples]
        return {"mean": float(np.mean(v)), "max": float(np.max(v))} if v else None


def circle_window(states, t0, t1):
    """The swarm states stamped within [t0, t1] (wall s), whether all are FOLLOW, and the departures from
    FOLLOW within it as (t from t0, state, event)."""
    win = [(t, m) for t, m in states if t0 <= t <= t1]
    left = []
    for (_, a), (t, b) in zip(win, win[1:]):
        if b.state != a.state:
            left.append((round(t - t0, 2), b.state, b.last_event))
    held = bool(win) and all(m.state == "FOLLOW" for _, m in win)
    return win, held, left


def headless_reference(args, topology, tracking, duration_s):
    """The same circle flown by the headless stack (control core + drone model, no ROS, no load), with
    config/swarm.yaml's control sections and the given tracking, seed 0: what the stack adds is the
    difference."""
    import yaml
    from dandelion.core.params import ControlParams
    from dandelion.experiment.response import HandOnCircle
    from dandelion.experiment.stacks import HeadlessStack, SquareConfig
    path = os.path.join(ROOT, "config", "swarm.yaml")
    with open(path) as f:
        params = ControlParams.from_dict(yaml.safe_load(f), path, ignore_unknown_sections=True)
    cfg = SquareConfig(params=params).with_tracking(tracking)
    cfg = replace(cfg, trajectory=HandOnCircle(speed_m_s=args.speed_m_s, radius_m=args.radius_m,
                                               duration_s=duration_s))
    log = HeadlessStack().fly(topology, cfg, 0)
    m = run_metrics(log, max_lag_s=math.pi * args.radius_m / args.speed_m_s)
    return {k: m[k] for k in ("mean_err_3d", "max_err_3d", "lag_s")}


def largest_gaps(times_by_stream, t0, t1):
    """{stream: (largest gap s between consecutive times within [t0, t1], where it ended, s from t0)}."""
    out = {}
    for name, ts in times_by_stream.items():
        ts = np.sort(np.asarray([t for t in ts if t0 <= t <= t1], float))
        if len(ts) >= 2:
            k = int(np.argmax(np.diff(ts)))
            out[name] = (round(float(ts[k + 1] - ts[k]), 3), round(float(ts[k + 1] - t0), 2))
    return out


def fly_one(args, topology, tracking, run_dir):
    """One session; returns the run's figures (dict)."""
    from dandelion.ros.bag_reader import header_stamps, read_bag, stamped_positions    # rosbag only there
    os.makedirs(os.path.join(run_dir, "bag"), exist_ok=True)
    port, bridge_port = free_port(), free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOME=os.path.join(run_dir, "ros"))
    env.pop("ROS_HOSTNAME", None)
    cmd = ["roslaunch", "-p", str(port), "dandelion", "sim.launch", "headless:=true", "hand:=false",
           f"topology:={topology}", f"tracking:={tracking}", "bag:=true", f"bag_dir:={run_dir}/bag",
           "base_port:=0", f"bridge_port:={bridge_port}"]
    log = open(os.path.join(run_dir, "roslaunch.log"), "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    circle = Circle(center=sessions.DEFAULT_OBJECT_M, radius_m=args.radius_m, speed_m_s=args.speed_m_s,
                    laps=args.laps)
    session = sessions.build("circle", follow_timeout_s=90.0, circle=circle)
    load = LoadSampler().start()
    scene = client = None
    out = {"topology": topology, "tracking": tracking, "run_dir": run_dir}
    try:
        client = connect(f"ws://127.0.0.1:{bridge_port}", proc, 90.0)
        client.subscribe(contract.STATE, "dandelion/SwarmState", throttle_rate_ms=20)   # SwarmStateView
        if not client.wait(lambda: _idle_linked(client), 90.0):
            raise RuntimeError("the swarm was not IDLE with every drone linked within 90 s")
        client.advertise(contract.HAND_POSE, "geometry_msgs/PoseStamped")
        client.advertise(contract.PROXIMITY, "std_msgs/Bool")
        time.sleep(1.0)      # the swarm node and hand_relay connect to the bridge's new publishers
        scene = Scene(client, session, rate_hz=args.rate_hz).start()
        deadline = time.monotonic() + session.duration_s + 150.0
        while not (scene.clock.done or scene.error) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        if scene.error:
            raise RuntimeError(f"the scene failed: {scene.error!r}")
        if not scene.clock.done:
            raise RuntimeError(f"the scene's script did not end (state {scene.state()})")
        client.wait(lambda: _state(client) == "IDLE", 60.0)
        out["timed_out_barriers"] = [b.state for b in scene.clock.timed_out]
        t0 = scene.wall_time_of(session.follower_t0_s)
        t1 = scene.wall_time_of(session.follower_t0_s + circle.duration_s)
        poses = [w for w, s in scene.poses if t0 <= w <= t1]
        out["hand_rate_hz"] = (len(poses) - 1) / (poses[-1] - poses[0])
    finally:
        if scene is not None:
            scene.stop.set()
            scene.thread.join(timeout=5)
        if client is not None:
            client.close()
        load.stop()
        stop(proc)
        log.close()
    bags = sorted(glob.glob(os.path.join(run_dir, "bag", "*.bag")))
    if not bags:
        raise RuntimeError(f"no bag in {run_dir}/bag")
    states = read_bag(bags[-1])[0]
    win, held, left = circle_window(states, t0, t1)
    # Which stream stalled, by the stamps each stage puts on: the scene's publishing (the Unity side),
    # hand_relay's receipt of the hand from the bridge (/vicon/hand/hand, stamped on receipt), the simulated
    # mocap of the drones (/vicon/cf<i>/cf<i>), the swarm node's ticks (/dandelion/state).
    drones = [d.name for d in states[-1][1].drones]
    got = header_stamps(bags[-1], [contract.vicon_topic(contract.HAND_SUBJECT)] + [contract.vicon_topic(d) for d in drones])
    streams = {"scene publish": [w for w, _ in scene.poses], **got, "swarm ticks": [t for t, _ in states]}
    out["largest_gap_s"] = largest_gaps(streams, t0, t1)
    # How far behind the scene the bridge delivered the hand to ROS: rosbag's receipt of /dandelion/hand minus
    # the scene's stamp (an upper bound: rosbag's own scheduling is in it).
    pairs = header_stamps(bags[-1], [contract.HAND_POSE], with_receipt=True)[contract.HAND_POSE]
    late = [r - st for st, r in pairs if t0 <= st <= t1]
    out["hand_to_ros_delay_s"] = ({"median": float(np.median(late)), "max": float(np.max(late))} if late else None)
    out.update(follow_held=held, left_follow=left, circle_s=round(t1 - t0, 2), load=load.between(t0, t1),
               state_ticks=len(win))
    runlog = follow_runlog(win)
    if runlog is None:
        out["metrics"] = None
        return out
    period_s = 2 * math.pi * args.radius_m / args.speed_m_s
    m = run_metrics(runlog, max_lag_s=period_s / 2)
    m["follow_s"] = float(runlog.t[-1])
    out["metrics"] = m
    if held:
        # The same drones against the hand the scene sent (/dandelion/hand as the bridge published it, by the
        # scene's stamps, at each tick's stamp) instead of the hand the swarm node had from mocap: what the
        # bridge and the relay add (delay, bunched arrivals).
        stamps = runlog.t + win[0][0]
        sent_t, sent_p = stamped_positions(bags[-1], contract.HAND_POSE)
        order = np.argsort(sent_t, kind="stable")
        scripted = np.column_stack([np.interp(stamps, sent_t[order], sent_p[order, k]) for k in range(3)])
        vs = run_metrics(replace(runlog, hand=scripted), max_lag_s=period_s / 2)
        out["vs_scene_hand"] = {k: vs[k] for k in ("mean_err_3d", "max_err_3d", "lag_s", "min_hand_sep_m")}
        out["vs_scene_hand"]["hand_mocap_minus_scene_m"] = float(np.linalg.norm(runlog.hand - scripted, axis=1).mean())
        # How late the hand reached the swarm node: scene -> bridge -> hand_relay -> swarm node, on this host.
        out["vs_scene_hand"]["hand_delay_s"] = lag_s(stamps, scripted, runlog.hand, max_lag_s=period_s / 2)
    return out


def _state(client):
    m = client.last(contract.STATE)
    return m["state"] if m else ""


def _idle_linked(client):
    m = client.last(contract.STATE)
    return bool(m) and m["state"] == "IDLE" and bool(m["drones"]) and all(d["link_up"] for d in m["drones"])


def connect(url, proc, timeout_s):
    """A ROS# client on the bridge once it listens (the launch takes a while to start it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return RosSharpClient(url, open_timeout_s=5.0)
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError(f"roslaunch exited ({proc.returncode}) before the bridge listened")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the bridge did not listen on {url} within {timeout_s:.0f} s")
            time.sleep(0.5)


def row(r):
    m = r["metrics"]
    load = r["load"] or {"mean": float("nan"), "max": float("nan")}
    v = r.get("vs_scene_hand")
    d = r.get("hand_to_ros_delay_s")
    vs = (f"{v['mean_err_3d']:.3f} / {v['lag_s']:.2f} / {v['hand_mocap_minus_scene_m']:.3f} / {v['hand_delay_s']:.2f}"
          if v else "–") + (f" / {d['median']:.2f}, {d['max']:.2f}" if d else "")
    held = "yes" if r["follow_held"] else "NO: " + "; ".join(f"{t} s {s} ({e})" for t, s, e in r["left_follow"])
    if m is None:
        return (f"| {r['topology']} | {r['tracking']} | – | – | – | – | – | – | – | – | {held} | "
                f"{load['mean']:.1f} / {load['max']:.1f} |")
    return (f"| {r['topology']} | {r['tracking']} | {m['mean_err_3d']:.3f} / {m['max_err_3d']:.3f} / "
            f"{m['peak_err_3d']:.3f} | {m['mean_err_x']:.3f} / {m['mean_err_y']:.3f} / {m['mean_err_z']:.3f} | "
            f"{m['max_err_x']:.3f} / {m['max_err_y']:.3f} / {m['max_err_z']:.3f} | {m['lag_s']:.2f} | "
            f"{m['max_speed']:.2f} / {m['ground_truth']['max_speed']:.2f} / {m['ground_truth']['mean_speed']:.2f} | "
            f"{m['min_hand_sep_m']:.3f} | {vs} | {r['hand_rate_hz']:.0f} | {held} | "
            f"{load['mean']:.1f} / {load['max']:.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--topologies", default="star,ring,tree")
    ap.add_argument("--tracking", default="feedforward,paper")
    ap.add_argument("--laps", type=float, default=3.0)
    ap.add_argument("--speed-m-s", type=float, default=0.25)
    ap.add_argument("--radius-m", type=float, default=0.15)
    ap.add_argument("--rate-hz", type=float, default=100.0, help="the scene's hand pose rate")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--retry-on-leave", type=int, default=1,
                    help="runs that left FOLLOW are flown again up to this many times (both are reported)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    Circle(radius_m=a.radius_m, speed_m_s=a.speed_m_s, laps=a.laps)      # a bad circle fails here, clearly
    out = a.out or tempfile.mkdtemp(prefix="bench-tracking-stack-")
    os.makedirs(out, exist_ok=True)
    results = []
    for tracking in a.tracking.split(","):
        for topology in a.topologies.split(","):
            for k in range(a.runs):
                tries = 0
                while True:
                    run_dir = os.path.join(out, f"{tracking}-{topology}-{k}" + (f"-retry{tries}" if tries else ""))
                    t_start = time.monotonic()
                    try:
                        r = fly_one(a, topology, tracking, run_dir)
                    except RuntimeError as exc:
                        r = {"topology": topology, "tracking": tracking, "run_dir": run_dir, "error": str(exc)}
                    r["wall_s"] = round(time.monotonic() - t_start, 1)
                    results.append(r)
                    print(f"{tracking} {topology} run {k}{' retry %d' % tries if tries else ''}: "
                          f"{json.dumps(_brief(r))}", flush=True)
                    if (r.get("follow_held") or "error" in r) or tries >= a.retry_on_leave:
                        break
                    tries += 1
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump({"parameters": vars(a), "runs": results}, f, indent=2, default=str)
    print(f"\nhand circle r = {a.radius_m} m at {a.speed_m_s} m/s, {a.laps:g} laps, scene at {a.rate_hz:g} Hz over "
          f"the bridge (ROS# framing); {os.cpu_count()} CPUs")
    print("| topology | tracking | 3-D err mean / max / peak (m) | mean err x / y / z (m) | max err x / y / z (m) | "
          "lag (s) | speed: drones peak / hand peak / hand mean (m/s) | min drone–hand (m) | "
          "vs the scene's hand: 3-D mean (m) / lag (s) / mocap hand − scene hand (m) / hand delay (s) / "
          "hand to ROS median, max (s) | hand msgs (Hz) | "
          "FOLLOW held | load mean / max |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        if "error" in r:
            print(f"| {r['topology']} | {r['tracking']} | error: {r['error']} |")
        else:
            print(row(r))
    print(f"\nfeedforward / paper (the first held run of each; goal mean 3-D <= {GOAL_MEAN_M} m, lag <= {GOAL_LAG_S} s):")
    for topology in a.topologies.split(","):
        best = {}
        for tr in ("feedforward", "paper"):
            ok = [r for r in results if r["topology"] == topology and r["tracking"] == tr and r.get("metrics")]
            ok.sort(key=lambda r: not r["follow_held"])
            if ok:
                best[tr] = dict(ok[0]["metrics"], held=ok[0]["follow_held"])
        if len(best) == 2:
            f, p = best["feedforward"], best["paper"]
            print(f"  {topology}: mean 3-D {f['mean_err_3d']:.3f} / {p['mean_err_3d']:.3f} = "
                  f"{f['mean_err_3d'] / p['mean_err_3d']:.2f}; max 3-D {f['max_err_3d'] / p['max_err_3d']:.2f}; "
                  f"lag {f['lag_s']:.2f} / {p['lag_s']:.2f} s; feedforward vs goal: mean "
                  f"{f['mean_err_3d'] / GOAL_MEAN_M:.2f}, lag {f['lag_s'] / GOAL_LAG_S:.2f} of it"
                  + "".join(f" ({tr}: no run held FOLLOW; its longest FOLLOW stretch)" for tr, x in best.items()
                            if not x["held"]))
        else:
            print(f"  {topology}: no pair ({', '.join(best) or 'no run'} measured)")
    print("\nthe same circle headless (control core and drone model, no ROS, seed 0): 3-D mean / max (m), lag (s)")
    duration_s = Circle(radius_m=a.radius_m, speed_m_s=a.speed_m_s, laps=a.laps).duration_s
    for tracking in a.tracking.split(","):
        for topology in a.topologies.split(","):
            h = headless_reference(a, topology, tracking, duration_s)
            print(f"  {topology} {tracking}: {h['mean_err_3d']:.3f} / {h['max_err_3d']:.3f}, lag {h['lag_s']:.2f}")
    print(f"results in {out}/results.json")
    return 0


def _brief(r):
    if "error" in r:
        return {"error": r["error"]}
    m = r["metrics"] or {}
    return {"follow_held": r["follow_held"], "left_follow": r["left_follow"], "load": r["load"],
            "largest_gap_s": r.get("largest_gap_s"), "vs_scene_hand": r.get("vs_scene_hand"),
            "hand_to_ros_delay_s": r.get("hand_to_ros_delay_s"),
            **{k: round(m[k], 4) for k in ("mean_err_3d", "max_err_3d", "lag_s", "min_hand_sep_m") if k in m}}


if __name__ == "__main__":
    sys.exit(main())
