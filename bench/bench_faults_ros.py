"""The fault campaign through the whole ROS stack: randomized sessions against the simulated system, the
campaign's invariants checked afterwards from each session's rosbag (docs/safety.md, "Through the ROS stack").

The stack is `launch/sim.launch hand:=false bridge:=false bag:=false` (software Crazyflies flown by the
crazyflie node over cflib/UDP, their mocap, the swarm node, the haptics node, hand_relay) on a private roscore,
with a swarm.yaml that differs from config/swarm.yaml in `mocap.repeated_hand_pose_is_stale: true` (the
bench's hand is a live tracker: 1 mm noise on every pose, as the campaign's) and the session's
`machine.link_loss`. The Unity bridge is left out: this process publishes Unity's topics itself. This process
is the lab around it: Vicon for the hand (/vicon/hand/hand, 100 Hz), Unity (proximity and contacts on their topics), the
operator (the swarm's services) and the fault injector (/sim/fault, extra poses on the mocap topics). Each
session gets its own `rosbag record` of the topics the checks need (dandelion.ros.fault_bag.bag_topics).

Each session gets its own launch: a session cannot be ended into a clean start for the next one. The drones
land where the land's clearing put them (off their pads, and possibly under the next session's hand, which
then holds the takeoff), the sim has no command that puts a drone back on its pad, an emergency stop locks
the drones until a power cycle, and a drained or killed drone sits the sessions out until its link comes
back. A fresh launch starts every session from the pads, full batteries and no fault left over.

Each session is dandelion.faults.scenario.Scenario.generate(campaign.session_seed(seed, index)), as the
headless campaign's session of that index: its 2–4 drones (sim.launch n_drones:=), topology, setpoint mode,
link-loss policy (machine.link_loss), object, its hand's script (approach, proximity, wait for FOLLOW,
touches, proximity off, leave) and its faults at their script times. Not used: its loop rate (the swarm node
runs swarm.yaml's 100 Hz).

Coverage (--coverage-block B, default 10 for a run of >= 10 sessions): every block of B consecutive sessions
draws every fault kind and every service variant (takeoff, land, emergency, reset, set_topology with a good
and with a bad name) that the stack takes at least once: dandelion.faults.coverage adds one fault of a variant
no session of the block drew to one session of the block, at a seeded random time. The plan depends on the
seed, the block and B only, so `--seed S --index K --coverage-block B` plays the same scenario as the run;
the drawn faults are still the headless campaign's. The fault kinds, as the ROS stack takes them:

  mocap_dropout     hand: its poses stop.               a drone: NOT mapped (the sim node publishes its truth
  mocap_frozen      hand: its last pose, bit for bit.     and has no command to hide or freeze a subject)
  mocap_nonfinite   hand: NaN/±Inf poses instead.       a drone: NaN/±Inf poses added at 100 Hz beside the
                                                        sim's (a corrupt second stream, as safety.test does)
  mocap_jump        hand: the pose off by the offset (a marker swap; limits held against the reported pose
                    while it lasts, as in the campaign). a drone: offset poses added at 100 Hz beside the
                    sim's (a flickering marker; that drone's limits are not held meanwhile and 1 s after)
  proximity_flap    /dandelion/proximity toggled every 0.03–0.5 s
  contact_storm     the scenario's contacts (a third malformed) on /dandelion/contact
  link_die          /sim/fault "cf<i> die"
  link_hang         "cf<i> hang", and "cf<i> unhang" when the scenario brings it back
  link_loss         "cf<i> drop <fraction>" for the duration (datagrams both ways), then "drop 0"
  battery_low       "cf<i> low_battery";  battery_critical: "cf<i> battery 0.0"
  service           the call on /dandelion/<name> (std_srvs/Trigger; set_topology with the good or bad name);
                    its answer goes to the checks (bag_checks.ServiceCall: service_outcome, the emergency's bound)
  clock_jitter      NOT mapped: the ROS stack runs on the host's clock; the shared host's load is its jitter

After each session: seed, faults (those added for coverage marked), the service calls and their answers, min
separations, violations by invariant, the replay command; at the end a table, totals, the coverage (sessions
per fault kind and per service variant) and DIR/summary.json (per session too: DIR/session_<k>/ with its bag,
swarm.yaml and roslaunch log). Exit 1 if an invariant broke. Never judged on wall-clock time. Run it niced, alone:

    nice -n 5 .venv/bin/python bench/bench_faults_ros.py --sessions 30 --seed 1 --out out/faults_ros
    nice -n 5 .venv/bin/python bench/bench_faults_ros.py --quick --out out/faults_ros_quick
    .venv/bin/python bench/bench_faults_ros.py --seed 1 --index 7 --out out/one    # one session again
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import yaml

from dandelion.core.supervisor import SwarmParams
from dandelion.faults import coverage
from dandelion.faults import scenario as scen
from dandelion.faults.bag_checks import AIRBORNE_Z_M, ROS_INVARIANTS, ServiceCall, check_session, ros_bounds
from dandelion.ros import contract
from dandelion.sim.session import ScriptClock
from dandelion.testing.processes import stop_process_group
from dandelion.testing.roscore import private_roscore

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALL_NAMES = [contract.drone_name(i) for i in range(1, 5)]     # a scenario flies 2 to 4 drones
HAND_HZ = 100.0
NOISE_M = 0.001
mapped = coverage.ros_takes          # whether the ROS stack can take a fault (module docstring)


def drone_of(i):
    return contract.drone_name(int(i) + 1)


class Lab:
    """Everything around the stack, as ROS publishers, subscribers and service calls (rospy, one node)."""

    def __init__(self):
        import rospy
        from geometry_msgs.msg import PointStamped, TransformStamped
        from std_msgs.msg import Bool, String
        from dandelion.msg import Contact, DroneHealth, SwarmState
        self.rospy, self.TS, self.PS, self.Contact, self.Bool, self.String = \
            rospy, TransformStamped, PointStamped, Contact, Bool, String
        rospy.init_node("bench_faults_ros", anonymous=True, disable_signals=True)
        self.hand_pub = rospy.Publisher(contract.vicon_topic(contract.HAND_SUBJECT), TransformStamped, queue_size=20)
        self.truth_pub = rospy.Publisher(contract.SIM_HAND_TRUTH, PointStamped, queue_size=20)
        self.drone_pubs = {n: rospy.Publisher(contract.vicon_topic(n), TransformStamped, queue_size=20)
                           for n in ALL_NAMES}
        self.prox_pub = rospy.Publisher(contract.PROXIMITY, Bool, queue_size=20)
        self.contact_pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=400)
        self.fault_pub = rospy.Publisher(contract.SIM_FAULT, String, queue_size=50)
        self.names = []
        self.forget()
        rospy.Subscriber(contract.STATE, SwarmState, self._on_state, queue_size=5)
        for n in ALL_NAMES:
            rospy.Subscriber(contract.drone_health_topic(n), DroneHealth, self._on_health, queue_size=5)
            rospy.Subscriber(contract.vicon_topic(n), TransformStamped, self._on_pose, n, queue_size=5)

    def forget(self):
        """Before a new launch: nothing known of the last one."""
        self.state, self.health, self.truth = None, {}, {}

    def _on_state(self, m):
        self.state = m

    def _on_health(self, m):
        self.health[m.name] = m

    def _on_pose(self, m, n):
        if m._connection_header.get("callerid", "").startswith("/" + contract.SIM_NODE):
            q = m.transform.translation
            self.truth[n] = np.array([q.x, q.y, q.z])

    def now(self):
        return self.rospy.get_time()

    def state_name(self):
        return self.state.state if self.state is not None else ""

    def all_down(self):
        return all(n in self.truth and self.truth[n][2] < AIRBORNE_Z_M for n in self.names)

    def ready(self):
        return (self.state_name() == "IDLE" and self.all_down()
                and len(self.state.drones) == len(self.names)
                and all(n in self.health and self.health[n].link_up for n in self.names))

    def pose(self, pub, child, p):
        m = self.TS()
        m.header.stamp, m.header.frame_id, m.child_frame_id = self.rospy.Time.now(), "world", child
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = [float(v) for v in p]
        m.transform.rotation.w = 1.0
        pub.publish(m)

    def fault(self, text):
        self.fault_pub.publish(self.String(text))

    def call(self, name, arg=None, timeout_s=5.0):
        """A service call the way an operator makes it; returns a bag_checks.ServiceCall (never raises)."""
        from std_srvs.srv import Trigger
        from dandelion.srv import SetTopology
        srv = {"takeoff": contract.TAKEOFF, "land": contract.LAND, "emergency": contract.EMERGENCY,
               "reset": contract.RESET, "set_topology": contract.SET_TOPOLOGY}[name]
        t_call = self.now()
        try:
            self.rospy.wait_for_service(srv, timeout=timeout_s)
            if name == "set_topology":
                r = self.rospy.ServiceProxy(srv, SetTopology)(arg)
            else:
                r = self.rospy.ServiceProxy(srv, Trigger)()
            return ServiceCall(t_call, self.now(), name, arg, bool(r.success), r.message)
        except Exception as exc:                 # a failed call is an outcome (service_outcome), not a bench error
            return ServiceCall(t_call, self.now(), name, arg, None, f"failed: {exc}")


def call_text(c):
    what = f"{c.name}({c.arg!r})" if c.name == "set_topology" else c.name
    return f"{what}: {c.success} {c.message}"


class Stack:
    """sim.launch on the private roscore, one per session."""

    def __init__(self, lab):
        self.lab, self.proc, self.log, self.launches, self.params = lab, None, None, 0, None

    def start(self, sc, sdir):
        """A launch for scenario sc: its drones, topology, setpoint mode and link-loss policy."""
        self.stop()
        self.launches += 1
        swarm_yaml = write_swarm_yaml(sdir, sc)
        with open(swarm_yaml) as fh:
            self.params = SwarmParams.from_dict(yaml.safe_load(fh), swarm_yaml)
        self.lab.forget()
        self.lab.names = [contract.drone_name(i) for i in range(1, sc.n_drones + 1)]
        self.log = open(os.path.join(sdir, f"roslaunch_{self.launches}.log"), "w")
        cmd = ["roslaunch", "dandelion", "sim.launch", "headless:=true", "hand:=false", "bridge:=false",
               "bag:=false", "base_port:=0", f"n_drones:={sc.n_drones}", f"topology:={sc.topology}",
               f"setpoint_mode:={sc.setpoint_mode}", f"swarm_yaml:={swarm_yaml}"]
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self):
        if self.proc is not None:
            stop_process_group(self.proc, timeout_s=30.0)
            self.proc = None
        if self.log is not None:
            self.log.close()
            self.log = None


def wait(pred, timeout_s, step_s=0.1):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


class Session:
    """One scenario played against the stack (a thread at HAND_HZ for the hand, its faults and Unity)."""

    def __init__(self, lab, sc):
        self.lab, self.sc = lab, sc
        self.rng = np.random.default_rng([sc.seed, 2])
        self.clock = ScriptClock(sc.session)
        self.pending = sorted([f for f in sc.faults if mapped(f)], key=lambda f: f.t_s)
        self.active = []                 # (fault, end script time)
        self.log = []                    # (script t, what)
        self.hand_swaps, self.drone_masked = [], []
        self.proximity = False
        self.last_hand = None
        self.storm = []                  # (script t, (event, surface, direction))
        self.calls = []                  # bag_checks.ServiceCall, in the order they were answered
        self.flap_next = None
        self.flap_on = False
        self.threads = []

    def note(self, t, what):
        self.log.append((round(t, 2), what))

    def start_fault(self, f, t):
        lab, now = self.lab, self.lab.now()
        end = f.t_s + f.duration_s
        if f.kind in ("mocap_dropout", "mocap_frozen", "mocap_nonfinite", "mocap_jump", "proximity_flap"):
            self.active.append((f, end))
            if f.kind == "mocap_jump":
                if f.subject == "hand":
                    self.hand_swaps.append([now, None, np.asarray(f.value, float)])
                else:
                    self.drone_masked.append([now, None, drone_of(f.subject)])
            if f.kind == "proximity_flap":
                self.flap_next, self.flap_on = t, self.proximity
        elif f.kind == "contact_storm":
            times = np.sort(self.rng.uniform(t, t + f.duration_s, int(f.value)))
            self.storm += list(zip(times, scen.contact_storm(self.rng, int(f.value))))
            self.storm.sort(key=lambda x: x[0])
        elif f.kind == "link_die":
            lab.fault(f"{drone_of(f.subject)} die")
        elif f.kind == "link_hang":
            lab.fault(f"{drone_of(f.subject)} hang")
            if f.duration_s > 0:
                self.active.append((f, end))
        elif f.kind == "link_loss":
            lab.fault(f"{drone_of(f.subject)} drop {float(f.value):.3f}")
            self.active.append((f, end))
        elif f.kind == "battery_low":
            lab.fault(f"{drone_of(f.subject)} low_battery")
        elif f.kind == "battery_critical":
            lab.fault(f"{drone_of(f.subject)} battery 0.0")
        elif f.kind == "service":
            name, arg = f.value
            th = threading.Thread(target=self.service, args=(name, arg), daemon=True)
            th.start()
            self.threads.append(th)
        self.note(t, "start " + f.describe())

    def service(self, name, arg):
        c = self.lab.call(name, arg)
        self.calls.append(c)
        self.note(self.clock.t_s, call_text(c))

    def end_fault(self, f, t):
        now = self.lab.now()
        if f.kind == "link_hang":
            self.lab.fault(f"{drone_of(f.subject)} unhang")
        elif f.kind == "link_loss":
            self.lab.fault(f"{drone_of(f.subject)} drop 0")
        elif f.kind == "mocap_jump":
            for rec in (self.hand_swaps if f.subject == "hand" else self.drone_masked):
                if rec[1] is None:
                    rec[1] = now
        elif f.kind == "proximity_flap":
            self.lab.prox_pub.publish(self.lab.Bool(self.proximity))
        self.note(t, "end " + f.kind)

    def hand_out(self, true_p, t):
        """What mocap reports of the hand now (None: nothing)."""
        out = true_p + self.rng.normal(0.0, NOISE_M, 3)
        for f, _ in self.active:
            if f.subject != "hand":
                continue
            if f.kind == "mocap_dropout":
                return None
            if f.kind == "mocap_frozen" and self.last_hand is not None:
                return self.last_hand
            if f.kind == "mocap_nonfinite":
                return np.full(3, float(f.value))
            if f.kind == "mocap_jump":
                out = out + np.asarray(f.value, float)
        return out

    def tick(self):
        lab = self.lab
        prev = self.clock.t_s
        t = self.clock.advance(1.0 / HAND_HZ, lab.state_name())
        for e in self.sc.session.events_between(prev if prev > 0 else -1.0, t):
            if e.kind == "proximity":
                self.proximity = bool(e.value)
                if not any(f.kind == "proximity_flap" for f, _ in self.active):
                    lab.prox_pub.publish(lab.Bool(self.proximity))
            elif e.kind == "contact":
                self.contact(e.event, e.surface, e.direction)
        while self.pending and self.pending[0].t_s <= t:
            self.start_fault(self.pending.pop(0), t)
        for f, end in list(self.active):
            if t >= end:
                self.active.remove((f, end))
                self.end_fault(f, t)
        while self.storm and self.storm[0][0] <= t:
            self.contact(*self.storm.pop(0)[1])
        if self.flap_next is not None:
            if any(f.kind == "proximity_flap" for f, _ in self.active):
                if t >= self.flap_next:
                    self.flap_on = not self.flap_on
                    lab.prox_pub.publish(lab.Bool(self.flap_on))
                    flap = next(f for f, _ in self.active if f.kind == "proximity_flap")
                    self.flap_next = t + float(flap.value)
            else:
                self.flap_next = None
        self.publish_hand(t)
        for f, _ in self.active:
            if f.subject is None or f.subject == "hand" or f.kind not in ("mocap_nonfinite", "mocap_jump"):
                continue
            n = drone_of(f.subject)
            if n not in lab.truth:
                continue
            p = np.full(3, float(f.value)) if f.kind == "mocap_nonfinite" else lab.truth[n] + np.asarray(f.value, float)
            lab.pose(lab.drone_pubs[n], n, p)
        return t

    def publish_hand(self, t):
        lab = self.lab
        p, _ = self.sc.session.hand(t)
        m = lab.PS()
        m.header.stamp, m.header.frame_id = lab.rospy.Time.now(), "world"
        m.point.x, m.point.y, m.point.z = [float(v) for v in p]
        lab.truth_pub.publish(m)
        out = self.hand_out(p, t)
        if out is not None:
            lab.pose(lab.hand_pub, contract.HAND_SUBJECT, out)
            self.last_hand = out

    def contact(self, event, surface, direction):
        c = self.lab.Contact()
        c.header.stamp = self.lab.rospy.Time.now()
        c.event, c.surface, c.direction = int(event) % 256, str(surface), str(direction)
        self.lab.contact_pub.publish(c)

    def run(self):
        """Play the script to its end; returns the script's barriers that timed out."""
        period = 1.0 / HAND_HZ
        next_t = time.monotonic()
        while not self.clock.done:
            self.tick()
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        for f, end in list(self.active):
            self.end_fault(f, self.clock.t_s)
        self.active.clear()
        return [b.state for b in self.clock.timed_out]

    def rest_hand(self, seconds):
        """The hand stays where the script left it (fault-free) while the drones land."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.publish_hand(self.clock.t_s)
            time.sleep(1.0 / HAND_HZ)
            if self.lab.all_down() and self.lab.state_name() in ("IDLE", "EMERGENCY"):
                return


def start_bag(path, names):
    from dandelion.ros.fault_bag import bag_topics
    return subprocess.Popen(["rosbag", "record", "-O", path, "--tcpnodelay"] + bag_topics(names),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def bag_subscribed(topic=contract.STATE):
    import rosgraph
    try:
        state = rosgraph.Master("/bench_faults_ros").getSystemState()
    except Exception:
        return False
    return any(t == topic and any(n.startswith("/record") for n in subs) for t, subs in state[1])


def one_session(lab, stack, args, index, out):
    """Play session ``index``; returns its summary row (dict)."""
    from dandelion.ros.fault_bag import read_session
    sc, added = coverage.scenario(args.seed, index, args.coverage_block, mapped)
    sdir = os.path.join(out, f"session_{index:03d}")
    os.makedirs(sdir, exist_ok=True)
    for attempt in range(2):
        stack.start(sc, sdir)
        if wait(lab.ready, args.ready_s):
            break
        print(f"  session {index}: the stack was not IDLE with every drone linked and on its pad within "
              f"{args.ready_s:g} s (state {lab.state_name()!r}); relaunching", file=sys.stderr, flush=True)
    else:
        raise RuntimeError(f"the stack did not come up IDLE with every drone linked within {args.ready_s:g} s")
    lab.prox_pub.publish(lab.Bool(False))
    names = list(lab.names)
    bag_path = os.path.join(sdir, "session.bag")
    bag = start_bag(bag_path, names)
    params = stack.params
    bound = ros_bounds(params)
    try:
        wait(bag_subscribed, 30.0)
        time.sleep(0.5)
        ses = Session(lab, sc)
        t0 = lab.now()
        timed_out = ses.run()
        t_land = lab.now()
        if lab.state_name() not in ("IDLE", "EMERGENCY"):
            ses.service("land", None)
            t_land = ses.calls[-1].t_call
        ses.rest_hand(bound.land_s + 1.0)
        t1 = lab.now()
        time.sleep(0.5)
    finally:
        stop_process_group(bag, timeout_s=20.0)
    if not wait(lambda: os.path.exists(bag_path), 30.0):     # rosbag's recorder renames the .active file last
        raise RuntimeError(f"rosbag left no {bag_path}")
    for th in ses.threads:
        th.join(timeout=10.0)
    stack.stop()
    rec = read_session(bag_path, names, t0, t_land, t1,
                       hand_swaps=[(a, b if b is not None else t_land, o) for a, b, o in ses.hand_swaps],
                       drone_masked=[(a, b if b is not None else t_land, n) for a, b, n in ses.drone_masked],
                       services=ses.calls)
    s = params.control.safety
    res = check_session(rec, bound, s.geofence_min_m, s.geofence_max_m,
                        topologies=scen.GOOD_TOPOLOGIES + tuple(params.control.graphs))
    row = {"index": index, "scenario_seed": sc.seed, "n_drones": sc.n_drones, "topology": sc.topology,
           "setpoint_mode": sc.setpoint_mode, "link_loss": sc.link_loss,
           "faults": [f.describe() for f in sc.faults], "faults_mapped": [f.kind for f in sc.faults if mapped(f)],
           "faults_not_mapped": [f.describe() for f in sc.faults if not mapped(f)],
           "faults_added": [f.describe() for f in added], "coverage": coverage.counts([sc.faults], mapped),
           "service_calls": [dict(c.__dict__) for c in ses.calls],
           "timed_out_barriers": timed_out, "session_s": round(t1 - t0, 1), "script_log": ses.log,
           "states": _sequence(rec.states[1]), "bag": bag_path,
           "replay": f"nice -n 5 .venv/bin/python bench/bench_faults_ros.py --seed {args.seed} --index {index} "
                     f"--coverage-block {args.coverage_block} --out {out}/replay_{index}"}
    row.update(res)
    with open(os.path.join(sdir, "session.json"), "w") as fh:
        json.dump(row, fh, indent=1, default=str)
    return row


def _sequence(names):
    out = []
    for s in names:
        if not out or out[-1] != s:
            out.append(s)
    return out


def fmt(x):
    return "   -  " if x is None else f"{x:6.3f}"


def write_swarm_yaml(out, sc):
    """config/swarm.yaml with the scenario's link-loss policy and a live tracker's hand (module docstring)."""
    with open(os.path.join(ROOT, "config", "swarm.yaml")) as fh:
        cfg = yaml.safe_load(fh)
    cfg.setdefault("mocap", {})["repeated_hand_pose_is_stale"] = True
    cfg.setdefault("machine", {})["link_loss"] = sc.link_loss
    path = os.path.join(out, "swarm.yaml")
    with open(path, "w") as fh:
        yaml.safe_dump(cfg, fh, sort_keys=False)
    return path


def summarize(rows, args, wall_s, launches, params):
    viol = {k: sum(r["counts"][k] for r in rows) for k in ROS_INVARIANTS}
    kinds = {}
    for r in rows:
        for f in r["faults"]:
            kinds[f.split(" at ")[0]] = kinds.get(f.split(" at ")[0], 0) + 1

    def mins(key):
        v = [r[key] for r in rows if r[key] is not None]
        return min(v) if v else None
    return {"sessions": len(rows), "seed": args.seed, "violating_sessions": sum(bool(r["violations"]) for r in rows),
            "violations": viol, "faults_per_kind": kinds, "coverage": run_coverage(rows, args.coverage_block),
            "faults_not_mapped": sum(len(r["faults_not_mapped"]) for r in rows),
            "min_drone_m": mins("min_drone_m"), "min_hand_m": mins("min_hand_m"),
            "min_lost_drone_hand_m": mins("min_lost_drone_hand_m"),
            "min_lost_drone_drone_m": mins("min_lost_drone_drone_m"),
            "unreachable_airborne": sum(len(r["unreachable_airborne"]) for r in rows),
            "bounds": ros_bounds(params).as_dict(),
            "launches": launches, "wall_s": round(wall_s, 1),
            "replay": {r["index"]: r["replay"] for r in rows if r["violations"]}, "per_session": rows}


def run_coverage(rows, block):
    """Sessions per fault kind and per service variant (faults the stack took), over the run's rows."""
    out = {"block": block, "faults_added": sum(len(r["faults_added"]) for r in rows)}
    for key in ("sessions_per_kind", "sessions_per_service", "sessions_not_taken"):
        out[key] = {}
        for r in rows:
            for k, n in r["coverage"][key].items():
                out[key][k] = out[key].get(k, 0) + n
    kinds, services = out["sessions_per_kind"], out["sessions_per_service"]
    out["missing"] = [v for v in coverage.targets(mapped)
                      if not (services.get(v, 0) if v in coverage.SERVICE_VARIANTS else kinds.get(v, 0))]
    return out


