"""Haptics player timing: onset error = sent - planned (ms) over 1,000 patterns (docs/haptics.md).

Targets (docs/haptics.md "Measured"): p99 under 2 ms for the sent onsets; under 5 ms for the onsets the simulated motor
renders (that part runs only when the software Crazyflie and the crazyflie node are present).

Runs:
  memory  the player's scheduler thread with the in-memory actuator: the scheduler alone, at normal
          priority and elevated (Player(elevate=True), as the haptics node runs it);
  ros     the same through the ROS actuator (VibrationCommand published to /cf<i>/vibration on a
          private roscore, with a subscriber attached), i.e. what the haptics node does;
  sim     the whole chain with the software Crazyflies running: sim_crazyflies (3 drones, 500 Hz
          physics, 100 Hz mocap), the crazyflie node (real cflib over UDP), the haptics node; Contacts
          published from here. Sent = HapticsPlayed's sent - planned; rendered = the first switch-on
          edge of each drone on /sim/vibration - (contact stamp + planned onset). Delays and pulses
          scaled 5x down (rendering needs pulses longer than the deck's 10 ms tick), one sweep each;
          run once per firmware of the software Crazyflies (--firmware): dandelion (the modified
          firmware, vibro.freq applied when the write arrives: what sim.launch runs) and stock (the
          buzzer deck's sound.* params, applied on its 10 ms sound tick, gating below 5 Hz);
For memory and ros the patterns are the 12 of config/haptics.yaml with delays and pulses scaled down
20x, one sweep each (the error of a deadline does not depend on how far ahead it was planned; 1,000
full-length patterns would take 20 minutes). Onsets at rank 0 are due at begin() (sent inside it, or
at once by the elevated scheduler thread) and are reported apart from the later ones (rank >= 1).
Run under `source .ws/devel/setup.bash`.
Never fails on time: prints figures and ratios against the targets.

  hands   two hands at once (config/hands_2.yaml, the ten drones of config/sim/crazyflies_10.yaml): one elevated
          player per hand, as the haptics node runs them, both beginning a contact together, in memory;
Usage: python bench/bench_haptics.py [--patterns N] [--only memory|hands|ros|sim] [--firmware both|dandelion|stock]
"""
import argparse
import contextlib
import dataclasses
import os
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
from dandelion.haptics import (PATTERN_NAMES, Pattern, Player, RecordingActuator, load_config,
                               onset_error_stats, plan_pattern)
from dandelion.testing.processes import exit_on_sigterm, stop_process_group
from dandelion.testing.roscore import private_roscore

TARGET_SENT_P99_MS = 2.0
TARGET_RENDERED_P99_MS = 5.0
PRIORITY = ["normal"]


def bench_plans(scale=0.05, cfg=None):
    cfg = cfg or load_config(os.path.join(ROOT, "config", "haptics.yaml"))
    plans = []
    for name in PATTERN_NAMES:
        p = Pattern.from_name(name)
        plan = plan_pattern(cfg, p.texture, p.direction)
        params = dataclasses.replace(plan.params, delay_s=plan.params.delay_s * scale,
                                     pulse_s=plan.params.pulse_s * scale, repeat=False)
        onsets = tuple(dataclasses.replace(o, onset_s=o.onset_s * scale) for o in plan.onsets)
        plans.append(dataclasses.replace(plan, params=params, onsets=onsets, period_s=plan.period_s * scale))
    return plans


def play(actuator, n_patterns, elevate):
    """Play n patterns one after another through a threaded Player; returns its onset log."""
    plans = bench_plans()
    done = threading.Semaphore(0)
    with Player(actuator, time.monotonic, on_played=lambda r: done.release(), elevate=elevate) as player:
        PRIORITY[0] = player.priority
        for i in range(n_patterns):
            plan = plans[i % len(plans)]
            player.begin(plan)
            done.acquire(timeout=5.0)                       # the first sweep's last onset went out
            time.sleep(plan.params.pulse_s + 0.004)         # let it finish before the next contact
        records = list(player.onset_log)
    return records


def hand_plans(scale=0.05):
    """hand -> the 12 plans (scaled as bench_plans) of config/hands_2.yaml's hands with the ten drones of
    config/sim/crazyflies_10.yaml: five fingertips per hand, the left hand mirrored."""
    from dandelion.config import load_yaml
    from dandelion.hands import load_hands
    from dandelion.haptics import hand_configs, served_from_crazyflies
    cf10 = os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml")
    configs = hand_configs(load_config(os.path.join(ROOT, "config", "haptics.yaml")),
                           load_hands(os.path.join(ROOT, "config", "hands_2.yaml")),
                           served_from_crazyflies(load_yaml(cf10), cf10), cf10)
    return {hand: bench_plans(scale, cfg) for hand, cfg in configs.items()}


