"""Benchmark of the cflib driver against the software Crazyflie (figures and ratios; never pass/fail).

1. Latency, mocap sample -> datagram, at 3 and 10 drones with mocap at 100 Hz: for every drone and every
   mocap tick the bench calls what the crazyflie node calls on a vicon message (driver.send_extpose) and
   what a controller then does (driver.send_setpoint), stamping the moment the "mocap callback" is invoked.
   The sim runs in its own process (as the sim node does) and stamps each datagram when its socket reads
   it (CLOCK_MONOTONIC is shared by processes on Linux). Each datagram carries a sequence number (setpoint
   yaw, extpos z offset) so a keep-alive resend is not mistaken for a fresh one. Reported: median / p99 of
   mocap -> setpoint datagram at the sim, mocap -> extpos datagram at the sim, and mocap -> setpoint
   leaving cflib (its packet_sent hook, i.e. after socket.send returned). Target: p99 < 5 ms.
2. The same through ROS (with --ros, default on): a private roscore, the crazyflie node flying the sim's
   drones, and this process publishing /vicon/cf<i>/cf<i> and then /cf<i>/cmd_full_state at 100 Hz (as a
   swarm node would from its mocap callback): publish -> datagram read by the sim. At 10 drones twice, side
   by side: one crazyflie node process for all ten, and one per radio (two radios of five, as
   config/sim/crazyflies_10.yaml: channels 80 and 90, nodes crazyflie_radio0/1 with ~radio); the software
   Crazyflies stay in the bench's one recording process in both cases.
3. Connect time of 10 drones through Swarm (parallel): uncached (fresh TOC cache directory) and cached.

Usage (after `source .ws/devel/setup.bash`, as `make bench` does):
  python bench/bench_driver.py [--seconds 5] [--repeats 3] [--no-ros] [--radios-only]
"""
import argparse
import multiprocessing as mp
import os
import statistics
import struct
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

TARGET_P99_MS = 5.0
ROS_TARGET_P99_MS = 10.0     # through ROS at 10 drones: publish -> datagram at the drone
RATE_HZ = 100.0
EXT_Z0, EXT_STEP = 1.0, 1e-4


def sim_process(n, conn):
    """Child: N software Crazyflies; records (t, drone index, kind, seq) of every setpoint/extpose datagram."""
    from dandelion.sim.server import SimServer
    sim = SimServer(n, base_port=0, initial_positions=[[0.6 * i, 0.0, 0.0] for i in range(n)])
    rec = []
    orig = sim.io.receive

    def receive(k, data, addr):
        t = time.monotonic()
        if len(data) >= 2:
            port, ch = data[0] >> 4, data[0] & 3
            if port == 7 and ch == 0 and data[1] == 7 and len(data) == 18:
                rec.append((t, k, 0, int(round(struct.unpack_from("<f", data, 14)[0]))))
            elif port == 6 and ch == 1 and data[1] == 8 and len(data) >= 30:
                z = struct.unpack_from("<f", data, 10)[0]
                rec.append((t, k, 1, int(round((z - EXT_Z0) / EXT_STEP))))
        orig(k, data, addr)
    sim.io.receive = receive
    sim.start()
    conn.send(sim.uris)
    while True:
        msg = conn.recv()
        if msg == "clear":
            rec.clear()
            conn.send("ok")
        elif msg == "records":
            conn.send(list(rec))
        else:
            break
    sim.stop()
    conn.send("stopped")


class Sim:
    def __init__(self, n):
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=sim_process, args=(n, child), daemon=True)
        self.proc.start()
        self.uris = self.conn.recv()

    def call(self, msg):
        self.conn.send(msg)
        return self.conn.recv()

    def close(self):
        try:
            self.call("stop")
        finally:
            self.proc.join(10)
            if self.proc.is_alive():
                self.proc.kill()


def swarm_for(uris, cache_dir):
    from dandelion.drivers.cflib_driver import CflibSwarm
    from dandelion.drivers.config import DriverSettings, load_crazyflies
    cfg = load_crazyflies("bench", data={"crazyflies": [
        {"id": i + 1, "channel": 80, "initialPosition": [0.6 * i, 0, 0], "uri": u} for i, u in enumerate(uris)]})
    return CflibSwarm(cfg, DriverSettings(toc_cache_dir=cache_dir, extpos_rate_hz=RATE_HZ,
                                          setpoint_rate_hz=RATE_HZ))


def pct(xs, q):
    return float(np.percentile(xs, q)) if len(xs) else float("nan")


