"""``--stack ros``: the square experiment through the whole ROS stack, in real time (rospy only when it flies).

`python -m dandelion.experiment square --stack ros ...` runs sim.launch (software Crazyflies on UDP, the real
cflib in the crazyflie node, simulated mocap, the swarm node) on a private roscore, and plays the Unity and
hand side itself: for each run it selects the controller (/dandelion/set_topology), publishes the hand at the
square's start with proximity on, waits for FOLLOW, flies the leader (the same SquareTrajectory as the
headless stack) on /vicon/hand/hand at 100 Hz, records what the swarm node saw (/dandelion/state: hand and
drone mocap positions every tick), then ends the session (proximity off) and waits for IDLE. The metrics,
tables and plots are the headless experiment's (dandelion.experiment.metrics/report): the RunLog is the
same kind of data.

The square is flown where the session scripts put the object (DEFAULT_OBJECT_M), not at the headless
default (0, 0, 1) right above the drones' start positions: the metrics only see hand − drone differences,
which a translation leaves unchanged. One launch serves every controller of a setpoint mode and tracking
mode; a new one restarts the nodes (both are swarm node parameters).
"""
import atexit
import contextlib
import math
import os
import signal
import subprocess
import tempfile
import threading
import time
from dataclasses import fields, replace

import numpy as np
import yaml

from dandelion.experiment.metrics import RunLog
from dandelion.experiment.stacks import SquareConfig, Stack
from dandelion.ros import contract
from dandelion.testing.roscore import private_roscore

PACKAGE_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
SQUARE_START_M = (-0.5, 0.0, 0.7)


def control_to_dict(params) -> dict:
    """ControlParams -> swarm.yaml's control sections (what ControlParams.from_dict reads back)."""
    def plain(v):
        if hasattr(v, "value") and not isinstance(v, (int, float)):
            return v.value
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v
    out = {}
    for sec in ("impedance", "apf", "safety", "formation", "follow"):
        obj = getattr(params, sec)
        out[sec] = {f.name: plain(getattr(obj, f.name)) for f in fields(obj)}
    out["graphs"] = {k: [list(e) for e in v] for k, v in params.graphs.items()}
    return out


