"""Benchmark: the software Crazyflie swarm under the driver's load, with the real cflib as client.

10 drones (one sim process, as in the sim node) each receive 100 Hz position setpoints and 100 Hz extpos
and send two log blocks at 100 Hz; cflib pings each link at 10 Hz. Measured, over --duration s (60):
the physics loop's deadline misses (a tick that starts more than one period late) and lateness, the sim
process's CPU (psutil: process CPU time / wall time, 1.0 = one core), and the UDP round trip of cflib's
ping (15:0 echo, send to callback, median and p99). Targets: no deadline misses, well under one core.
Figures and ratios are printed; nothing passes or fails on time.

    python bench/bench_sim.py [--duration 60] [--count 10] [--physics-hz 500] [--priority normal,elevated]

By default it runs two windows one after the other, each against a fresh sim process: the physics thread at
normal priority, then elevated as the sim node runs it (SCHED_FIFO 10, else nice -10, where permitted).
"""
import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "src"))


def serve(args):
    """Child: run the sim until SIGINT, then write its own figures as JSON."""
    import numpy as np
    from dandelion.sim.server import SimServer
    positions = [[0.6 * (k % 5), 0.6 * (k // 5), 0.0] for k in range(args.count)]
    if args.switch_interval_s > 0:
        sys.setswitchinterval(args.switch_interval_s)
    srv = SimServer(args.count, base_port=args.base_port, initial_positions=positions,
                    physics_hz=args.physics_hz, elevate=args.elevate).start()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(json.dumps({"uris": srv.uris}), flush=True)
    # Measure only the steady state: the parent says when the load runs (SIGUSR1 = start window).
    window = {}

    def mark(*_):
        window["t0"] = time.monotonic()
        window["c0"] = sum(os.times()[:2])
        window["ticks0"] = srv.stats.ticks
        window["miss0"] = srv.stats.deadline_misses
        window["lat0"] = len(srv.stats.lateness_samples)
    signal.signal(signal.SIGUSR1, mark)
    stop.wait()
    t1, c1 = time.monotonic(), sum(os.times()[:2])
    st = srv.stats
    srv.stop()
    lat = np.array(st.lateness_samples[window.get("lat0", 0):]) * 1e3
    late = lat > 1e3 / args.physics_hz
    stalls = int(np.sum(late[1:] & ~late[:-1]) + (1 if late.size and late[0] else 0))
    out = {
        "stalls": stalls, "loadavg": os.getloadavg(),
        "wall_s": t1 - window.get("t0", t1), "cpu_s": c1 - window.get("c0", c1),
        "ticks": st.ticks - window.get("ticks0", 0), "misses": st.deadline_misses - window.get("miss0", 0),
        "late_ms": [float(np.percentile(lat, q)) for q in (50, 99, 100)] if lat.size else [0, 0, 0],
        "rx": [srv.link_stats(i)["rx"] for i in srv.ids], "tx": [srv.link_stats(i)["tx"] for i in srv.ids],
        "collisions": len(srv.collisions), "crashed": int(srv.truth().crashed.sum()), "priority": srv.priority,
    }
    with open(args.stats, "w") as f:
        json.dump(out, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="measured window in s (default 60)")
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--physics-hz", type=float, default=500.0)
    ap.add_argument("--base-port", type=int, default=0)
    ap.add_argument("--switch-interval-s", type=float, default=0.0,
                    help="sys.setswitchinterval in the sim process (0: Python's default 5 ms)")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--stats", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--priority", default="normal,elevated",
                    help="the physics thread's priority, one window each in this run: normal, elevated "
                         "(SCHED_FIFO 10, else nice -10, as the sim node runs it), or both (default)")
    ap.add_argument("--elevate", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        return serve(args)
    modes = [m.strip() for m in args.priority.split(",") if m.strip()]
    if not modes or any(m not in ("normal", "elevated") for m in modes):
        ap.error(f"--priority: a comma-separated list of normal, elevated; got {args.priority!r}")
    for m in modes:
        measure(args, m == "elevated")
    return 0


def measure(args, elevate):
    """One window against a fresh sim process whose physics thread is elevated or not; prints the figures."""
    import numpy as np
    import psutil
    import tempfile
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    tmp = tempfile.mkdtemp(prefix="bench_sim_")
    stats_path = os.path.join(tmp, "stats.json")
    child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--serve", "--count", str(args.count),
                              "--physics-hz", str(args.physics_hz), "--base-port", str(args.base_port),
                              "--switch-interval-s", str(args.switch_interval_s), "--stats", stats_path]
                             + (["--elevate"] if elevate else []), stdout=subprocess.PIPE, text=True)
    scfs = []
    try:
        uris = json.loads(child.stdout.readline())["uris"]
        cflib.crtp.init_drivers()
        rtts, rtt_lock = [], threading.Lock()
        logs = [0] * len(uris)
        t_conn = time.monotonic()
        for k, uri in enumerate(uris):
            scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=tmp))
            scf.open_link()
            scfs.append(scf)

            def on_echo(pk):
                hdr, t_sent = struct.unpack("<Bd", pk.data)
                with rtt_lock:
                    rtts.append(time.time() - t_sent)
            scf.cf.add_header_callback(on_echo, 15, 0)
            for name, vars_ in (("pose", ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
                                          "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")),
                                ("health", ("pm.vbat", "stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw"))):
                lc = LogConfig(name, 10)
                for v in vars_:
                    lc.add_variable(v, "float")
                lc.data_received_cb.add_callback(lambda ts, d, c, k=k: logs.__setitem__(k, logs[k] + 1))
                scf.cf.log.add_config(lc)
                lc.start()
            scf.cf.param.set_value("stabilizer.estimator", 2)
        print(f"connected {len(uris)} drones in {time.monotonic() - t_conn:.2f} s")
        home = [[0.6 * (k % 5), 0.6 * (k // 5), 0.0] for k in range(len(uris))]
        stop = threading.Event()

        def sender():
            # The driver's load: per drone a position setpoint and an extpos every 10 ms, deadline-scheduled.
            period, next_t, t0 = 0.01, time.monotonic(), time.monotonic()
            while not stop.is_set():
                now = time.monotonic()
                if now < next_t:
                    time.sleep(next_t - now)
                    continue
                next_t += period
                z = min(0.5, 0.25 * (now - t0))
                for k, scf in enumerate(scfs):
                    x, y, _ = home[k]
                    scf.cf.commander.send_position_setpoint(x, y, z, 0.0)
                    scf.cf.extpos.send_extpos(x, y, z)
        th = threading.Thread(target=sender, daemon=True)
        th.start()
        time.sleep(3.0)                        # take off and settle before measuring
        with rtt_lock:
            rtts.clear()
        logs0 = list(logs)
        me = psutil.Process()
        cp = psutil.Process(child.pid)
        c_child0, c_me0 = sum(cp.cpu_times()[:2]), sum(me.cpu_times()[:2])
        child.send_signal(signal.SIGUSR1)
        t0 = time.monotonic()
        time.sleep(args.duration)
        wall = time.monotonic() - t0
        c_child, c_me = sum(cp.cpu_times()[:2]) - c_child0, sum(me.cpu_times()[:2]) - c_me0
        log_rate = (np.array(logs) - np.array(logs0)) / wall
        stop.set()
        th.join(2)
        with rtt_lock:
            r = np.array(rtts) * 1e3
    finally:
        for scf in scfs:
            try:
                scf.close_link()
            except Exception:  # noqa: BLE001 - best effort at the end of a benchmark
                pass
        child.send_signal(signal.SIGINT)
        try:
            child.wait(timeout=20)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    s = json.load(open(stats_path))
    n = args.count
    cpu = s["cpu_s"] / s["wall_s"] if s["wall_s"] else float("nan")
    print(f"\nsoftware Crazyflie bench: {n} drones, physics {args.physics_hz:.0f} Hz at priority {s['priority']}, "
          f"window {wall:.1f} s, load per drone 100 Hz setpoints + 100 Hz extpos + 2 log blocks at 100 Hz + "
          f"10 Hz ping")
    print(f"physics ticks             {s['ticks']}  (expected {args.physics_hz * s['wall_s']:.0f}, "
          f"ratio {s['ticks'] / (args.physics_hz * s['wall_s']):.3f})")
    print(f"deadline misses           {s['misses']}  ({100.0 * s['misses'] / max(1, s['ticks']):.3f} % of ticks; "
          f"target 0)")
    print(f"stalls (runs of misses)   {s['stalls']}; machine load average at the end "
          f"{s['loadavg'][0]:.2f} / {s['loadavg'][1]:.2f} (1 / 5 min, {os.cpu_count()} cores)")
    print(f"tick lateness (ms)        p50 {s['late_ms'][0]:.3f}  p99 {s['late_ms'][1]:.3f}  max {s['late_ms'][2]:.3f}"
          f"  (period {1e3 / args.physics_hz:.1f} ms)")
    print(f"sim CPU                   {cpu:.3f} cores (self-measured), {c_child / wall:.3f} (psutil from parent); "
          f"target < 1.0, ratio to target {cpu / 1.0:.2f}")
    print(f"client (cflib) CPU        {c_me / wall:.3f} cores")
    print(f"log data received         {log_rate.mean():.1f} blocks/s per drone (2 blocks x 100 Hz = 200 asked; "
          f"ratio {log_rate.mean() / 200:.3f}), min {log_rate.min():.1f}")
    if r.size:
        print(f"ping round trip (ms)      median {np.median(r):.3f}  p99 {np.percentile(r, 99):.3f}  "
              f"max {r.max():.3f}  ({r.size} pings, cflib send -> cflib callback)")
    print(f"collisions {s['collisions']}, crashed {s['crashed']}; datagrams in {sum(s['rx'])}, out {sum(s['tx'])}")


if __name__ == "__main__":
    sys.exit(main())