def play_hands(actuator, n_patterns, elevate):
    """Both hands at once, one Player each (as the haptics node runs two hands): every contact begins on both
    hands together (the left one a pattern further on), so the two scheduler threads compete; hand -> onset log."""
    plans = hand_plans()
    done = threading.Semaphore(0)
    players = {h: Player(actuator, time.monotonic, on_played=lambda r: done.release(), elevate=elevate).start()
               for h in plans}
    try:
        for i in range(n_patterns):
            longest = 0.0
            for k, (hand, player) in enumerate(players.items()):
                plan = plans[hand][(i + k) % len(plans[hand])]
                player.begin(plan)
                longest = max(longest, plan.params.pulse_s)
            for _ in players:
                done.acquire(timeout=5.0)
            time.sleep(longest + 0.004)
        PRIORITY[0] = next(iter(players.values())).priority
        return {h: list(p.onset_log) for h, p in players.items()}
    finally:
        for p in players.values():
            p.close()


def report(label, records, plans_by_name, target_ms):
    """Figures for the onsets due at begin() (rank 0) and the later ones (rank >= 1)."""
    groups = {"rank 0 (due at begin)": [], "scheduled (rank >= 1)": []}
    for r in records:
        plan = plans_by_name[r.pattern]
        offset_s = next(o.onset_s for o in plan.onsets if o.finger == r.finger)
        groups["scheduled (rank >= 1)" if offset_s > 0 else "rank 0 (due at begin)"].append(r)
    for key, recs in groups.items():
        s = onset_error_stats(recs)
        if not s["n"]:
            continue
        p99 = s["p99_s"] * 1e3
        print(f"  {label:7s} {key:34s} n={s['n']:5d}  median {s['median_s'] * 1e3:7.3f} ms  "
              f"p99 {p99:7.3f} ms  max {s['max_s'] * 1e3:7.3f} ms  p99/target {p99 / target_ms:5.2f}")


def cpu_times():
    """(busy, steal, total) jiffies from /proc/stat, or None off Linux."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None
    idle = v[3] + v[4]
    return sum(v) - idle, v[7] if len(v) > 7 else 0, sum(v)


def cpu_line(t0, t1):
    if t0 is None or t1 is None or t1[2] == t0[2]:
        return ""
    d = [b - a for a, b in zip(t0, t1)]
    return f"CPU busy {100 * d[0] / d[2]:.0f} %, hypervisor steal {100 * d[1] / d[2]:.0f} % during the run"


def load_line():
    try:
        import psutil
        return f"load average {os.getloadavg()[0]:.2f} over {psutil.cpu_count()} cores"
    except Exception:
        return f"load average {os.getloadavg()[0]:.2f}"


def start_roscore():
    """A private roscore this process points at (dandelion.testing.roscore); close() the result to stop it."""
    stack = contextlib.ExitStack()
    stack.enter_context(private_roscore())
    return stack


def run_ros(n):
    core = start_roscore()
    try:
        import rospy
        from dandelion.msg import VibrationCommand
        from dandelion.ros.haptics_node import RosVibrationActuator, vibration_topic
        rospy.init_node("bench_haptics", disable_signals=True)
        received = [0]
        subs = [rospy.Subscriber(vibration_topic(d), VibrationCommand,
                                 lambda m: received.__setitem__(0, received[0] + 1)) for d in ("cf1", "cf2", "cf3")]
        act = RosVibrationActuator(["cf1", "cf2", "cf3"], 5.0)
        deadline = time.monotonic() + 10
        while any(p.get_num_connections() == 0 for p in act.pubs.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        records = play(act, n, elevate=True)
        time.sleep(0.5)
        print(f"  ros: {received[0]} VibrationCommands received by the subscriber")
        for s in subs:
            s.unregister()
        rospy.signal_shutdown("bench done")
        return records
    finally:
        core.close()


def scaled_config(path, scale):
    import yaml
    with open(os.path.join(ROOT, "config", "haptics.yaml")) as f:
        data = yaml.safe_load(f)
    for t in data["textures"].values():
        for k in ("delay_s", "pulse_s", "gap_s"):
            t[k] = round(t[k] * scale, 4)
        t["repeat"] = False
    with open(path, "w") as f:
        yaml.safe_dump(data, f)


def node_starter(procs, logs):
    """node(script, *args): start nodes/<script> in its own process group, output to logs, kept in procs."""
    def node(script, *args):
        p = subprocess.Popen([sys.executable, os.path.join(ROOT, "nodes", script), *args], stdout=logs,
                             stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(p)
        return p
    return node


def leave_ros(subs):
    """Unsubscribe and shut this process's rospy node down (the end of a sim run)."""
    import rospy
    for s in subs:
        s.unregister()
    rospy.signal_shutdown("bench done")


