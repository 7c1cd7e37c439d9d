"""The swarm node: the ROS shell around dandelion.core.supervisor.Supervisor (state machine + controllers).

Inputs (docs/design.md "The ROS contract", names from dandelion.ros.contract):
  /vicon/<hand>/<hand>, /vicon/cf<i>/cf<i>   geometry_msgs/TransformStamped (vicon_bridge or the simulated mocap)
  /dandelion/proximity                        std_msgs/Bool      (Unity: a session starts / ends after a grace)
  (several hands, ~hands_yaml: each hand's vicon and proximity topics, contract.hand_topics; a session per hand)
  /dandelion/contact                          dandelion/Contact  (validated and logged; the haptics node plays it)
  /cf<i>/health                               dandelion/DroneHealth (crazyflie node: link, battery, flying)
  /cf<i>/vibration                            dandelion/VibrationCommand (what the haptics node switched)
Outputs:
  /cf<i>/cmd_full_state                       dandelion/DroneCommand, at the loop rate in APPROACH/FOLLOW/HOLD
  /dandelion/state                            dandelion/SwarmState, every tick
  /dandelion/markers                          visualization_msgs/MarkerArray, at markers.rate_hz
Services: /dandelion/takeoff, /dandelion/land, /dandelion/emergency (std_srvs/Trigger),
  /dandelion/set_topology (dandelion/SetTopology), /dandelion/reset (std_srvs/Trigger: leave EMERGENCY).

Takeoff and land are the crazyflie node's Crazyswarm services, dandelion/Takeoff and Land with the node's own
height and durations (ros/driver_requests.py; the drones' high-level commander flies them, so a landing
completes even if this node dies); in between this node streams setpoints. On shutdown a flying
swarm is landed first. Parameters: config/swarm.yaml loaded into ~ (validated once; a bad file stops the node
with the file and key named), plus ~crazyflies_yaml, ~n_drones and ~hands_yaml (config/hands.yaml; "" = one
hand, the vicon subject swarm.yaml's hand_subject).

The loop (follow.loop_trigger): `timer` ticks every period on rospy time (a Rate, so it follows /clock under
use_sim_time); `hand` (the default in config/swarm.yaml) ticks as soon as every live hand has a new sample,
within 0.8-1.25 periods (dandelion.core.tick_schedule), so a hand sample does not wait up to a period for the
next tick. Under use_sim_time the node runs `timer`, and says so.
"""
import math
import os
import queue
import threading
import traceback

import numpy as np
import rospy
from geometry_msgs.msg import Point, TransformStamped, Vector3
from std_msgs.msg import Bool
from std_srvs.srv import Trigger, TriggerResponse

from dandelion.config import ConfigError
from dandelion.core.sentinels import finite_age, finite_or, finite_vec
from dandelion.core.setpoint import SetpointMode
from dandelion.core.hands_supervisor import HandsSupervisor, parse_hand_sections
from dandelion.core.state_machine import FLYING, Event, EventKind, SwarmState
from dandelion.core.supervisor import DriverKind, SwarmParams
from dandelion.core.tick_schedule import TickSchedule
from dandelion.drivers.base import LINK_DOWN
from dandelion.hands import DEFAULT_HAND, Hands, HandSpec, check_drones, load_hands
from dandelion.msg import Contact, DroneCommand, DroneHealth, DroneState, HandState, \
    SwarmState as SwarmStateMsg, VibrationCommand
from dandelion.ros import contract
from dandelion.ros.driver_requests import driver_request
from dandelion.ros.hand_relay import pose_problem
from dandelion.ros.markers import swarm_markers
from dandelion.srv import SetTopology, SetTopologyResponse

PACKAGE_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
NODE_KEYS = ("crazyflies_yaml", "n_drones", "hands_yaml")     # this node's own params, next to swarm.yaml's
DIRECTIONS = ("forward", "backward", "right", "left", "")