def print_coverage(cov):
    nt = cov["sessions_not_taken"]
    print(f"\ncoverage (sessions that drew it; {cov['faults_added']} faults added, "
          f"{'blocks of %d sessions' % cov['block'] if cov['block'] else 'no coverage plan'}):")
    print("  fault kinds: " + ", ".join(
        f"{k} {n}" + (f" (+{nt[k]} not mapped)" if nt.get(k) else "") for k, n in cov["sessions_per_kind"].items()))
    print("  services:    " + ", ".join(f"{k} {n}" for k, n in cov["sessions_per_service"].items()))
    print("  never drawn: " + (", ".join(cov["missing"]) or "none") + "  (clock_jitter: not mapped through ROS)")


def print_row(r, total):
    v = ", ".join(f"{k} {n}" for k, n in r["counts"].items() if n) or "none"
    print(f"[{r['index'] + 1}/{total}] seed {r['scenario_seed']}: {r['topology']}, {len(r['faults'])} faults, "
          f"min drone {fmt(r['min_drone_m'])} m, min hand {fmt(r['min_hand_m'])} m, violations: {v}; "
          f"{r['session_s']:.0f} s, states {'>'.join(r['states'])}", flush=True)
    for f in r["faults"]:
        print(f"      {f}" + ("  (not mapped)" if f in r["faults_not_mapped"] else "")
              + ("  (added for coverage)" if f in r["faults_added"] else ""), flush=True)
    for c in r["service_calls"]:
        print(f"      call {call_text(ServiceCall(**c))}", flush=True)
    for x in r["violations"]:
        print(f"      VIOLATION {x['invariant']} at {x['t_s']:.2f}: {x['detail']}", flush=True)
    print(f"      replay: {r['replay']}", flush=True)


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")     # the finally blocks stop the launch, the bag and roscore