def stop_stack(procs, core, logs):
    """Stop the nodes (newest first, each by its process group), the private roscore, close the log."""
    for p in reversed(procs):
        stop_process_group(p)
    core.close()
    logs.close()


def write_crazyflies_yaml(path, uris, fingers=("index", "middle", "ring")):
    """A crazyflies.yaml for the crazyflie node: the sim's URIs, drone k serving fingers[k]; returns path."""
    import yaml
    with open(path, "w") as f:
        yaml.safe_dump({"crazyflies": [{"id": i + 1, "channel": 80, "initialPosition": [0.3 * i, 0.0, 0.0],
                                        "type": "default", "finger": fingers[i], "uri": uri}
                                       for i, uri in enumerate(uris)]}, f)
    return path


def run_sim(n, firmware, scale=0.2):
    """The whole chain with the software Crazyflies on `firmware`; prints sent and rendered figures."""
    import tempfile
    tmp = tempfile.mkdtemp(prefix="bench-haptics-")
    procs = []
    core = start_roscore()
    logs = open(os.path.join(tmp, "nodes.log"), "w")
    node = node_starter(procs, logs)
    try:
        import rospy
        from dandelion.msg import Contact, DroneHealth, HapticsPlayed, VibrationEdge
        from dandelion.ros import contract
        from dandelion.ros.haptics_node import contact_message
        rospy.init_node("bench_haptics_sim", disable_signals=True)
        node("sim_crazyflies", "__name:=sim_crazyflies", "_base_port:=0", "_ids:=[1, 2, 3]",
             "_mocap_rate_hz:=100", f"_firmware:={firmware}")
        deadline = time.monotonic() + 60
        while not rospy.has_param("/sim_crazyflies/uris"):
            if time.monotonic() > deadline:
                raise RuntimeError(f"sim_crazyflies did not start (log {logs.name})")
            time.sleep(0.1)
        uris = rospy.get_param("/sim_crazyflies/uris")
        cf_yaml = write_crazyflies_yaml(os.path.join(tmp, "crazyflies.yaml"), uris)
        health, actuator, edges, played = {}, {}, [], []
        lock = threading.Lock()

        def on_health(m):
            health[m.name] = m.link_up
            actuator[m.name] = m.vibration_actuator
        subs = [rospy.Subscriber(contract.drone_health_topic(contract.drone_name(i)), DroneHealth, on_health)
                for i in (1, 2, 3)]
        subs.append(rospy.Subscriber(contract.SIM_VIBRATION, VibrationEdge, lambda m: edges.append(
            (m.header.stamp.to_sec(), m.drone, m.on)), queue_size=10000))
        got = threading.Semaphore(0)

        def on_played(m):
            with lock:
                played.append(m)
            got.release()
        subs.append(rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, on_played, queue_size=100))
        node("crazyflie", "__name:=crazyflie", f"_crazyflies_yaml:={cf_yaml}", f"_toc_cache_dir:={tmp}")
        hcfg = os.path.join(tmp, "haptics.yaml")
        scaled_config(hcfg, scale)
        node("haptics", "__name:=haptics", f"_config:={hcfg}")
        pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=10)
        deadline = time.monotonic() + 90
        while not (all(health.get(f"cf{i}") for i in (1, 2, 3)) and pub.get_num_connections() > 0):
            if time.monotonic() > deadline:
                raise RuntimeError(f"crazyflie/haptics nodes not ready: {health} (log {logs.name})")
            time.sleep(0.1)
        time.sleep(1.0)
        load0 = load_line()
        t_cpu = cpu_times()
        for k in range(n):
            pub.publish(contact_message(Contact.BEGIN, Pattern.from_name(PATTERN_NAMES[k % 12])))
            if not got.acquire(timeout=5.0):
                print(f"  sim: no HapticsPlayed for pattern {k}")
                continue
            with lock:
                last = played[-1]
            time.sleep(max(last.planned_onset_s) + 0.6 * scale + 0.03)
        time.sleep(0.5)
        cpu = cpu_line(t_cpu, cpu_times())
        load1 = load_line()
        leave_ros(subs)
    finally:
        stop_stack(procs, core, logs)
    sent = sorted(s_ - p_ for m in played for s_, p_ in zip(m.sent_onset_s, m.planned_onset_s))
    rendered, downstream = [], []
    starts = [m.header.stamp.to_sec() for m in played] + [float("inf")]
    edges.sort()
    for k, m in enumerate(played):
        lo, hi = starts[k] - 0.03, starts[k + 1] - 0.03
        first = {}
        for t, d, on in edges:
            if lo <= t < hi and on and d not in first:
                first[d] = t
        for d, pl, se in zip(m.drones, m.planned_onset_s, m.sent_onset_s):
            if d in first:
                rendered.append(first[d] - (starts[k] + pl))
                downstream.append(first[d] - (starts[k] + se))
    modes = sorted({m.actuator_mode for m in played})
    print(f"  sim, {firmware} firmware (driver: {', '.join(f'{k} {v}' for k, v in sorted(actuator.items()))}; "
          f"HapticsPlayed.actuator_mode {', '.join(modes)}): {len(played)} patterns played, {len(edges)} motor "
          f"edges; {cpu}; {load0} before, {load1} after")
    for label, errs, target in (("sent", sent, TARGET_SENT_P99_MS), ("rendered", rendered, TARGET_RENDERED_P99_MS),
                                ("rendered - sent", downstream, None)):
        if not errs:
            print(f"  sim     {label}: no data")
            continue
        errs.sort()
        q = lambda f: errs[min(len(errs) - 1, int(round(f * (len(errs) - 1))))]  # noqa: E731
        ratio = f"  p99/target {q(0.99) * 1e3 / target:5.2f}" if target else ""
        print(f"  sim {firmware[:5]:5s} {label:28s} n={len(errs):5d}  median {q(0.5) * 1e3:7.3f} ms  "
              f"p99 {q(0.99) * 1e3:7.3f} ms  max {errs[-1] * 1e3:7.3f} ms  min {errs[0] * 1e3:7.3f} ms{ratio}")
    missing = sum(len(m.drones) for m in played) - len(rendered)
    if missing:
        print(f"  sim: {missing} planned onsets without a rendered edge")


