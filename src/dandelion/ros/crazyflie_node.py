"""The crazyflie node: owns the cflib driver (dandelion.drivers.cflib_driver) and wires it to ROS. Thin.

Params (private):
  ~crazyflies_yaml   path of crazyflies.yaml (default: the package's config/crazyflies.yaml)
  ~uri_template      override the file's URI template (sim: "udp://127.0.0.1:{port}"); "" keeps the file's
  ~base_port         first UDP port of the software Crazyflies (with uri_template's {port}); 0: the sim
                     picked free ports, so ~uris_from must be set
  ~uris_from         namespace of a sim node (e.g. /sim_crazyflies): take each drone's URI from its ~names
                     and ~uris params once set (the sim may pick free ports); "" (default) = off
  ~radio             serve only the drones of this radio (crazyflies.yaml: drones sharing a channel share a
                     radio, 0, 1, ... by first appearance); unset or "" (default) = every drone. The launch files
                     name the process of radio k contract.crazyflie_node_name(k), `crazyflie_radio<k>`
  ~n_radios          with ~radio: how many per-radio processes the launch starts; refused unless it is the
                     file's number of radios (so no drone is left unserved); unset = not checked
  ~<DriverSettings field>  any driver setting, e.g. ~setpoint_rate_hz, ~extpos_rate_hz, ~link_timeout_s,
                     ~toc_cache_dir, ~battery_low_v (see dandelion.drivers.config.DriverSettings)
  ~takeoff_height_m (0.5), ~takeoff_duration_s (2.0), ~pose_rate_hz (50), ~health_rate_hz (5), ~frame_id (world),
  ~reconnect_period_s (2.0; 0 = never retry failed or lost links)
Topics per drone cf<id>: in /cf<id>/cmd_full_state (dandelion/DroneCommand; its header.stamp, the ROS time the
  sender issued it, decides whether it may take a landing drone back: docs/driver.md "Taking a drone back from
  its land"), /cf<id>/vibration
  (dandelion/VibrationCommand), /vicon/cf<id>/cf<id> (geometry_msgs/TransformStamped, forwarded as extpos);
  out /cf<id>/pose (geometry_msgs/PoseStamped, the drone's own estimate), /cf<id>/health (dandelion/DroneHealth).
Services, Crazyswarm's names and request fields (docs/driver.md "Scripted flights"): per drone /cf<id>/takeoff,
  /land (dandelion/Takeoff, Land), /go_to (GoTo), /upload_trajectory (UploadTrajectory), /start_trajectory
  (StartTrajectory), /set_group_mask (SetGroupMask), /notify_setpoints_stop (NotifySetpointsStop), /emergency
  (std_srvs/Trigger); for all drones ~takeoff, ~land, ~go_to, ~start_trajectory, ~emergency (/crazyflie/... as the
  launch files name the node; the swarm node calls takeoff, land and emergency: contract.DRIVER_SERVICES).
  A takeoff height or duration of 0 takes ~takeoff_height_m / ~takeoff_duration_s; a land duration of 0 takes
  ~land_duration_s. Responses: success, and a message naming what was sent or why it was refused. A land through
  a service may be taken back by a setpoint stamped more than ~land_take_back_margin_s after it arrived; the
  land this node sends on shutdown and the driver's own lands (battery critical, hold timeout) are final.
"""
import math
import os
import threading
import time
from dataclasses import fields

import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped
from std_srvs.srv import Trigger, TriggerResponse

from dandelion.config import ConfigError
from dandelion.core.setpoint import SetpointMode
from dandelion.drivers.base import FlightMode
from dandelion.drivers.cflib_driver import CflibSwarm
from dandelion.drivers.config import DriverSettings, driver_base_port, load_crazyflies, select_radio, with_uris
from dandelion.drivers.hl_checks import TrajectoryPiece
from dandelion.msg import DroneCommand, DroneHealth, VibrationCommand
from dandelion.srv import (GoTo, GoToResponse, Land, LandResponse, NotifySetpointsStop, NotifySetpointsStopResponse,
                           SetGroupMask, SetGroupMaskResponse, StartTrajectory, StartTrajectoryResponse, Takeoff,
                           TakeoffResponse, UploadTrajectory, UploadTrajectoryResponse)
from dandelion.ros import contract