def contact_problem(msg) -> str:
    """'' when a Contact from Unity makes sense, else what is wrong with it."""
    if msg.event not in (Contact.BEGIN, Contact.END):
        return f"event {msg.event} is neither BEGIN (0) nor END (1)"
    if msg.direction not in DIRECTIONS:
        return f"unknown direction {msg.direction!r} (expected forward, backward, right, left or empty)"
    v = msg.hand_velocity
    if not all(math.isfinite(x) for x in (v.x, v.y, v.z)):
        return "non-finite hand_velocity"
    if not msg.surface.strip():
        return "empty surface"
    return ""


class SwarmNode:
    def __init__(self):
        raw = rospy.get_param("~", {})
        own = {k: raw.pop(k) for k in NODE_KEYS if k in raw}
        source = f"rosparam {rospy.get_name()} (config/swarm.yaml)"
        self.params = SwarmParams.from_dict(raw, source)
        self.drones = self._load_drones(own)
        self.names = [c.name for c in self.drones]
        n = len(self.drones)
        self.hands = self._load_hands(own)
        self.multi = len(self.hands.hands) > 1
        per_hand, formation_set = parse_hand_sections(self.params, self.params.hand_sections, self.hands, source)
        self.drone_hands = [self.hands.resolve(c.hand) for c in self.drones]
        self.sup = HandsSupervisor(self.params, self.hands, self.drone_hands, now_s=rospy.get_time(),
                                   names=self.names, hand_params=per_hand, formation_configured=formation_set)
        self.lock = threading.RLock()
        self.health = [None] * n
        self.vibration = [(False, 0.0, 0.0)] * n          # (on, freq_hz, off_at_s)
        self._link_down = [False] * n
        self._battery = [0] * n
        self._proximity = {h: None for h in self.hands.names}
        self.rejected = {"pose": 0, "contact": 0}
        self._warned = {}
        self.contacts = 0
        self.last_out = None
        self._driver_q = queue.Queue()
        self._closing = False
        trigger = self.params.control.follow.loop_trigger
        if trigger == "hand" and rospy.get_param("/use_sim_time", False):
            rospy.logwarn("swarm: follow.loop_trigger hand needs the wall clock; under use_sim_time the loop "
                          "ticks on the timer")
            trigger = "timer"
        self.schedule = TickSchedule(self.params.rate_hz, trigger)
        self._tick_cv = threading.Condition()

        self.cmd_pubs = [rospy.Publisher(contract.drone_cmd_topic(c.id), DroneCommand, queue_size=1, tcp_nodelay=True)
                         for c in self.drones]
        self.state_pub = rospy.Publisher(contract.STATE, SwarmStateMsg, queue_size=10)
        from visualization_msgs.msg import MarkerArray
        self.marker_pub = rospy.Publisher(contract.MARKERS, MarkerArray, queue_size=2)
        self.subs = []
        self.hand_topics = {}                               # hand -> (vicon topic, proximity topic)
        self.proximity_subs = {}
        for k, spec in enumerate(self.hands.hands):
            vicon, _, prox = contract.hand_topics(spec, k == 0)
            self.hand_topics[spec.name] = (vicon, prox)
            self.subs.append(rospy.Subscriber(vicon, TransformStamped, self.on_hand, callback_args=spec.name,
                                              queue_size=5, tcp_nodelay=True))
            self.proximity_subs[spec.name] = rospy.Subscriber(prox, Bool, self.on_proximity, callback_args=spec.name,
                                                              queue_size=20)
            self.subs.append(self.proximity_subs[spec.name])
        self.driver = dict(contract.DRIVER_SERVICES, **self.params.driver)   # swarm.yaml overrides the contract
        for i, c in enumerate(self.drones):
            self.subs.append(rospy.Subscriber(contract.vicon_topic(c.name), TransformStamped, self.on_drone,
                                              callback_args=i, queue_size=5, tcp_nodelay=True))
            self.subs.append(rospy.Subscriber(contract.drone_health_topic(c.name), DroneHealth,
                                              self.on_health, callback_args=i, queue_size=10))
            self.subs.append(rospy.Subscriber(contract.drone_vibration_topic(c.id), VibrationCommand,
                                              self.on_vibration, callback_args=i, queue_size=10))
        self._proximity_sources = {h: 0 for h in self.hands.names}   # publishers of proximity seen connected
        self.subs.append(rospy.Subscriber(contract.CONTACT, Contact, self.on_contact, queue_size=20))
        self.srvs = [
            rospy.Service(contract.TAKEOFF, Trigger, lambda r: self.on_service(EventKind.TAKEOFF_REQUEST)),
            rospy.Service(contract.LAND, Trigger, lambda r: self.on_service(EventKind.LAND_REQUEST)),
            rospy.Service(contract.EMERGENCY, Trigger, lambda r: self.on_service(EventKind.EMERGENCY_REQUEST)),
            rospy.Service(contract.RESET, Trigger, lambda r: self.on_service(EventKind.RESET_REQUEST)),
            rospy.Service(contract.SET_TOPOLOGY, SetTopology, self.on_set_topology),
        ]
        self._driver_thread = threading.Thread(target=self._driver_worker, name="swarm-driver", daemon=True)
        self._driver_thread.start()
        rospy.on_shutdown(self.shutdown)
        follow = self.params.control.follow
        rospy.loginfo("swarm: %d drones (%s), topology %s, %.0f Hz on the %s, setpoints %s, tracking %s; state %s",
                      n, ", ".join(f"{c.name}:{c.finger}" for c in self.drones), self.sup.topology,
                      self.params.rate_hz, "hand's samples" if trigger == "hand" else "timer",
                      follow.setpoint_mode.value, follow.tracking, self.sup.machine.state.value)
        if self.multi:
            for h in self.hands.names:
                sup = self.sup.sessions.get(h)
                rospy.loginfo("swarm: hand %s (%s, %s): %s", h, *self.hand_topics[h],
                              f"drones {', '.join(self.names[i] for i in self.sup.index[h])}, topology {sup.topology}"
                              if sup is not None else "no drones: its pose is an obstacle only")

    # ---- configuration --------------------------------------------------------------------------------
    def _load_drones(self, own):
        from dandelion.drivers.config import load_crazyflies
        path = own.get("crazyflies_yaml") or os.path.join(PACKAGE_ROOT, "config", "crazyflies.yaml")
        cfg = load_crazyflies(path)
        drones = list(cfg.crazyflies)
        n = own.get("n_drones", 0)
        if isinstance(n, bool) or not isinstance(n, int) or n < 0 or n > len(drones):
            raise ConfigError(path, "~n_drones", f"must be an integer 0..{len(drones)} (0: all), got {n!r}")
        self._swarm_config = cfg
        return drones[:n] if n else drones

    def _load_hands(self, own):
        """config/hands.yaml (~hands_yaml); without one, the one default hand tracked as swarm.yaml's
        hand_subject. Every drone's hand must exist and serve one of its fingers."""
        path = own.get("hands_yaml") or ""
        if not isinstance(path, str):
            raise ConfigError("rosparam", "~hands_yaml", f"must be a path (or empty), got {path!r}")
        hands = load_hands(path) if path else Hands("defaults", (HandSpec(DEFAULT_HAND, self.params.hand_subject),))
        check_drones(hands, self._swarm_config)
        return hands

    # ---- inputs (rospy threads) -------------------------------------------------------------------------
    def _warn_every(self, key, period_s, text):
        """A warning at most every period_s per key (rospy's throttle is per call site, not per topic)."""
        now = rospy.get_time()
        if now - self._warned.get(key, -math.inf) >= period_s:
            self._warned[key] = now
            rospy.logwarn(text)

    def _pose(self, msg, topic):
        why = pose_problem(msg.transform.translation, msg.transform.rotation)
        if why:
            self.rejected["pose"] += 1
            self._warn_every(topic, 1.0, f"swarm: rejected pose on {topic}: {why} "
                                         f"({self.rejected['pose']} rejected so far)")
            return None
        t = msg.transform.translation
        return (t.x, t.y, t.z)

    def on_hand(self, msg, hand):
        p = self._pose(msg, self.hand_topics[hand][0])
        if p is not None:
            now = rospy.get_time()
            with self.lock:
                self.sup.set_hand(hand, p, now)
            if self.schedule.trigger == "hand":
                with self._tick_cv:
                    self.schedule.sample(hand, now)
                    self._tick_cv.notify()

    def on_drone(self, msg, i):
        p = self._pose(msg, contract.vicon_topic(self.names[i]))
        if p is not None:
            with self.lock:
                self.sup.set_drone(i, p, rospy.get_time())

    def on_proximity(self, msg, hand):
        v = bool(msg.data)
        if v == self._proximity[hand]:
            return
        self._proximity[hand] = v
        with self.lock:
            self.sup.post(Event(EventKind.PROXIMITY_ENTER if v else EventKind.PROXIMITY_LEAVE), rospy.get_time(),
                          hand)

    def watch_proximity_source(self):
        """Proximity is sent on change only, so there is nothing to time out; but its publisher can go: Unity
        disconnects from the bridge (which then drops the client's publishers) or the sim node dies. If the
        last one goes while proximity is true, nobody will ever say false: treat it as false now, so the
        session ends after the grace period instead of following forever. Called every tick."""
        for hand, sub in self.proximity_subs.items():
            n = sub.get_num_connections()
            gone = n == 0 and self._proximity_sources[hand] > 0
            self._proximity_sources[hand] = n
            if gone and self._proximity[hand]:
                rospy.logwarn("swarm: the last publisher of %s went away (Unity disconnected?) while proximity was "
                              "true: treating it as false, the session ends after the %.1f s grace period",
                              self.hand_topics[hand][1], self.params.machine.grace_s)
                self.on_proximity(Bool(False), hand)

    def on_contact(self, msg):
        why = contact_problem(msg) or (f"unknown hand {msg.hand!r} (hands: {', '.join(self.hands.names)})"
                                       if self.hands.get(msg.hand) is None else "")
        if why:
            self.rejected["contact"] += 1
            self._warn_every(("contact", why.split(" ")[0]), 1.0,
                             f"swarm: ignored malformed contact on {contract.CONTACT}: {why} "
                             f"({self.rejected['contact']} ignored so far)")
            return
        self.contacts += 1
        hand = self.hands.resolve(msg.hand)
        sup = self.sup.sessions.get(hand)
        state = (sup.machine.state.value if sup is not None else "IDLE")
        rospy.loginfo("swarm: contact %s surface=%s direction=%s in %s%s", "BEGIN" if msg.event == Contact.BEGIN
                      else "END", msg.surface, msg.direction or "(from velocity)", state,
                      f" (hand {hand})" if self.multi else "")

    def on_health(self, msg, i):
        ev = []
        down = msg.link_state in LINK_DOWN
        if down != self._link_down[i]:
            self._link_down[i] = down
            ev.append(Event(EventKind.LINK_LOST if down else EventKind.LINK_UP, drone=i,
                            detail=f"{msg.name}: {msg.link_state} {msg.last_event}".strip()))
        if msg.battery_state > self._battery[i]:
            self._battery[i] = msg.battery_state
            kind = EventKind.BATTERY_CRITICAL if msg.battery_state >= DroneHealth.BATTERY_CRITICAL \
                else EventKind.BATTERY_LOW
            ev.append(Event(kind, drone=i, detail=f"{msg.name}: {msg.battery_v:.2f} V"))
        elif msg.battery_state < self._battery[i]:
            self._battery[i] = msg.battery_state        # a fresh battery after a reconnect
        with self.lock:
            self.health[i] = msg
            for e in ev:
                self.sup.post(e, rospy.get_time())

    def on_vibration(self, msg, i):
        now = rospy.get_time()
        off_at = now + msg.duration_s if msg.on and msg.duration_s > 0 else math.inf
        self.vibration[i] = (bool(msg.on), float(msg.freq_hz), off_at)

    # ---- services --------------------------------------------------------------------------------------
    def on_service(self, kind):
        with self.lock:
            before = self.sup.machine.state
            out = self.sup.handle(Event(kind, detail="service"), rospy.get_time())
        self._after(out)
        after = out.state
        if out.transitions:
            if not self.multi:
                return TriggerResponse(success=True, message=f"{before.value} -> {after.value}")
            return TriggerResponse(success=True, message="; ".join(f"{h}: {a.value} -> {b.value}"
                                                                   for h, a, b, _ in out.transitions))
        why = "; ".join(line if not self.multi else f"{h}: {line}" for h, line in out.log) \
            or f"nothing to do in {after.value}"
        # A takeoff refused because mocap is stale is still armed; say so honestly (not a success).
        return TriggerResponse(success=False, message=why)

    def on_set_topology(self, req):
        with self.lock:
            ok, msg = self.sup.set_topology(req.topology.strip(), rospy.get_time())
        (rospy.loginfo if ok else rospy.logwarn)(f"swarm: set_topology {req.topology!r}: {msg}")
        return SetTopologyResponse(success=ok, message=msg)

    # ---- the driver (crazyflie node services), off the control loop -------------------------------------
    ALL_DRONES = {DriverKind.TAKEOFF: "takeoff_service", DriverKind.LAND: "land_service",
                  DriverKind.EMERGENCY_STOP: "emergency_service"}

    def _service_name(self, a):
        drv = self.driver
        if a.kind in self.ALL_DRONES:
            return drv[self.ALL_DRONES[a.kind]]
        if a.kind == DriverKind.TAKEOFF_DRONE:
            return drv["drone_takeoff_service"].format(name=self.names[a.drone])
        if a.kind == DriverKind.EMERGENCY_DRONE:
            return contract.drone_service(self.names[a.drone], "emergency")
        return drv["drone_land_service"].format(name=self.names[a.drone])

    @staticmethod
    def _registered(name) -> bool:
        import rosgraph
        try:
            rosgraph.Master(rospy.get_name()).lookupService(name)
            return True
        except (rosgraph.MasterError, OSError):
            return False

    def _driver_targets(self, a):
        """[(radio or None, service)]: a drone's own service, or for every drone the process serving them all,
        else each radio's (contract.driver_targets)."""
        if a.kind not in self.ALL_DRONES:
            return [(None, self._service_name(a))]
        return contract.driver_targets(self.ALL_DRONES[a.kind], self._service_name(a),
                                       [c.radio for c in self.drones], self._registered)

    def _call_service(self, a, radio, name, timeout_s) -> bool:
        where = f" on radio {radio}" if radio is not None else ""
        try:
            rospy.wait_for_service(name, timeout=timeout_s)
            srv, req = driver_request(a.kind)
            res = rospy.ServiceProxy(name, srv)(req)
        except (rospy.ROSException, rospy.ServiceException) as exc:
            rospy.logerr(f"swarm: {a.kind} ({a.reason}){where}: service {name} failed: {exc}")
            return False
        (rospy.loginfo if res.success else rospy.logerr)(f"swarm: {a.kind} ({a.reason}){where} via {name}: "
                                                         f"{res.message}")
        return res.success

    def call_driver(self, a, timeout_s=5.0, answer_s=5.0) -> bool:
        """One driver call; with one process per radio, every radio's call at once, each on its own thread, so a
        slow or dead radio delays none of the others. Waits for the answers at most timeout_s + answer_s (then
        logs the radios still silent and returns False; their threads end when their call does)."""
        from time import monotonic
        targets = self._driver_targets(a)
        if len(targets) == 1:
            return self._call_service(a, *targets[0], timeout_s)
        results = {}

        def call(radio, name):
            results[radio] = self._call_service(a, radio, name, timeout_s)
        threads = [threading.Thread(target=call, args=t, name=f"swarm-driver-radio{t[0]}", daemon=True)
                   for t in targets]
        for t in threads:
            t.start()
        deadline = monotonic() + timeout_s + answer_s
        for t in threads:
            t.join(max(0.0, deadline - monotonic()))
        for radio, name in targets:
            if radio not in results:
                rospy.logerr(f"swarm: {a.kind} ({a.reason}) on radio {radio}: {name} did not answer within "
                             f"{timeout_s + answer_s:.1f} s (the other radios' calls went out at the same time)")
        return all(results.get(radio, False) for radio, _ in targets)

    def _driver_worker(self):
        while True:
            a = self._driver_q.get()
            if a is None:
                return
            self.call_driver(a)

    def _after(self, out):
        """Log transitions and hand driver actions to the worker (an emergency stop goes at once)."""
        for hand, frm, to, why in out.transitions:
            rospy.loginfo(f"swarm: {hand + ': ' if self.multi else ''}{frm.value} -> {to.value} ({why})")
        for hand, line in out.log:
            rospy.loginfo(f"swarm: {hand + ': ' if self.multi else ''}{line}")
        for a in out.driver_actions:
            if a.kind in (DriverKind.EMERGENCY_STOP, DriverKind.EMERGENCY_DRONE):
                threading.Thread(target=self.call_driver, args=(a, 1.0), daemon=True).start()
            else:
                self._driver_q.put(a)

    # ---- the loop --------------------------------------------------------------------------------------
    def spin(self):
        timer = self.schedule.trigger == "timer"
        rate = rospy.Rate(self.params.rate_hz) if timer else None
        marker_every = max(1, int(round(self.params.rate_hz / self.params.markers["rate_hz"])))
        k = 0
        last = -math.inf
        while not rospy.is_shutdown():
            now = rospy.get_time()
            with self._tick_cv:
                self.schedule.started(last, now)
            last = now
            try:
                self.watch_proximity_source()
                with self.lock:
                    out = self.sup.tick(now)
                self.last_out = out
                self._publish_setpoints(out)
                self._after(out)
                for v in out.violations:
                    rospy.logwarn_throttle(1.0, f"swarm: safety: {v}")
                self.state_pub.publish(self._state_msg(out))
                if k % marker_every == 0:
                    self.marker_pub.publish(swarm_markers(out, self.sup, self.params, self.names))
            except rospy.ROSException:
                if rospy.is_shutdown():
                    break
                raise
            except Exception:
                # Never leave the drones flying on a bug: log it, land, keep the loop (and the watchdogs) alive.
                rospy.logerr("swarm: control tick failed, landing:\n" + traceback.format_exc())
                with self.lock:
                    self.sup.post(Event(EventKind.LAND_REQUEST, detail="tick failed"), now)
            k += 1
            try:
                if timer:
                    rate.sleep()
                else:
                    self._wait_for_tick(last)
            except rospy.ROSInterruptException:
                break

    def _wait_for_tick(self, last):
        """Until the schedule says the next tick is due: woken by each hand sample, else at the due time."""
        with self._tick_cv:
            while not rospy.is_shutdown():
                now = rospy.get_time()
                due = self.schedule.due(last, now)
                if now >= due:
                    return
                self._tick_cv.wait(min(due - now, 0.05))

    def _publish_setpoints(self, out):
        sp = out.setpoints
        if sp is None:
            return
        # Stamped with the tick's time, read before the tick ran: a setpoint computed before a land was decided
        # (in this tick, or by a service call while it was published) is stamped before that land left, so the
        # crazyflie node never lets it take a drone back from that land (docs/driver.md).
        stamp = rospy.Time.from_sec(out.now_s)
        for i in np.flatnonzero(out.commanded):
            m = DroneCommand()
            m.header.stamp = stamp
            m.header.frame_id = "world"
            m.mode = DroneCommand.FULL_STATE if (out.modes[i] or sp.mode) is SetpointMode.FULL_STATE \
                else DroneCommand.POSITION
            m.position = Point(*sp.position[i])
            m.velocity = Vector3(*sp.velocity[i])
            m.acceleration = Vector3(*sp.acceleration[i])
            m.yaw_deg = float(sp.yaw_deg[i])
            self.cmd_pubs[i].publish(m)

    def _state_msg(self, out):
        m = SwarmStateMsg()
        m.header.stamp = rospy.Time.now()
        m.header.frame_id = "world"
        m.state = out.state.value
        m.state_age_s = finite_or(out.state_age_s)
        m.topology = self.sup.topology
        m.last_event = out.last_event
        m.hand_valid = out.hand_valid
        m.hand.position = Point(*finite_vec(out.hand_pos))
        m.hand.orientation.w = 1.0
        m.hand_velocity = Vector3(*finite_vec(out.hand_vel))
        now = out.now_s
        sp = out.setpoints
        for i, c in enumerate(self.drones):
            d = DroneState()
            d.name, d.id, d.finger, d.hand = c.name, c.id, c.finger, self.drone_hands[i]
            d.position = Point(*finite_vec(out.drone_pos[i]))
            d.velocity = Vector3(*finite_vec(out.drone_vel[i]))
            if sp is not None and out.commanded[i]:
                d.setpoint = Point(*finite_vec(sp.position[i]))
                d.setpoint_velocity = Vector3(*finite_vec(sp.velocity[i]))
            else:
                d.setpoint = Point(*finite_vec(out.drone_pos[i]))
            d.error = Vector3(*finite_vec(out.error[i]))
            d.mocap_age_s = finite_age(out.mocap_age_s[i])
            h = self.health[i]
            if h is not None:
                d.link_up, d.last_packet_age_s = h.link_up, finite_or(h.last_packet_age_s)
                d.battery_v, d.battery_state = finite_or(h.battery_v), h.battery_state
                d.health = h.health
            else:
                d.link_up, d.last_packet_age_s, d.battery_v, d.health = False, -1.0, -1.0, "no_health"
            if self.names[i] in self.sup.stale_subjects:
                d.health = "mocap_stale" if d.health == "ok" else d.health + ",mocap_stale"
            on, f, off_at = self.vibration[i]
            d.vibrating = bool(on and now < off_at)
            d.vibration_freq_hz = finite_or(f, 0.0) if d.vibrating else 0.0
            m.drones.append(d)
        m.min_drone_separation_m = finite_or(out.min_drone_separation_m)
        m.min_hand_separation_m = finite_or(out.min_hand_separation_m)
        m.hands = [self._hand_msg(h, r, out) for h, r in out.hands]
        return m

    def _hand_msg(self, name, r, out):
        """One hand's session (r: its TickResult; None for a hand without drones, or on a service tick)."""
        hs = HandState()
        hs.name = name
        sup = self.sup.sessions.get(name)
        hs.drones = [self.names[i] for i in self.sup.index[name]]
        hs.hand.orientation.w = 1.0
        if sup is not None:
            hs.state = sup.machine.state.value
            hs.state_age_s = finite_or(out.now_s - sup.machine.since_s)
            hs.topology, hs.last_event = sup.topology, sup.machine.last_event
        else:
            hs.state, hs.topology = SwarmState.IDLE.value, ""
        if r is not None:
            hs.hand_valid = r.hand_valid
            hs.hand.position = Point(*finite_vec(r.hand_pos))
            hs.hand_velocity = Vector3(*finite_vec(r.hand_vel))
        elif self.sup.hand_pos.get(name) is not None:
            hs.hand.position = Point(*finite_vec(self.sup.hand_pos[name]))
        hs.min_hand_separation_m = finite_or(out.hand_min_separation_m.get(name, math.nan))
        return hs

    # ---- shutdown --------------------------------------------------------------------------------------
    def shutdown(self):
        """A flying swarm is landed before the node goes (the crazyflie node lands it on its own shutdown too)."""
        if self._closing:
            return
        self._closing = True
        flying = [h for h, s in self.sup.sessions.items() if s.machine.state in FLYING]
        if flying:
            state = ", ".join(f"{h} {self.sup.sessions[h].machine.state.value}" for h in flying) if self.multi \
                else self.sup.machine.state.value
            rospy.logwarn(f"swarm: shutting down in {state}: landing the swarm")
            from dandelion.core.supervisor import DriverAction
            self.call_driver(DriverAction(DriverKind.LAND, "swarm node shutdown"), timeout_s=2.0)
        self._driver_q.put(None)


def main():
    import faulthandler
    import signal
    faulthandler.register(signal.SIGUSR1, all_threads=True)   # `kill -USR1 <pid>`: every thread's stack
    rospy.init_node("swarm")
    try:
        node = SwarmNode()
    except (ConfigError, ValueError) as exc:
        rospy.logfatal(f"swarm: bad configuration: {exc}")
        raise SystemExit(2)
    node.spin()