class RosStack(Stack):
    name = "ros"

    def __init__(self, log_dir=None, ready_timeout_s=90.0):
        self.master_uri = None
        self._master = contextlib.ExitStack()
        self.launch = None
        self.mode = None
        self.ready_timeout_s = ready_timeout_s
        self.log_dir = log_dir or tempfile.mkdtemp(prefix="dandelion-ros-stack-")
        self._lock = threading.Lock()
        self._recording = None
        self._state = None
        atexit.register(self.close)

    # ---- the stack's processes -------------------------------------------------------------------------
    def _start(self, config: SquareConfig, controller: str):
        mode = config.params.follow.setpoint_mode.value
        tracking = config.params.follow.tracking
        if self.launch is not None and self.mode == (mode, tracking):
            return
        self._stop_launch()
        if self.master_uri is None:
            # One master for the stack's lifetime, started here rather than by `roslaunch -p`: roslaunch gives
            # its own master only 10 s to come up, which a loaded 2-core machine can miss; and a master that
            # outlives a relaunch (position -> full-state) keeps this process's registrations valid.
            self.master_uri = self._master.enter_context(private_roscore(log_dir=self.log_dir))
        with open(os.path.join(PACKAGE_ROOT, "config", "swarm.yaml")) as f:
            swarm = yaml.safe_load(f)
        swarm.update(control_to_dict(config.params))
        swarm["topology"] = controller
        # The hand is steered by this process; the session ends only by proximity.
        yaml_path = os.path.join(self.log_dir, f"swarm-{mode}-{tracking}.yaml")
        with open(yaml_path, "w") as f:
            yaml.safe_dump(swarm, f)
        env = dict(os.environ, ROS_LOG_DIR=os.path.join(self.log_dir, "log"))
        log = open(os.path.join(self.log_dir, f"roslaunch-{mode}-{tracking}.log"), "w")
        cmd = ["roslaunch", "dandelion", "sim.launch", "headless:=true", "hand:=false",
               "bag:=false", "haptics:=false", "bridge:=false", f"topology:={controller}",
               f"setpoint_mode:={mode}", f"tracking:={tracking}", f"swarm_yaml:={yaml_path}"]
        self.launch = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.mode = (mode, tracking)
        self._init_ros()
        self._wait(lambda: self._state is not None and self._health_ok(), self.ready_timeout_s,
                   f"the stack did not come up (see {log.name})")

    def _init_ros(self):
        import rospy
        from geometry_msgs.msg import TransformStamped
        from std_msgs.msg import Bool
        from dandelion.msg import DroneHealth, SwarmState
        if getattr(self, "_ros", False):
            return
        rospy.init_node("square_experiment", anonymous=True, disable_signals=True)
        self._rospy = rospy
        self._hand_pub = rospy.Publisher(contract.vicon_topic(contract.HAND_SUBJECT), TransformStamped,
                                         queue_size=10, tcp_nodelay=True)
        self._prox_pub = rospy.Publisher(contract.PROXIMITY, Bool, queue_size=10, latch=True)
        self._health = {}
        rospy.Subscriber(contract.STATE, SwarmState, self._on_state, queue_size=50)
        for i in range(1, 17):
            rospy.Subscriber(contract.drone_health_topic(contract.drone_name(i)), DroneHealth, self._on_health, queue_size=5)
        self._ros = True

    def _on_state(self, msg):
        with self._lock:
            self._state = msg
            if self._recording is not None:
                self._recording.append((msg.header.stamp.to_sec(), msg))

    def _on_health(self, msg):
        self._health[msg.name] = msg

    def _health_ok(self):
        st = self._state
        return st is not None and all(d.name in self._health and self._health[d.name].link_up for d in st.drones)

    def _wait(self, cond, timeout_s, what):
        t0 = time.monotonic()
        while not cond():
            if self.launch is not None and self.launch.poll() is not None:
                raise RuntimeError(f"ros stack: roslaunch exited ({self.launch.returncode}) while waiting: {what}")
            if time.monotonic() - t0 > timeout_s:
                raise RuntimeError(f"ros stack: timeout after {timeout_s:.0f} s: {what}")
            time.sleep(0.02)

    def _stop_launch(self):
        if self.launch is None:
            return
        try:
            os.killpg(self.launch.pid, signal.SIGINT)
            self.launch.wait(timeout=30)
        except Exception:
            try:
                os.killpg(self.launch.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.launch.wait()
        self.launch = None
        self._state = None

    def close(self):
        self._stop_launch()
        self._master.close()
        self.master_uri = None

    # ---- one run ---------------------------------------------------------------------------------------
    def _publish_hand(self, pos):
        from geometry_msgs.msg import TransformStamped
        m = TransformStamped()
        m.header.stamp = self._rospy.Time.now()
        m.header.frame_id = "world"
        m.child_frame_id = contract.HAND_SUBJECT
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = map(float, pos)
        m.transform.rotation.w = 1.0
        self._hand_pub.publish(m)

    def _hold_hand(self, pos, seconds, until=None):
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            self._publish_hand(pos)
            if until is not None and until():
                return True
            time.sleep(0.01)
        return until is None

    def fly(self, controller: str, config: SquareConfig, seed: int) -> RunLog:
        from std_msgs.msg import Bool
        from dandelion.srv import SetTopology
        self._start(config, controller)
        rospy = self._rospy
        traj = replace(config.trajectory, start_m=SQUARE_START_M)
        p0 = traj.sample(np.array([0.0]))[0][0]
        rospy.wait_for_service(contract.SET_TOPOLOGY, timeout=10)
        res = rospy.ServiceProxy(contract.SET_TOPOLOGY, SetTopology)(controller)
        if not res.success:
            raise ValueError(f"ros stack: set_topology {controller}: {res.message}")
        if not self._hold_hand(p0, 30.0, until=lambda: self._state.state == "IDLE"):
            raise RuntimeError(f"ros stack: swarm not IDLE before the run ({self._state.state})")
        self._prox_pub.publish(Bool(True))
        if not self._hold_hand(p0, 60.0, until=lambda: self._state.state == "FOLLOW"):
            raise RuntimeError(f"ros stack: swarm did not reach FOLLOW (state {self._state.state}, "
                               f"last event {self._state.last_event})")
        self._hold_hand(p0, 1.5)
        with self._lock:
            self._recording = []
        t0 = rospy.get_time()
        dt = 1.0 / 100.0
        k = 0
        while True:
            t = t0 + k * dt
            now = rospy.get_time()
            if t > now:
                time.sleep(t - now)
            tau = rospy.get_time() - t0
            if tau > traj.duration_s + config.tail_s:
                break
            self._publish_hand(traj.sample(np.array([min(tau, traj.duration_s)]))[0][0])
            k += 1
        with self._lock:
            rec, self._recording = self._recording, None
        states = {m.state for _, m in rec}
        self._prox_pub.publish(Bool(False))
        self._hold_hand(traj.sample(np.array([traj.duration_s]))[0][0], 60.0,
                        until=lambda: self._state.state == "IDLE")
        if states != {"FOLLOW"}:
            left = [f"{t - t0:.2f} s {a.state} -> {b.state} ({b.last_event})"
                    for (_, a), (t, b) in zip(rec, rec[1:]) if b.state != a.state]
            raise RuntimeError(f"ros stack: the swarm left FOLLOW during the run (states {sorted(states)}: "
                               f"{'; '.join(left)}; logs in {self.log_dir})")
        t = np.array([s for s, _ in rec]) - t0
        keep = np.concatenate([[True], np.diff(t) > 0])
        rec = [r for r, k2 in zip(rec, keep) if k2]
        t = t[keep]
        hand = np.array([[m.hand.position.x, m.hand.position.y, m.hand.position.z] for _, m in rec])
        drones = np.array([[[d.position.x, d.position.y, d.position.z] for d in m.drones] for _, m in rec])
        from dandelion.core.formation import formation_offsets
        p = config.params
        offsets = formation_offsets(len(p.formation.offsets_m), p.formation)
        return RunLog(t, hand, drones, offsets, controller=controller, setpoint_mode=p.follow.setpoint_mode.value,
                      seed=seed, safety_counts={})