PACKAGE_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
REFUSAL_LOG_PERIOD_S = 2.0   # a drone's refused setpoints: logged at once when the reason changes, else this often


def issued_on_driver_clock(stamp, driver_now_s: float):
    """When a message stamped `stamp` (ROS time) was issued, on the driver's clock: the driver's now minus the
    stamp's age on this host's ROS clock. None for an unstamped message (stamp 0)."""
    if stamp.is_zero():
        return None
    return driver_now_s - (rospy.Time.now() - stamp).to_sec()


def health_msg(h, uri, stamp) -> DroneHealth:
    m = DroneHealth()
    m.header.stamp = stamp
    m.name, m.uri, m.link_state, m.link_up = h.name, uri, h.link_state.value, h.link_up
    m.last_packet_age_s = -1.0 if h.last_packet_age_s is None else h.last_packet_age_s
    m.battery_v = h.battery_v if math.isfinite(h.battery_v) else -1.0
    m.battery_state, m.pm_state, m.supervisor_info = int(h.battery_state), h.pm_state, h.supervisor_info
    m.flying, m.flight_mode = h.flying, h.flight_mode.value
    m.setpoint_age_s = -1.0 if h.setpoint_age_s is None else h.setpoint_age_s
    m.extpos_age_s = -1.0 if h.extpos_age_s is None else h.extpos_age_s
    m.vibration_mode, m.vibration_freq_hz = h.vibration_mode, h.vibration_freq_hz
    m.vibration_actuator = h.vibration_actuator
    m.health, m.last_event = h.summary, h.last_event
    return m


