"""Felt onset - visual contact time, end to end, per texture, with and without each compensation (docs/haptics.md).

The whole stack on a private roscore: sim_crazyflies (3 drones, modified firmware, the vibromotor model), the
crazyflie node (real cflib over UDP), the haptics node, the Unity bridge; the contact frames go over the bridge
from a websocket client here, as Unity sends them. What is felt comes back on /sim/felt (the motor crossing 50 %
of rated speed).

Runs (one stack each; the crazyflie node's ~vibration_kick_ms / ~vibration_brake_ms set the firmware):
  plain      no kick, no brake, real BEGINs only
  kick       40 ms kick + 40 ms brake (the defaults), real BEGINs only
  predicted  kick + brake, and a predicted BEGIN (time_to_contact_s = --ahead, default 0.2 s) that far before
             the real BEGIN; the visual contact time is when the real BEGIN is sent
  pred-nokick  prediction without kick / brake
Per contact and finger: onset error = felt onset - (visual contact + the pattern's designed onset for the finger);
direction error = (felt onset - the pattern's first felt onset) - designed onset difference; offset = END sent ->
felt stop, for motors felt when END was sent (END goes out 50 ms before the last finger's pulse ends).
Goals (printed as ratios): predicted onset in [-15, +50] ms for 99 %; unpredicted onset p99 <= the motor's own
rise time to 50 % + 10 ms (against the rated-voltage rise, and per texture against the motor model's own rise
under that texture's drive: its 100 Hz switching never gives the motor the full voltage for long); offset p99
<= 50 ms; direction errors within 10 ms.
Never fails on time: prints figures. Run under `source .ws/devel/setup.bash`.

Usage: python bench/bench_felt.py [--contacts N] [--only plain,kick,predicted,pred-nokick] [--ahead 0.2]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from bench_haptics import (cpu_line, cpu_times, leave_ros, load_line, node_starter, start_roscore,  # noqa: E402
                           stop_stack, write_crazyflies_yaml)
from dandelion.haptics import PATTERN_NAMES, Pattern, load_config, plan_pattern  # noqa: E402
from dandelion.sim.vibromotor import load_vibromotors, square_wave_response  # noqa: E402
from dandelion.testing.processes import exit_on_sigterm  # noqa: E402

_TEX = load_config(os.path.join(ROOT, "config", "haptics.yaml")).textures
TEXTURES = {t.value[0].upper(): (f"{t.value} {p.freq_hz:g} Hz", p.freq_hz) for t, p in _TEX.items()}   # S, E, R
RUNS = {"plain": (0, 0, False), "kick": (40, 40, False), "predicted": (40, 40, True), "pred-nokick": (0, 0, True)}
DRONES = ("cf1", "cf2", "cf3")
FINGERS = ("index", "middle", "ring")


def quantiles(xs):
    xs = sorted(xs)
    q = lambda f: xs[min(len(xs) - 1, int(round(f * (len(xs) - 1))))]  # noqa: E731
    return q(0.01), q(0.5), q(0.99), xs[0], xs[-1]


def send(ws, event, p=None, ahead=0.0):
    """One Contact frame over the bridge, as Unity sends it; returns the ROS time it went out."""
    import rospy
    from dandelion.ros import contract
    msg = {"event": event, "time_to_contact_s": ahead}
    if p is not None:
        msg.update(surface=p.texture.value, direction=p.direction.value)
    ws.send(json.dumps({"op": "publish", "topic": contract.CONTACT, "msg": msg}))
    return rospy.Time.now().to_sec()


def play(ws, cfg, name, predict, ahead_s):
    """(pattern, visual contact time, END time, designed onsets by drone) of one contact."""
    p = Pattern.from_name(name)
    plan = plan_pattern(cfg, p.texture, p.direction)
    design = {o.drone: o.onset_s for o in plan.onsets}
    if predict:
        send(ws, 0, p, ahead_s)
        time.sleep(ahead_s)
    t_vis = send(ws, 0, p)
    time.sleep(max(design.values()) + plan.params.pulse_s - 0.05)   # near the end of the last finger's pulse
    t_end = send(ws, 1)
    time.sleep(0.6)                                                 # every motor stopped and felt so
    return p.name, t_vis, t_end, design


def run(label, kick_ms, brake_ms, predict, n, ahead_s):
    tmp = tempfile.mkdtemp(prefix="bench-felt-")
    procs = []
    core = start_roscore()
    logs = open(os.path.join(tmp, "nodes.log"), "w")

    node = node_starter(procs, logs)
    cfg = load_config(os.path.join(ROOT, "config", "haptics.yaml"))
    contacts = []        # (pattern, t_visual, t_end, designed onsets by drone)
    felt = []
    lock = threading.Lock()
    try:
        import rospy
        from websockets.sync.client import connect
        from dandelion.msg import DroneHealth, VibrationEdge
        from dandelion.ros import contract
        rospy.init_node("bench_felt", disable_signals=True)
        node("sim_crazyflies", "__name:=sim_crazyflies", "_base_port:=0", "_ids:=[1, 2, 3]", "_mocap_rate_hz:=50",
             "_firmware:=dandelion")
        node("unity_bridge", "__name:=unity_bridge", "_port:=0")
        deadline = time.monotonic() + 60
        while not (rospy.has_param("/sim_crazyflies/uris") and rospy.has_param("/unity_bridge/bound_port")):
            if time.monotonic() > deadline:
                raise RuntimeError(f"sim or bridge did not start (log {logs.name})")
            time.sleep(0.1)
        uris = rospy.get_param("/sim_crazyflies/uris")
        cf_yaml = write_crazyflies_yaml(os.path.join(tmp, "crazyflies.yaml"), uris, FINGERS)
        health = {}
        subs = [rospy.Subscriber(contract.drone_health_topic(d), DroneHealth, lambda m: health.__setitem__(m.name, m.link_up))
                for d in DRONES]

        def on_felt(m):
            with lock:
                felt.append((m.header.stamp.to_sec(), m.drone, m.on))
        subs.append(rospy.Subscriber(contract.SIM_FELT, VibrationEdge, on_felt, queue_size=10000))
        node("crazyflie", "__name:=crazyflie", f"_crazyflies_yaml:={cf_yaml}", f"_toc_cache_dir:={tmp}",
             f"_vibration_kick_ms:={kick_ms}", f"_vibration_brake_ms:={brake_ms}")
        node("haptics", "__name:=haptics")
        deadline = time.monotonic() + 90
        while not all(health.get(d) for d in DRONES):
            if time.monotonic() > deadline:
                raise RuntimeError(f"crazyflie node not ready: {health} (log {logs.name})")
            time.sleep(0.1)
        with connect(f"ws://127.0.0.1:{rospy.get_param('/unity_bridge/bound_port')}", compression=None) as ws:
            ws.send(json.dumps({"op": "advertise", "topic": contract.CONTACT, "type": "dandelion/Contact"}))
            time.sleep(2.0)
            load0, t_cpu = load_line(), cpu_times()
            for k in range(n):
                contacts.append(play(ws, cfg, PATTERN_NAMES[k % 12], predict, ahead_s))
            time.sleep(0.5)
            cpu, load1 = cpu_line(t_cpu, cpu_times()), load_line()
        leave_ros(subs)
    finally:
        stop_stack(procs, core, logs)
    felt.sort()
    onset = {t: [] for t in "SER"}
    direction, offset = [], []
    missing = 0
    for name, t_vis, t_end, design in contacts:
        lo = t_vis - (ahead_s + 0.05 if predict else 0.0)
        first, stop = {}, {}
        for t, d, on in felt:
            if on and lo <= t < t_end and d not in first:
                first[d] = t
        for d in DRONES:
            if d not in first:
                missing += 1
                continue
            onset[name[0]].append(first[d] - (t_vis + design[d]))
        if len(first) == 3:
            t0 = min(first.values())
            d0 = min(first, key=first.get)
            direction += [(first[d] - t0) - (design[d] - design[d0]) for d in DRONES]
        for d in DRONES:
            state = False
            for t, dd, on in felt:
                if dd != d or t > t_end:
                    continue
                state = on
            if state:
                offs = [t for t, dd, on in felt if dd == d and not on and t >= t_end]
                if offs:
                    offset.append(offs[0] - t_end)
    print(f"  {label}: kick {kick_ms} ms, brake {brake_ms} ms, prediction {'%.2f s' % ahead_s if predict else 'none'}; "
          f"{len(contacts)} contacts, {len(felt)} felt edges, {missing} finger onsets never felt; {cpu}; "
          f"{load0} before, {load1} after")
    return onset, direction, offset


def main(argv=None):
    exit_on_sigterm()
    ap = argparse.ArgumentParser()
    ap.add_argument("--contacts", type=int, default=36)
    ap.add_argument("--only", default=",".join(RUNS))
    ap.add_argument("--ahead", type=float, default=0.2)
    a = ap.parse_args(argv)
    motor = load_vibromotors(os.path.join(ROOT, "config", "vibromotors.yaml")).motor()
    rise_ms = {0: motor.rise_time_to(0.5) * 1e3, 40: motor.rise_time_to(0.5, motor.overdrive_ratio) * 1e3}
    print(f"motor {motor.name}: rise to 50 % {rise_ms[0]:.1f} ms at rated voltage, {rise_ms[40]:.1f} ms with the kick")
    labels = a.only.split(",")
    if len(labels) > 1:             # one process per run: rospy.init_node once per process, one roscore each
        for label in labels:
            child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--contacts", str(a.contacts),
                                      "--only", label, "--ahead", str(a.ahead)])
            try:
                child.wait()
            finally:            # stopped ourselves: SIGTERM lets the child stop its nodes (SIGKILL would not)
                if child.poll() is None:
                    child.terminate()
                    child.wait(timeout=30)
        return
    for label in labels:
        if label not in RUNS:
            raise SystemExit(f"unknown run {label!r} (known: {', '.join(RUNS)})")
        kick, brake, predict = RUNS[label]
        onset, direction, offset = run(label, kick, brake, predict, a.contacts, a.ahead)
        for tex, (name, _) in TEXTURES.items():
            if not onset[tex]:
                print(f"    {name:14s} onset: nothing felt")
                continue
            p1, med, p99, lo, hi = quantiles(onset[tex])
            print(f"    {name:14s} felt - contact  n={len(onset[tex]):3d}  p1 {p1 * 1e3:+7.1f}  median {med * 1e3:+7.1f}  "
                  f"p99 {p99 * 1e3:+7.1f}  min {lo * 1e3:+7.1f}  max {hi * 1e3:+7.1f} ms")
        allon = [x for v in onset.values() for x in v]
        if allon:
            if predict:
                inside = sum(1 for x in allon if -0.015 <= x <= 0.050) / len(allon)
                print(f"    goal: {inside * 100:.1f} % of felt onsets within [-15, +50] ms (goal 99 %); "
                      f"within [-10, +20]: {sum(1 for x in allon if -0.010 <= x <= 0.020) / len(allon) * 100:.1f} %")
            else:
                p99 = quantiles(allon)[2] * 1e3
                target = rise_ms[kick] + 10
                print(f"    goal: onset p99 {p99:.1f} ms vs rise-to-50 % + 10 = {target:.1f} ms (ratio {p99 / target:.2f})")
                # The motor's own rise under each texture's drive (its switching, and the kick if any): the 100 Hz
                # square wave never gives the motor the full voltage for long, so its own rise is far slower.
                ratios = []
                for tex, (name, freq_hz) in TEXTURES.items():
                    if not onset[tex]:
                        continue
                    own = square_wave_response(motor, freq_hz, 0.5, duration_s=0.6, kick_s=kick / 1e3)["felt_onset_s"]
                    own_ms = own * 1e3
                    tp99 = quantiles(onset[tex])[2] * 1e3
                    ratios.append(tp99 / (own_ms + 10))
                    print(f"    goal ({name}): onset p99 {tp99:.1f} ms vs the motor's own rise under this drive "
                          f"{own_ms:.1f} + 10 ms (ratio {ratios[-1]:.2f})")
                if ratios:
                    print(f"    goal per texture: worst ratio {max(ratios):.2f}")
        if direction:
            ab = [abs(x) for x in direction]
            print(f"    direction error |felt spacing - design|: median {quantiles(ab)[1] * 1e3:.1f} ms, "
                  f"p99 {quantiles(ab)[2] * 1e3:.1f} ms, max {max(ab) * 1e3:.1f} ms (goal 10 ms)")
        if offset:
            _, med, p99, lo, hi = quantiles(offset)
            print(f"    END -> felt stop n={len(offset)}: median {med * 1e3:.1f}  p99 {p99 * 1e3:.1f}  max {hi * 1e3:.1f} ms "
                  f"(goal p99 50 ms, ratio {p99 * 1e3 / 50:.2f})")


if __name__ == "__main__":
    main()