def mocap_ticks(seconds):
    """Tick numbers 1, 2, ... on the mocap schedule (RATE_HZ) for `seconds` of wall time; the caller's work
    for a tick runs between the yield and the sleep to the next tick's slot."""
    t0 = time.monotonic()
    seq = 0
    while time.monotonic() - t0 < seconds:
        seq += 1
        yield seq
        time.sleep(max(0.0, t0 + seq / RATE_HZ - time.monotonic()))


def datagram_latencies_ms(rec, invoked):
    """(setpoint_ms, extpos_ms): for every (drone index, seq) -> invocation time in ``invoked``, the first
    datagram of that kind (0 setpoint, 1 extpos) the sim read for it, minus that time. Negative values
    (a datagram of an earlier lap of the 1000-step sequence) are dropped."""
    first = {}
    for t, k, kind, sq in rec:
        first.setdefault((kind, k, sq), t)
    sp = [(first[(0, k, sq)] - t) * 1e3 for (k, sq), t in invoked.items() if (0, k, sq) in first]
    ex = [(first[(1, k, sq)] - t) * 1e3 for (k, sq), t in invoked.items() if (1, k, sq) in first]
    return [x for x in sp if x >= 0], [x for x in ex if x >= 0]


def latency(n, seconds):
    sim = Sim(n)
    swarm = swarm_for(sim.uris, tempfile.mkdtemp(prefix="bench-toc-"))
    try:
        assert all(swarm.connect().values()), "connect failed"
        drones = list(swarm.drones.values())
        sent_at = {}          # (k, seq) -> packet_sent time of the setpoint

        def hook(k):
            def on_sent(pk):
                if pk.port == 7 and pk.channel == 0 and len(pk.data) == 17 and pk.data[0] == 7:
                    seq = int(round(struct.unpack_from("<f", pk.data, 13)[0]))
                    sent_at.setdefault((k, seq), time.monotonic())
            return on_sent
        for k, d in enumerate(drones):
            d.cf.packet_sent.add_callback(hook(k))
        swarm.takeoff(0.5, 1.0)   # a landed drone ignores streamed setpoints (driver rule)
        time.sleep(1.2)
        sim.call("clear")
        invoked = {}
        seq = 0
        for seq in mocap_ticks(seconds):
            yaw = float(seq % 1000)  # the sequence number rides in the yaw (deg) of the setpoint
            for k, d in enumerate(drones):
                t_cb = time.monotonic()               # the mocap callback is invoked
                invoked[(k, seq % 1000)] = t_cb
                p = (0.6 * k, 0.0, EXT_Z0 + (seq % 1000) * EXT_STEP)
                d.send_extpose(p, (0.0, 0.0, 0.0, 1.0))
                d.send_setpoint((0.6 * k, 0.0, 0.5), yaw_deg=yaw)
        time.sleep(0.3)
        rec = sim.call("records")
        swarm.land(1.0)
    finally:
        swarm.close()
        sim.close()
    sp, ex = datagram_latencies_ms(rec, invoked)
    tx = [(sent_at[(k, s)] - t) * 1e3 for (k, s), t in invoked.items() if (k, s) in sent_at]
    return {"n": n, "ticks": seq, "setpoint_ms": sp, "extpos_ms": ex, "sent_ms": tx,
            "extpos_forwarded": len(ex) / max(1, len(invoked))}


class RosMaster:
    """A private roscore and this process as a ROS node (rospy initializes once per process)."""

    def __init__(self):
        import contextlib
        import rospy
        from dandelion.testing.roscore import private_roscore
        self.logdir = tempfile.mkdtemp(prefix="bench-driver-ros-")
        self._stack = contextlib.ExitStack()
        self.uri = self._stack.enter_context(private_roscore(env={"ROS_LOG_DIR": self.logdir}))
        self.env = dict(os.environ, ROS_LOG_DIR=self.logdir)
        try:
            rospy.init_node("bench_driver", anonymous=True, disable_signals=True)
        except BaseException:
            self._stack.close()
            raise

    def close(self):
        try:
            import rospy
            rospy.signal_shutdown("bench done")
        except Exception:
            pass
        self._stack.close()


