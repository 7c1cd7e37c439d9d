"""sim_crazyflies node: the software Crazyflies inside a launch file, plus their truth as ROS topics.

Runs a dandelion.sim.server.SimServer (cflib connects over udp://127.0.0.1:<port>), publishes the true
poses as vicon_bridge does (``/vicon/cf<i>/cf<i>``, geometry_msgs/TransformStamped, frame "world",
child_frame_id cf<i>) and every vibromotor edge on ``/sim/vibration`` (dandelion/VibrationEdge, stamped
with the ROS time of the edge), and what each firmware did on its own (watchdog level-out and lock, crash,
end of a land) on ``/sim/events`` (std_msgs/String "<drone> <sim time s> <text>"). Faults are switched at run time from ``/sim/fault`` (std_msgs/String,
"<drone> <action> [value]", see SimServer.apply_fault_command), e.g. ``rostopic pub -1 /sim/fault
std_msgs/String "cf2 hang"``.

Params (private):
  ~config            path to a Crazyswarm-style crazyflies.yaml: ids, initialPosition and UDP ports from it
  ~count             number of drones when no ~config/~ids (default 3)
  ~ids               list of drone ids (default 1..count); names cf<id>
  ~radio             with ~config: only the drones of this radio (drones sharing a channel share a radio, 0, 1, ...
                     by first appearance), one process per radio as the crazyflie node runs; unset = every drone.
                     Their ports stay the file's (base_port + index in the whole file), so the processes of
                     different radios never collide; ~names/~uris list this process's drones only
  ~n_radios          with ~radio: the number of per-radio processes the launch starts (checked against the file)
  ~base_port         UDP port of the first drone (default 19850); drone k listens on base_port + k;
                     0 binds free ports, also with ~config. The node sets ~uris and ~names once it listens
                     (the crazyflie node's ~uris_from reads them).
  ~host              address to bind (default 127.0.0.1)
  ~initial_positions list of [x, y, z] (m, world) per drone (default: from ~config, else a line on x)
  ~mocap_rate_hz     pose publishing rate (default 100)
  ~mocap_noise_m     std of the position noise added to the published poses (default 0.001)
  ~frame_id          default "world"
  ~physics_hz        default 500;  ~seed  default 0
  ~realtime          default true: the physics thread at SCHED_FIFO 10, else nice -10, where permitted
  ~firmware          stock (default: Bitcraze's buzzer deck, sound.* on its 10 ms tick) | dandelion (the paper's
                     modified firmware: vibro.freq / vibro.duty applied at once); launch/sim.launch passes dandelion
  ~vibromotors       motor types (default the package's config/vibromotors.yaml); ~motor_type a name in it
                     (default its `default`); ~felt_threshold fraction of rated speed (default the file's, 0.5)
  ~vibromotor_batch_s  how much of the 500 Hz speed signal one /sim/vibromotor message carries (default 0.02)

Service ``~stats`` (std_srvs/Trigger): message = JSON {drone: SimServer.link_stats} for this process's drones:
each link's datagram counts and faults and what the firmware received since its boot (``setpoints``: streamed
setpoints, ``extpos``), what the tests count delivered setpoints with.

The vibromotor model (dandelion.sim.vibromotor) follows each motor pin: /sim/felt (VibrationEdge, stamped with
the ROS time of the crossing, on = felt onset, freq_hz = the motor's rotation rate then) and /sim/vibromotor
(VibromotorSpeed: every drone's speed at every physics tick, in batches).
"""
import json
import math
import os
import queue
import threading
import time
from urllib.parse import urlparse

import numpy as np
import rospy
from geometry_msgs.msg import TransformStamped
from std_msgs.msg import String
from std_srvs.srv import Trigger, TriggerResponse