class CrazyflieNode:
    def __init__(self):
        path = rospy.get_param("~crazyflies_yaml", os.path.join(PACKAGE_ROOT, "config", "crazyflies.yaml"))
        template = rospy.get_param("~uri_template", "") or None
        base_port = rospy.get_param("~base_port", None)
        settings_in = {f.name: rospy.get_param("~" + f.name) for f in fields(DriverSettings)
                       if rospy.has_param("~" + f.name)}
        uris_from = rospy.get_param("~uris_from", "")
        self.config = load_crazyflies(path, uri_template=template,
                                      base_port=driver_base_port(base_port, uris_from, rospy.get_name()))
        self.radio = rospy.get_param("~radio", None)
        self.radio = None if self.radio == "" else self.radio
        self.config = select_radio(self.config, self.radio, rospy.get_param("~n_radios", None), rospy.get_name())
        self._check_name()
        if uris_from:
            self.config = with_uris(self.config, self._wait_for_sim_uris(uris_from), f"{uris_from}/uris")
        self.settings = DriverSettings.from_dict(rospy.get_name(), settings_in, section="params")
        self.takeoff_height_m = float(rospy.get_param("~takeoff_height_m", 0.5))
        self.takeoff_duration_s = float(rospy.get_param("~takeoff_duration_s", 2.0))
        self.frame_id = rospy.get_param("~frame_id", "world")
        self.swarm = CflibSwarm(self.config, self.settings)
        self.by_name = self.config.by_name()
        self._pose_pubs = {}
        self._health_pubs = {}
        self._subs, self._srvs = [], []
        for c in self.config.crazyflies:
            n = c.name
            self._pose_pubs[n] = rospy.Publisher(contract.drone_pose_topic(n), PoseStamped, queue_size=10)
            self._health_pubs[n] = rospy.Publisher(contract.drone_health_topic(n), DroneHealth, queue_size=10, latch=True)
        self._last_kind = {}
        self._refusal_logged = {}        # drone -> (reason, monotonic time) of its last logged refused setpoint
        self.swarm.add_listener(self.on_event)
        rospy.loginfo("crazyflie: %sconnecting %d drones: %s",
                      "" if self.radio is None else f"radio {self.radio}: ", len(self.config.crazyflies),
                      ", ".join(f"{c.name}={c.uri}" for c in self.config.crazyflies))
        result = self.swarm.connect()
        up = [n for n, ok in result.items() if ok]
        rospy.loginfo("crazyflie: %d/%d drones connected in %.2f s (%s)", len(up), len(result),
                      self.swarm.connect_time_s, ", ".join(up) or "none")
        for n, ok in result.items():
            if not ok:
                rospy.logerr("crazyflie: %s (%s) did not connect; the others fly without it", n, self.by_name[n].uri)
        for c in self.config.crazyflies:
            n, d = c.name, self.swarm.drones[c.name]
            self._subs.append(rospy.Subscriber(contract.drone_cmd_topic(c.id), DroneCommand,
                                               self.on_command, callback_args=d, queue_size=1, tcp_nodelay=True))
            self._subs.append(rospy.Subscriber(contract.drone_vibration_topic(c.id), VibrationCommand,
                                               self.on_vibration, callback_args=d, queue_size=10, tcp_nodelay=True))
            self._subs.append(rospy.Subscriber(contract.vicon_topic(n), TransformStamped, self.on_mocap,
                                               callback_args=d, queue_size=1, tcp_nodelay=True))
            self._advertise(contract.drone_service, n)
        self._advertise(lambda _, service: "~" + service, None)
        self._pose_timer = rospy.Timer(rospy.Duration(1.0 / float(rospy.get_param("~pose_rate_hz", 50.0))),
                                       self.publish_poses)
        self._health_timer = rospy.Timer(rospy.Duration(1.0 / float(rospy.get_param("~health_rate_hz", 5.0))),
                                         self.publish_health)
        self.publish_health(None)
        self._closed = False
        self._close_lock = threading.Lock()
        rospy.on_shutdown(self.shutdown)
        # cflib never reconnects by itself (crtp.md "Link loss"): retry failed and lost links.
        self.reconnect_period_s = float(rospy.get_param("~reconnect_period_s", 2.0))
        if self.reconnect_period_s > 0:
            threading.Thread(target=self._reconnect_loop, name="crazyflie-reconnect", daemon=True).start()

    def _check_name(self):
        """The swarm node calls the process of radio k by its contract name: say so if this one differs."""
        want = contract.crazyflie_node_name(self.radio)
        have = rospy.get_name().rsplit("/", 1)[-1]
        if have != want:
            rospy.logwarn("crazyflie: this node is %s but serves %s: the swarm node calls /%s/{takeoff,land,"
                          "emergency}; start it as %s", rospy.get_name(),
                          "every drone" if self.radio is None else f"radio {self.radio}", want, want)

    def _reconnect_loop(self):
        while not rospy.is_shutdown() and not self._closed:
            rospy.rostime.wallsleep(self.reconnect_period_s)
            if self._closed or rospy.is_shutdown():
                return
            for n, ok in self.swarm.reconnect().items():
                if ok:
                    rospy.logwarn("crazyflie: %s reconnected", n)

    @staticmethod
    def _wait_for_sim_uris(ns, timeout_s=30.0):
        """<ns>/names and <ns>/uris as the sim node sets them once its ports are bound (free ports in tests)."""
        deadline = rospy.get_time() + timeout_s
        while not rospy.is_shutdown():
            if rospy.has_param(ns + "/uris") and rospy.has_param(ns + "/names"):
                names, uris = rospy.get_param(ns + "/names"), rospy.get_param(ns + "/uris")
                if len(names) != len(uris):
                    raise ConfigError(ns, "uris", f"{len(uris)} URIs for {len(names)} names")
                return dict(zip(names, uris))
            if rospy.get_time() > deadline:
                raise ConfigError(ns, "uris", f"not set within {timeout_s:.0f} s (is the sim node running?)")
            rospy.rostime.wallsleep(0.1)
        raise SystemExit(0)

    # ---- inputs --------------------------------------------------------------------------------------
    def on_command(self, msg: DroneCommand, drone):
        mode = SetpointMode.FULL_STATE if msg.mode == DroneCommand.FULL_STATE else SetpointMode.POSITION
        p, v, a = msg.position, msg.velocity, msg.acceleration
        issued_s = issued_on_driver_clock(msg.header.stamp, drone.clock())
        if drone.send_setpoint((p.x, p.y, p.z), (v.x, v.y, v.z), (a.x, a.y, a.z), msg.yaw_deg, mode, issued_s):
            self._refusal_logged.pop(drone.name, None)
            return
        why, now = drone.stream_refusal, time.monotonic()
        key = "malformed" if why.startswith("malformed") else why      # a malformed one names its values
        last = self._refusal_logged.get(drone.name)
        if last is None or last[0] != key or now - last[1] >= REFUSAL_LOG_PERIOD_S:
            self._refusal_logged[drone.name] = (key, now)
            rospy.logwarn(f"crazyflie: {drone.name}: setpoint ignored: {why}")

    def on_vibration(self, msg: VibrationCommand, drone):
        mode = drone.set_vibration(msg.on, msg.freq_hz, msg.duration_s)
        rospy.logdebug("crazyflie: %s vibration on=%s %.1f Hz %.2f s -> %s", drone.name, msg.on, msg.freq_hz,
                       msg.duration_s, mode)
        if mode in ("refused", "unavailable"):
            rospy.logwarn_throttle(2.0, f"crazyflie: {drone.name}: vibration command {mode} "
                                        f"(on={msg.on} freq_hz={msg.freq_hz} duration_s={msg.duration_s})")

    def on_mocap(self, msg: TransformStamped, drone):
        t, q = msg.transform.translation, msg.transform.rotation
        if not drone.send_extpose((t.x, t.y, t.z), (q.x, q.y, q.z, q.w)):
            if drone.usable:
                rospy.logwarn_throttle(2.0, f"crazyflie: {drone.name}: mocap pose dropped (non-finite or "
                                            f"non-unit quaternion)")

    # ---- services (Crazyswarm's names and request fields; docs/driver.md "Scripted flights") -------------
    def _advertise(self, name_of, drone):
        """Per drone (drone = its name): every contract.DRONE_SERVICES entry at /<drone>/<service>; for all drones
        (drone None): contract.NODE_SERVICES at ~<service>."""
        names = None if drone is None else [drone]
        handlers = {
            "takeoff": (Takeoff, lambda r: self.do_takeoff(names, r)),
            "land": (Land, lambda r: self.do_land(names, r)),
            "go_to": (GoTo, lambda r: self.do_go_to(names, r)),
            "start_trajectory": (StartTrajectory, lambda r: self.do_start_trajectory(names, r)),
            "emergency": (Trigger, lambda r: self.do_emergency(names)),
            "upload_trajectory": (UploadTrajectory, lambda r: self.do_upload_trajectory(drone, r)),
            "set_group_mask": (SetGroupMask, lambda r: self.do_set_group_mask(drone, r)),
            "notify_setpoints_stop": (NotifySetpointsStop, lambda r: self.do_notify_setpoints_stop(drone, r)),
        }
        for service in (contract.NODE_SERVICES if drone is None else contract.DRONE_SERVICES):
            srv, fn = handlers[service]
            self._srvs.append(rospy.Service(name_of(drone, service), srv, fn))

    def _names(self, names):
        return list(self.swarm.drones) if names is None else names

    def do_takeoff(self, names, req):
        height = req.height if req.height != 0 else self.takeoff_height_m
        duration = req.duration.to_sec() if not req.duration.is_zero() else self.takeoff_duration_s
        res = {n: self.swarm.drones[n].takeoff(height, duration, group_mask=req.groupMask) for n in self._names(names)}
        return self._answer("takeoff", res, TakeoffResponse)

    def do_land(self, names, req):
        duration = req.duration.to_sec() if not req.duration.is_zero() else self.settings.land_duration_s
        res = {n: self.swarm.drones[n].land(duration, req.height, group_mask=req.groupMask, retakable=True)
               for n in self._names(names)}
        return self._answer("land", res, LandResponse)

    def do_go_to(self, names, req):
        g = req.goal
        res = {n: self.swarm.drones[n].go_to((g.x, g.y, g.z), math.degrees(req.yaw), req.duration.to_sec(),
                                             req.relative, req.groupMask) for n in self._names(names)}
        return self._answer("go_to", res, GoToResponse)

    def do_start_trajectory(self, names, req):
        res = {n: self.swarm.drones[n].start_trajectory(req.trajectoryId, req.timescale, req.reversed, req.relative,
                                                        req.groupMask) for n in self._names(names)}
        return self._answer(f"start_trajectory {req.trajectoryId}", res, StartTrajectoryResponse)

    def do_upload_trajectory(self, name, req):
        pieces = [TrajectoryPiece(p.duration.to_sec(), tuple(p.poly_x), tuple(p.poly_y), tuple(p.poly_z),
                                  tuple(p.poly_yaw)) for p in req.pieces]
        res = self.swarm.drones[name].upload_trajectory(req.trajectoryId, req.pieceOffset, pieces)
        return self._answer(f"upload_trajectory {req.trajectoryId}", {name: res}, UploadTrajectoryResponse)

    def do_set_group_mask(self, name, req):
        res = self.swarm.drones[name].set_group_mask(req.groupMask)
        return self._answer("set_group_mask", {name: res}, SetGroupMaskResponse)

    def do_notify_setpoints_stop(self, name, req):
        res = self.swarm.drones[name].notify_setpoints_stop(req.remainValidMillisecs, req.groupMask)
        return self._answer("notify_setpoints_stop", {name: res}, NotifySetpointsStopResponse)

    def do_emergency(self, names):
        self.swarm.emergency_stop(self._names(names))
        return TriggerResponse(success=True, message=f"emergency stop sent to {', '.join(self._names(names))}")

    def _answer(self, what, res, response):
        """One response for the drones of a call: success when at least one drone acted and none refused."""
        ok = [n for n, r in res.items() if r and not r.ignored]
        ignored = [n for n, r in res.items() if r and r.ignored]
        bad = [n for n, r in res.items() if not r]
        msg = f"{what}: " + (f"sent to {', '.join(ok)}" if ok else "no drone")
        if len(ok) == 1:
            msg += f" ({res[ok[0]].message})"
        if ignored:
            msg += f"; ignored by {', '.join(ignored)} (" + "; ".join(res[n].message for n in ignored) + ")"
        if bad:
            msg += f"; refused for {', '.join(bad)} (" + "; ".join(f"{n}: {res[n].message}" for n in bad) + ")"
            rospy.logwarn("crazyflie: %s", msg)
        else:
            rospy.loginfo("crazyflie: %s", msg)
        return response(success=bool(ok) and not bad, message=msg)

    # ---- outputs -------------------------------------------------------------------------------------
    def on_event(self, ev):
        text = f"crazyflie: {ev}"
        repeat = self._last_kind.get(ev.drone) == ev.kind  # e.g. every reconnect attempt failing again
        self._last_kind[ev.drone] = ev.kind
        log = rospy.logdebug if repeat else {"info": rospy.loginfo, "warn": rospy.logwarn}.get(ev.severity,
                                                                                              rospy.logerr)
        log(text)
        try:
            drone = self.swarm.drones[ev.drone]
            self._health_pubs[ev.drone].publish(health_msg(drone.health(), drone.uri, rospy.Time.now()))
        except Exception:  # publishing during shutdown
            pass

    def publish_poses(self, _):
        now, now_s = rospy.Time.now(), self.swarm.clock()
        for n, d in self.swarm.drones.items():
            p = d.pose()
            if p is None:
                continue
            m = PoseStamped()
            # Stamped when the estimate arrived (not when this timer ran): up to a timer period earlier.
            m.header.stamp = now - rospy.Duration.from_sec(min(max(now_s - p.t_s, 0.0), now.to_sec()))
            m.header.frame_id = self.frame_id
            m.pose.position.x, m.pose.position.y, m.pose.position.z = p.position_m
            (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
             m.pose.orientation.w) = p.quaternion
            self._pose_pubs[n].publish(m)

    def publish_health(self, _):
        now = rospy.Time.now()
        for n, d in self.swarm.drones.items():
            self._health_pubs[n].publish(health_msg(d.health(), d.uri, now))

    def shutdown(self):
        """Land whatever flies (bounded by land_duration_s), then close the links (cflib sends motors-off)."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._pose_timer.shutdown()
        self._health_timer.shutdown()
        flying = [n for n, d in self.swarm.drones.items()
                  if d.mode in (FlightMode.TAKEOFF, FlightMode.HOVER, FlightMode.STREAMING, FlightMode.HOLD)]
        if flying:
            rospy.logwarn("crazyflie: shutting down: landing %s first", ", ".join(flying))
            self.swarm.land(self.settings.land_duration_s, flying)   # final: no stream takes them back
            rospy.rostime.wallsleep(self.settings.land_duration_s + 0.2)
        self.swarm.close()


def main():
    rospy.init_node("crazyflie")
    try:
        CrazyflieNode()
    except ConfigError as exc:
        rospy.logfatal("crazyflie: bad configuration: %s", exc)
        raise SystemExit(2)
    rospy.spin()