def ros_latency(master, n, seconds, n_radios=1):
    """Mocap/setpoint published on ROS -> the datagram the crazyflie node sends, read by the sim. n_radios > 1:
    the drones on that many channels (consecutive blocks), one crazyflie node process per radio."""
    import subprocess
    import yaml
    import rospy
    from geometry_msgs.msg import TransformStamped
    from dandelion.srv import Land, Takeoff
    from dandelion.msg import DroneCommand
    from dandelion.ros import contract
    from dandelion.ros.waits import wait_for_connections
    from dandelion.testing.processes import stop_process_group
    logdir = tempfile.mkdtemp(prefix=f"case{n}-", dir=master.logdir)
    procs = []
    sim = Sim(n)
    try:
        cfg = os.path.join(logdir, "crazyflies.yaml")
        with open(cfg, "w") as f:
            yaml.safe_dump({"crazyflies": [{"id": i + 1, "channel": 80 + 10 * (i * n_radios // n),
                                            "initialPosition": [0.6 * i, 0.0, 0.0], "uri": u, "finger": f"f{i}"}
                                           for i, u in enumerate(sim.uris)]}, f)
        radios = [None] if n_radios == 1 else list(range(n_radios))
        for k in radios:
            node = contract.crazyflie_node_name(k)
            args = [] if k is None else [f"_radio:={k}", f"_n_radios:={n_radios}"]
            procs.append(subprocess.Popen([sys.executable, os.path.join(HERE, "..", "nodes", "crazyflie"),
                                           f"__name:={node}", f"_crazyflies_yaml:={cfg}",
                                           "_takeoff_duration_s:=1.0", *args], env=master.env,
                                          stdout=open(os.path.join(logdir, f"{node}.out"), "w"),
                                          stderr=subprocess.STDOUT, start_new_session=True))
        for k in radios:
            try:
                rospy.wait_for_service(contract.crazyflie_service("takeoff", k), timeout=60)
            except rospy.ROSException:
                raise RuntimeError(f"the crazyflie node did not come up; see {logdir}/"
                                   f"{contract.crazyflie_node_name(k)}.out") from None
        names = [contract.drone_name(i + 1) for i in range(n)]
        mocap = {nm: rospy.Publisher(contract.vicon_topic(nm), TransformStamped, queue_size=1, tcp_nodelay=True)
                 for nm in names}
        cmd = {nm: rospy.Publisher(contract.drone_cmd_topic(i + 1), DroneCommand, queue_size=1, tcp_nodelay=True)
               for i, nm in enumerate(names)}
        if not wait_for_connections(list(mocap.values()) + list(cmd.values()), 20):
            raise RuntimeError("the crazyflie node did not subscribe")
        for k in radios:
            res = rospy.ServiceProxy(contract.crazyflie_service("takeoff", k), Takeoff)(0, 0.0, rospy.Duration(0))
            assert res.success, res.message
        time.sleep(1.5)
        sim.call("clear")
        invoked = {}
        for seq in mocap_ticks(seconds):
            s = seq % 1000
            for k, nm in enumerate(names):
                tf = TransformStamped()
                tf.header.stamp = rospy.Time.now()
                tf.child_frame_id = nm
                tf.transform.translation.x, tf.transform.translation.z = 0.6 * k, EXT_Z0 + s * EXT_STEP
                tf.transform.rotation.w = 1.0
                c = DroneCommand(mode=DroneCommand.POSITION, yaw_deg=float(s))
                c.position.x, c.position.z = 0.6 * k, 0.5
                invoked[(k, s)] = time.monotonic()
                mocap[nm].publish(tf)
                cmd[nm].publish(c)
        time.sleep(0.3)
        rec = sim.call("records")
        for k in radios:
            rospy.ServiceProxy(contract.crazyflie_service("land", k), Land)(0, 0.0, rospy.Duration(0))
        time.sleep(0.5)
    finally:
        for p in reversed(procs):
            stop_process_group(p)
        sim.close()
    sp, ex = datagram_latencies_ms(rec, invoked)
    return {"setpoint_ms": sp, "extpos_ms": ex, "offered": len(invoked)}


def radio_cases(master, seconds, n=10, n_radios=2):
    """The 10-drone ROS case twice, side by side: one process for every drone, then one per radio."""
    return [(f"{n} 1 proc", ros_latency(master, n, seconds)),
            (f"{n} {n_radios} proc", ros_latency(master, n, seconds, n_radios=n_radios))]


def print_ros(results):
    p99s = {}
    for n, r in results:
        for key, label in (("setpoint_ms", "cmd_full_state publish -> setpoint datagram"),
                           ("extpos_ms", "vicon publish -> extpos datagram")):
            xs = r[key]
            p50, p99 = pct(xs, 50), pct(xs, 99)
            p99s[(n, key)] = p99
            print(f"  {n!s:>9}  {label:46s} n={len(xs):5d}/{r['offered']}  median {p50:6.3f} ms  "
                  f"p99 {p99:7.3f} ms  p99/{TARGET_P99_MS:.0f} ms {p99 / TARGET_P99_MS:6.2f}  "
                  f"p99/{ROS_TARGET_P99_MS:.0f} ms {p99 / ROS_TARGET_P99_MS:6.2f}")
    for key in ("setpoint_ms", "extpos_ms"):
        one, per = p99s.get(("10 1 proc", key)), p99s.get(("10 2 proc", key))
        if one and per:
            print(f"  10 drones {key[:-3]}: p99 one process per radio / one process for all = {per / one:.2f}")


def radios_main(seconds):
    print(f"through ROS at 10 drones, {RATE_HZ:.0f} Hz, {seconds:.0f} s per case: one crazyflie node for all "
          f"vs one per radio; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    master = RosMaster()
    try:
        results = radio_cases(master, seconds)
    finally:
        master.close()
    print_ros(results)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


def connect_times(n, repeats):
    out = {"uncached": [], "cached": []}
    sim = Sim(n)
    try:
        for _ in range(repeats):
            cache = tempfile.mkdtemp(prefix="bench-toc-")
            for kind in ("uncached", "cached"):
                swarm = swarm_for(sim.uris, cache)
                t0 = time.monotonic()
                ok = swarm.connect()
                dt = time.monotonic() - t0
                swarm.close()
                assert all(ok.values()), f"{kind} connect failed"
                out[kind].append(dt)
    finally:
        sim.close()
    return out


def main(argv=None):
    import logging
    from dandelion.testing.processes import exit_on_sigterm
    exit_on_sigterm()   # so every finally: stops its roscore, node and sim
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("cflib").setLevel(logging.CRITICAL)  # TOC-cache and stale-log-block chatter
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-ros", action="store_true", help="skip the ROS (node) latency cases")
    ap.add_argument("--radios-only", action="store_true",
                    help="only the ROS cases at 10 drones: one process vs one per radio")
    a = ap.parse_args(argv)
    if a.radios_only:
        return radios_main(a.seconds)
    print(f"driver latency: mocap callback -> datagram, {RATE_HZ:.0f} Hz mocap, {a.seconds:.0f} s per case; "
          f"target p99 < {TARGET_P99_MS:.0f} ms; {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} (the sim shares them: 'at the sim' includes its read delay)")
    for n in (3, 10):
        r = latency(n, a.seconds)
        for key, label in (("setpoint_ms", "mocap -> setpoint datagram at the sim"),
                           ("extpos_ms", "mocap -> extpos datagram at the sim"),
                           ("sent_ms", "mocap -> setpoint leaves cflib (packet_sent)")):
            xs = r[key]
            p50, p99 = pct(xs, 50), pct(xs, 99)
            print(f"  {n:2d} drones  {label:46s} n={len(xs):5d}  median {p50:6.3f} ms  p99 {p99:6.3f} ms  "
                  f"max {max(xs) if xs else float('nan'):6.2f} ms  p99/target {p99 / TARGET_P99_MS:5.2f}")
        print(f"  {n:2d} drones  extpos forwarded for {r['extpos_forwarded'] * 100:.0f} % of mocap samples "
              f"(rate limit {RATE_HZ:.0f} Hz token bucket; the rest go out from the next tick)")
    if not a.no_ros:
        print("through ROS: /vicon and /cf<i>/cmd_full_state published -> the crazyflie node's datagram at the sim")
        master = RosMaster()
        try:
            results = [(n, ros_latency(master, n, a.seconds)) for n in (3,)]
            results += radio_cases(master, a.seconds)
        finally:
            master.close()
        print_ros(results)
    c = connect_times(10, a.repeats)
    mu, mc = statistics.median(c["uncached"]), statistics.median(c["cached"])
    print(f"connect 10 drones (Swarm, parallel), median of {a.repeats}: uncached {mu * 1e3:.0f} ms, "
          f"cached {mc * 1e3:.0f} ms, cached/uncached {mc / mu:.2f}  "
          f"(all: uncached {[round(x * 1e3) for x in c['uncached']]} ms, cached {[round(x * 1e3) for x in c['cached']]} ms)")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    print("  reference (crtp.md prototype, firmware-sized TOCs): ~500 ms uncached, ~100 ms cached; "
          "real radios ~5 s per drone uncached")
    return 0


if __name__ == "__main__":
    sys.exit(main())