def main(argv=None):
    exit_on_sigterm()   # a `timeout` mid-run must still stop the sim, crazyflie and haptics nodes
    ap = argparse.ArgumentParser()
    ap.add_argument("--patterns", type=int, default=1000)
    ap.add_argument("--only", choices=["memory", "hands", "ros", "sim"], default=None)
    ap.add_argument("--firmware", choices=["both", "dandelion", "stock"], default="both",
                    help="the software Crazyflies' firmware for the sim run (both: one run each)")
    args = ap.parse_args(argv)
    plans_by_name = {p.name: p for p in bench_plans()}
    print(f"haptics player onset error (sent - planned), {args.patterns} patterns each; {load_line()}")
    print(f"  target: sent p99 < {TARGET_SENT_P99_MS} ms; rendered (sim) p99 < {TARGET_RENDERED_P99_MS} ms")
    for elevate in (False, True):
        if args.only in ("memory", None):
            t0 = cpu_times()
            recs = play(RecordingActuator(time.monotonic), args.patterns, elevate)
            print(f"  memory, scheduler thread priority: {PRIORITY[0]}; {cpu_line(t0, cpu_times())}")
            report("memory", recs, plans_by_name, TARGET_SENT_P99_MS)
    if args.only in ("hands", None):
        t0 = cpu_times()
        by_hand = play_hands(RecordingActuator(time.monotonic), args.patterns, elevate=True)
        print(f"  two hands at once (five fingers each, one player per hand), scheduler thread priority: "
              f"{PRIORITY[0]}; {cpu_line(t0, cpu_times())}")
        for hand, plans in hand_plans().items():
            report(hand, by_hand[hand], {p.name: p for p in plans}, TARGET_SENT_P99_MS)
    if args.only in (None, "ros"):
        try:
            t0 = cpu_times()
            recs = run_ros(args.patterns)
            print(f"  ros (as the haptics node runs it), scheduler thread priority: {PRIORITY[0]}; "
                  f"{cpu_line(t0, cpu_times())}")
            report("ros", recs, plans_by_name, TARGET_SENT_P99_MS)
        except Exception as exc:      # no ROS here: say so, the memory figures stand
            print(f"  ros: skipped ({exc})")
    if args.only == "sim" and args.firmware != "both":
        run_sim(args.patterns, args.firmware)
    elif args.only in ("sim", None):
        # rospy allows one node per process: each sim run gets its own
        if os.path.exists(os.path.join(ROOT, "nodes", "sim_crazyflies")):
            for fw in ("dandelion", "stock"):
                subprocess.call([sys.executable, os.path.abspath(__file__), "--only", "sim",
                                 "--patterns", str(args.patterns), "--firmware", fw])
        else:
            print("  sim: skipped (no software Crazyflies in this tree)")
    print(f"  finished; {load_line()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