from dandelion.config import ConfigError
from dandelion.drivers.config import FREE_PORTS, SIM_URI_TEMPLATE, load_crazyflies, select_radio
from dandelion.msg import VibrationEdge, VibromotorSpeed
from dandelion.ros import contract
from dandelion.sim.server import DEFAULT_BASE_PORT, SimServer
from dandelion.sim.vibromotor import FeltEdge, load_vibromotors

DEFAULT_VIBROMOTORS = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                    "..", "..", "..", "config", "vibromotors.yaml"))

def sim_layout(params: dict):
    """(ids, initial_positions, ports or None, base_port) from the node's params; ValueError names the
    problem. With ~config, crazyflies.yaml decides ids, positions and (for udp:// URIs) ports, unless
    ~base_port is 0: then every drone gets a free port (ports None), whatever the file says. With ~radio
    (needs ~config) only that radio's drones (dandelion.drivers.config.select_radio, ConfigError)."""
    base_port = int(params.get("base_port", DEFAULT_BASE_PORT))
    if not 0 <= base_port <= 65535:
        raise ValueError(f"~base_port must be 0 (free ports) or a UDP port, got {base_port}")
    free = base_port == FREE_PORTS
    path = params.get("config")
    if path:
        # With free ports the file's base only checks its URIs; the ports are the ones bound at start.
        cfg = load_crazyflies(path, uri_template=SIM_URI_TEMPLATE, base_port=None if free else base_port)
        cfg = select_radio(cfg, params.get("radio"), params.get("n_radios"), f"{path} (~radio)")
        ids = [c.id for c in cfg.crazyflies]
        pos = [list(c.initial_position_m) for c in cfg.crazyflies]
        ports = []
        for c in cfg.crazyflies:
            u = urlparse(c.uri)
            if u.scheme != "udp" or not u.port:
                raise ValueError(f"{path}: {c.name} has URI {c.uri}; the sim serves udp:// URIs only")
            ports.append(u.port)
        if "initial_positions" in params:
            pos = params["initial_positions"]
        return ids, pos, None if free else ports, base_port
    if params.get("radio", "") != "":
        raise ValueError("~radio needs ~config (the crazyflies.yaml whose channels make the radios)")
    ids = params.get("ids")
    if ids is None:
        count = int(params.get("count", 3))
        if count < 1:
            raise ValueError(f"~count must be >= 1, got {count}")
        ids = list(range(1, count + 1))
    ids = [int(i) for i in ids]
    pos = params.get("initial_positions")
    return ids, pos, None, base_port