def main(argv=None):
    signal.signal(signal.SIGTERM, _terminate)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="out/faults_ros")
    ap.add_argument("--quick", action="store_true", help="3 sessions")
    ap.add_argument("--index", type=int, default=None, help="only this session of the seed's campaign")
    ap.add_argument("--ready-s", type=float, default=120.0,
                    help="how long a launch may take to be IDLE with every drone linked (then one more try)")
    ap.add_argument("--coverage-block", type=int, default=None,
                    help="every block of this many sessions draws every fault kind and service variant the stack "
                         f"takes (dandelion.faults.coverage); 0: the random draw alone. Default "
                         f"{coverage.DEFAULT_BLOCK} for a run of >= {coverage.DEFAULT_BLOCK} sessions, else 0")
    args = ap.parse_args(argv)
    if args.quick:
        args.sessions = min(args.sessions, 3)
    if args.coverage_block is None:
        args.coverage_block = coverage.DEFAULT_BLOCK if args.sessions >= coverage.DEFAULT_BLOCK else 0
    indices = [args.index] if args.index is not None else list(range(args.sessions))
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    rows = []
    t_start = time.monotonic()
    with private_roscore(log_dir=out):
        lab = Lab()
        stack = Stack(lab)
        try:
            for k in indices:
                row = one_session(lab, stack, args, k, out)
                rows.append(row)
                print_row(row, len(indices) if args.index is None else 1)
                summary = summarize(rows, args, time.monotonic() - t_start, stack.launches, stack.params)
                with open(os.path.join(out, "summary.json"), "w") as fh:
                    json.dump(summary, fh, indent=1, default=str)
        finally:
            stack.stop()
            lab.rospy.signal_shutdown("bench done")
    summary = summarize(rows, args, time.monotonic() - t_start, stack.launches, stack.params)
    print("\n index  seed        topology faults  min drone  min hand  violations")
    for r in rows:
        v = ", ".join(f"{k} {n}" for k, n in r["counts"].items() if n) or "-"
        print(f" {r['index']:5d}  {r['scenario_seed']:10d}  {r['topology']:8s} {len(r['faults']):5d}   "
              f"{fmt(r['min_drone_m'])}    {fmt(r['min_hand_m'])}   {v}")
    print(f"\nsessions {summary['sessions']}, violating {summary['violating_sessions']}, violations "
          f"{summary['violations']}, faults {sum(summary['faults_per_kind'].values())} "
          f"({summary['faults_not_mapped']} not mapped), min drone {fmt(summary['min_drone_m'])} m, min hand "
          f"{fmt(summary['min_hand_m'])} m, launches {summary['launches']}, wall {summary['wall_s']:.0f} s")
    print_coverage(summary["coverage"])
    print(f"summary: {os.path.join(out, 'summary.json')}")
    return 1 if summary["violating_sessions"] else 0


if __name__ == "__main__":
    sys.exit(main())
