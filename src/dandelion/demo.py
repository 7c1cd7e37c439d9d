"""`make demo`: the whole system with simulated drones, headless, one scripted session, then its summary.

Runs `roslaunch dandelion sim.launch headless:=true script:=demo` on its own roscore (a free port, so it
runs beside anything else), prints the swarm's state transitions, the contacts and the haptic patterns as
they happen (dandelion.ros.session_watch, the only part that talks ROS), waits for the session to end (the
swarm back in IDLE after landing; with two hands, both hands' sessions), stops every process it started, turns the session's rosbag into tables and plots (dandelion.experiment.bag2tables) and prints the
summary and where the files are.

    python -m dandelion.demo [--script demo|short|square|circle|hand_dropout] [--topology star] [--out out/demo]
                             [--n-drones 3] [--hands 1]

--n-drones 10 --hands 2: ten drones, both hands (config/sim/crazyflies_10.yaml, config/hands_2.yaml), one
crazyflie node and one sim process per radio (sim.launch's n_radios follows n_drones).
"""
import argparse
import glob
import os
import signal
import subprocess
import sys
import time

from dandelion.testing.processes import free_port


TIMEOUT_S = 240.0


def stop(proc, timeout_s=30.0):
    """SIGINT the launch's process group (roslaunch lands and closes the drones, rosbag closes the bag), then
    SIGKILL whatever is left."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dandelion.demo", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--script", default=None, help="default: demo (one hand), two_hands (--hands 2)")
    ap.add_argument("--topology", default="star")
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--n-drones", type=int, default=3, help="config/sim/crazyflies_N.yaml: 1..6 or 10")
    ap.add_argument("--hands", type=int, default=1, choices=(1, 2), help="1: config/hands.yaml, 2: hands_2.yaml")
    a = ap.parse_args(argv)
    from dandelion.sim.session import HAND_SCRIPTS, SCRIPTS
    if a.script is None:
        a.script = "two_hands" if a.hands == 2 else "demo"
    if a.script not in SCRIPTS + HAND_SCRIPTS:
        print(f"error: unknown --script {a.script!r} (known: {', '.join(SCRIPTS + HAND_SCRIPTS)})", file=sys.stderr)
        return 2
    out = os.path.abspath(os.path.join(a.out, time.strftime("%Y%m%d-%H%M%S")))
    bag_dir = os.path.join(out, "bag")
    os.makedirs(bag_dir, exist_ok=True)
    port = free_port()
    bridge_port = free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOME=os.path.join(out, "ros"))
    env.pop("ROS_HOSTNAME", None)
    os.environ.update(ROS_MASTER_URI=env["ROS_MASTER_URI"], ROS_IP="127.0.0.1")
    os.environ.pop("ROS_HOSTNAME", None)
    cmd = ["roslaunch", "-p", str(port), "dandelion", "sim.launch", "headless:=true", f"script:={a.script}",
           f"topology:={a.topology}", f"n_drones:={a.n_drones}", f"hands:={a.hands}", "bag:=true", f"bag_dir:={bag_dir}",
           "base_port:=0", f"bridge_port:={bridge_port}"]   # 0: the sim binds free UDP ports
    print(f"demo: {' '.join(cmd)}\ndemo: output in {out} (roslaunch log: {out}/roslaunch.log); "
          f"the Unity bridge listens on ws://127.0.0.1:{bridge_port}", flush=True)
    log = open(os.path.join(out, "roslaunch.log"), "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    t0 = time.monotonic()
    ok = False
    try:
        from dandelion.ros.session_watch import watch_session   # the ROS side: rospy only there
        try:
            ok, sequence = watch_session(env["ROS_MASTER_URI"], lambda: proc.poll() is None, t0, TIMEOUT_S)
        except RuntimeError as exc:
            if proc.poll() is not None:
                raise RuntimeError(f"roslaunch exited with {proc.returncode} (see {log.name})") from exc
            raise
        if not ok:
            print(f"demo: the session did not end within {TIMEOUT_S:.0f} s (states {sequence})", file=sys.stderr)
        time.sleep(1.0)       # the last health and state messages into the bag
    except KeyboardInterrupt:
        print("demo: interrupted", file=sys.stderr)
    except RuntimeError as exc:
        print(f"demo: {exc}", file=sys.stderr)
    finally:
        print("demo: stopping the nodes ...", flush=True)
        try:
            from dandelion.ros.session_watch import shutdown
            shutdown("demo done")
        except Exception:
            pass
        stop(proc)
        log.close()
    bags = sorted(glob.glob(os.path.join(bag_dir, "*.bag")))
    if not bags:
        print(f"demo: no bag in {bag_dir}", file=sys.stderr)
        return 1
    from dandelion.experiment.bag2tables import bag_to_tables
    s = bag_to_tables(bags[-1], os.path.join(out, "tables"))
    print("\n== session summary ==")
    for tr in s["transitions"]:
        print(f"  {tr['t_s']:7.2f} s  {tr['state']:<9} {tr['event']}")
    print(f"  time per state (s): " + ", ".join(f"{k} {v:.1f}" for k, v in s["time_in_state_s"].items()))
    print(f"  min separation: drone-drone {s['min_drone_separation_m']:.3f} m, drone-hand "
          f"{s['min_hand_separation_m']:.3f} m")
    if s["follow_error_m"]:
        print(f"  tracking error in FOLLOW: mean {s['follow_error_m']['mean']:.3f} m, max {s['follow_error_m']['max']:.3f} m")
    if s.get("tables"):
        tb = s["tables"]
        print(f"  Table I/II style (FOLLOW): mean err x/y {tb['mean_err_x']:.3f}/{tb['mean_err_y']:.3f} m, "
              f"max err x/y {tb['max_err_x']:.3f}/{tb['max_err_y']:.3f} m, lag {tb['lag_s']:.2f} s")
    print(f"  contacts: {len(s['contacts'])}, haptic patterns played: {len(s['haptics_played'])} "
          f"({', '.join(h['pattern'] for h in s['haptics_played']) or 'none'})")
    print(f"  drones at the end: " + ", ".join(f"{n} {d['flight_mode']}{' FLYING' if d['flying'] else ''}"
                                                for n, d in s["drones_final"].items()))
    print(f"  bag: {bags[-1]}")
    print(f"  tables and plots: {', '.join(s['files'])}")
    return 0 if ok and s["final_state"] == "IDLE" else 1


if __name__ == "__main__":
    sys.exit(main())