class SimNode:
    def __init__(self):
        p = {k: rospy.get_param("~" + k) for k in ("config", "count", "ids", "base_port", "initial_positions",
                                                    "radio", "n_radios")
             if rospy.has_param("~" + k)}
        ids, pos, ports, base_port = sim_layout(p)
        # Faults for the drones of another radio's process arrive here too (one /sim/fault topic): not ours.
        self.elsewhere = set()
        if p.get("radio", "") != "":
            self.elsewhere = set(load_crazyflies(p["config"], uri_template=SIM_URI_TEMPLATE).names) - \
                {contract.drone_name(i) for i in ids}
        vm = load_vibromotors(rospy.get_param("~vibromotors", DEFAULT_VIBROMOTORS))
        self.motor_type = vm.motor(rospy.get_param("~motor_type", ""))
        self.felt_threshold = float(rospy.get_param("~felt_threshold", vm.felt_threshold))
        if not (math.isfinite(self.felt_threshold) and 0 < self.felt_threshold <= 1):
            raise ValueError(f"~felt_threshold must be in (0, 1] (fraction of rated speed), got {self.felt_threshold}")
        self.batch_s = float(rospy.get_param("~vibromotor_batch_s", 0.02))
        if not (math.isfinite(self.batch_s) and 0 < self.batch_s <= 1):
            raise ValueError(f"~vibromotor_batch_s must be in (0, 1] s, got {self.batch_s}")
        self.server = SimServer(ids=ids, base_port=base_port, ports=ports,
                                host=rospy.get_param("~host", "127.0.0.1"), initial_positions=pos,
                                physics_hz=float(rospy.get_param("~physics_hz", 500.0)),
                                seed=int(rospy.get_param("~seed", 0)),
                                firmware=str(rospy.get_param("~firmware", "stock")),
                                motor_type=self.motor_type, felt_threshold=self.felt_threshold,
                                elevate=bool(rospy.get_param("~realtime", True)))
        self.rate_hz = float(rospy.get_param("~mocap_rate_hz", 100.0))
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"~mocap_rate_hz must be in (0, 1000], got {self.rate_hz}")
        self.noise_m = float(rospy.get_param("~mocap_noise_m", 0.001))
        self.frame_id = rospy.get_param("~frame_id", "world")
        self.rng = np.random.default_rng(int(rospy.get_param("~seed", 0)) + 7)
        names = self.server.names
        self.pose_pubs = [rospy.Publisher(contract.vicon_topic(nm), TransformStamped, queue_size=10)
                          for nm in names]
        self.vib_pub = rospy.Publisher(contract.SIM_VIBRATION, VibrationEdge, queue_size=100)
        self.event_pub = rospy.Publisher(contract.SIM_EVENTS, String, queue_size=100)
        self.edges = queue.Queue()
        self.server.add_edge_listener(self.edges.put)
        self.felt_pub = rospy.Publisher(contract.SIM_FELT, VibrationEdge, queue_size=100)
        self.speed_pub = rospy.Publisher(contract.SIM_VIBROMOTOR, VibromotorSpeed, queue_size=50)
        self.server.add_felt_listener(self.edges.put)
        self.speeds = queue.Queue()
        self.server.add_speed_listener(lambda t, sp: self.speeds.put((t, sp)))
        self.fault_sub = rospy.Subscriber(contract.SIM_FAULT, String, self.on_fault, queue_size=10)
        self.stats_srv = rospy.Service("~stats", Trigger, self.on_stats)
        self._stop = threading.Event()
        self.server.start()
        for nm, uri in zip(names, self.server.uris):
            rospy.loginfo(f"sim_crazyflies: {nm} at {uri} ({self.server.firmware_kind} firmware)")
        # Where the drones listen (with ~base_port 0 the ports are picked free): ~uris, ~names.
        # ~uris last: readers (tests, the crazyflie node's ~uris_from) take it as "the sim is up"
        rospy.set_param("~names", list(names))
        rospy.set_param("~uris", self.server.uris)
        rospy.loginfo(f"sim_crazyflies: vibromotor {self.motor_type.name} ({self.motor_type.part}), felt at "
                      f"{self.felt_threshold:g} of rated speed; physics {self.server.physics_hz:g} Hz, "
                      f"priority {self.server.priority}")
        self._threads = [threading.Thread(target=self._mocap_loop, name="sim-mocap", daemon=True),
                         threading.Thread(target=self._edge_loop, name="sim-edges", daemon=True),
                         threading.Thread(target=self._speed_loop, name="sim-vibromotor", daemon=True),
                         threading.Thread(target=self._event_loop, name="sim-events", daemon=True)]
        for t in self._threads:
            t.start()

    def on_stats(self, _req):
        stats = {nm: self.server.link_stats(nm) for nm in self.server.names}
        return TriggerResponse(success=True, message=json.dumps(stats, sort_keys=True))

    def on_fault(self, msg: String):
        drone = (msg.data.split() or [""])[0]
        if drone in self.elsewhere or (drone.isdigit() and contract.drone_name(int(drone)) in self.elsewhere):
            rospy.logdebug(f"sim_crazyflies: fault for {drone}: another radio's process serves it")
            return
        try:
            done = self.server.apply_fault_command(msg.data)
            rospy.loginfo(f"sim_crazyflies: fault {done}")
        except (ValueError, KeyError) as exc:
            rospy.logwarn(f"sim_crazyflies: refused fault command on {contract.SIM_FAULT}: {exc}")

    def _mocap_loop(self):
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        names = self.server.names
        while not self._stop.is_set() and not rospy.is_shutdown():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            next_t += period
            if now - next_t > 1.0:
                next_t = now + period
            t = self.server.truth()
            stamp = rospy.Time.now()
            pos = t.position
            if self.noise_m > 0:
                pos = pos + self.rng.standard_normal(pos.shape) * self.noise_m
            for k, nm in enumerate(names):
                m = TransformStamped()
                m.header.stamp = stamp
                m.header.frame_id = self.frame_id
                m.child_frame_id = nm
                m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = pos[k].tolist()
                q = t.quaternion[k]
                m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z, m.transform.rotation.w = \
                    q.tolist()
                try:
                    self.pose_pubs[k].publish(m)
                except rospy.ROSException:
                    return

    def _edge_loop(self):
        while not self._stop.is_set():
            try:
                e = self.edges.get(timeout=0.2)
            except queue.Empty:
                continue
            m = VibrationEdge()
            # The edge's monotonic time, moved onto the ROS clock.
            m.header.stamp = self._ros_time(e.time_s)
            m.drone = e.drone
            m.on = e.on
            felt = isinstance(e, FeltEdge)
            m.freq_hz = abs(e.speed) * self.motor_type.rated_freq_hz if felt else e.freq_hz
            try:
                (self.felt_pub if felt else self.vib_pub).publish(m)
            except rospy.ROSException:
                return

    @staticmethod
    def _ros_time(t_mono):
        return rospy.Time.now() - rospy.Duration.from_sec(max(0.0, time.monotonic() - t_mono))

    def _speed_loop(self):
        """Batches of the per-tick speed samples on /sim/vibromotor."""
        names = list(self.server.names)
        mt = self.motor_type
        while not self._stop.is_set():
            self._stop.wait(self.batch_s)
            batch = []
            while True:
                try:
                    batch.append(self.speeds.get_nowait())
                except queue.Empty:
                    break
            if not batch:
                continue
            m = VibromotorSpeed()
            t0 = batch[0][0]
            m.header.stamp = self._ros_time(t0)
            m.drones = names
            m.sample_offset_s = [t - t0 for t, _ in batch]
            m.speed = [v for _, sp in batch for v in sp]
            m.amplitude_g = [mt.amplitude_g(v) for v in m.speed]
            m.rated_speed_rpm = mt.rated_speed_rpm
            m.motor_type = mt.name
            m.felt_threshold = self.felt_threshold
            try:
                self.speed_pub.publish(m)
            except rospy.ROSException:
                return

    def _event_loop(self, period_s=0.05):
        """Every firmware's own actions (watchdog level-out and lock, crash, land end) on /sim/events,
        with the sim time they happened at. A reboot gives a drone a new firmware: its events start over."""
        seen = {}
        while not self._stop.wait(period_s):
            for nm in self.server.names:
                fw = self.server.firmware(nm)
                if seen.get(nm, (None,))[0] is not fw:
                    seen[nm] = (fw, 0)
                n = len(fw.events)
                for t, text in fw.events[seen[nm][1]:n]:
                    try:
                        self.event_pub.publish(String(data=f"{nm} {t:.4f} {text}"))
                    except rospy.ROSException:
                        return
                seen[nm] = (fw, n)

    def shutdown(self):
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)
        self.server.stop()


def main():
    rospy.init_node("sim_crazyflies")
    try:
        node = SimNode()
    except (ValueError, OSError, ConfigError) as exc:
        rospy.logfatal(f"sim_crazyflies: {exc}")
        raise SystemExit(2)
    rospy.on_shutdown(node.shutdown)
    period = float(rospy.get_param("~status_period_s", 10.0))
    while not rospy.is_shutdown():
        rospy.sleep(period)
        if not rospy.is_shutdown():
            rospy.loginfo(f"sim_crazyflies: {node.server.status_line()}")
