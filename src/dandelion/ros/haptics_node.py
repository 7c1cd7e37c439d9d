"""Haptics node: contact events from Unity -> vibration patterns on the drones' motors (docs/haptics.md).

In:  /dandelion/contact (dandelion/Contact); /vicon/<hand>/<hand> (TransformStamped, optional: the hand
     orientation defines the hand frame, identity without it; its finite-difference velocity is used
     when a contact has no direction and a zero hand_velocity).
     /cf<i>/health (dandelion/DroneHealth, from the crazyflie node): its vibration_actuator says whether
     the drone runs the modified firmware, so HapticsPlayed.actuator_mode is what the driver really does;
     while its link_state is down (dead, lost, failed) the drone's fingers are left out of every pattern.
Out: /cf<i>/vibration (dandelion/VibrationCommand) per drone, to the crazyflie node, which owns the
     cflib links and renders the frequency (modified firmware: vibro.freq; stock: effect 12, or host
     gating below ~5 Hz);
     /dandelion/haptics/played (dandelion/HapticsPlayed): one message per contact, published once the
     first sweep's onsets have all been sent (or cancelled: -1), so planned and sent are both filled.
     header.stamp is the ROS time the contact was received; onsets are seconds after it. A refused
     contact gets a message with pattern "" (and a warning naming what was unknown).

Hands (dandelion.haptics.hands): ~hands_yaml (config/hands.yaml path; "" = the one default hand). A Contact's
`hand` ("" = the default hand) picks the hand: its fingers, its drones, its mocap (each hand's vicon topic per
contract.hand_topics); an unknown hand, or one without drones, is refused with a warning naming it. Each hand has
its own player, so one hand's END or newer contact never touches the other's motors; HapticsPlayed.hand names it.

Params: ~config (haptics.yaml path; default the package's config/haptics.yaml), ~finger_drones (dict
finger -> cf<id>, the default hand), ~crazyflies_yaml (path; drones with a `finger` key serve that finger of
their `hand`), ~hand_subject (the default hand's vicon subject; default: hands.yaml's),
~firmware_min_freq_hz (overrides the config's actuator.firmware_min_freq_hz), ~vibration_actuator (auto:
from /cf<i>/health, the stock rule until a drone reported; stock | modified: assume it), ~mocap_timeout_s,
~realtime (default true: the player's scheduler thread asks for SCHED_FIFO, else nice -10).
Predicted contacts (Contact.time_to_contact_s > 0, dandelion.haptics.prediction): ~felt_latency_s (prior of each
drone's command -> felt onset latency, default 0.040 s: the modified firmware's 40 ms kick on the default motor
plus the pipeline), ~felt_aim_s (felt onsets aimed this long after the contact, default 0.010 s), ~latency_window
(7: the estimate is the median of that many latest samples), ~felt_topic (felt onsets that update the latency model, VibrationEdge; default /sim/felt, "" = none).
"""
import math
import os
import threading
import time

import rospy
from geometry_msgs.msg import TransformStamped

from dandelion.config import ConfigError, load_yaml
from dandelion.core.sentinels import finite_or
from dandelion.drivers.base import LINK_DOWN
from dandelion.drivers.config import VIBRATION_ACTUATORS
from dandelion.hands import load_hands
from dandelion.haptics import (Actuator, HandRouter, HapticRenderer, Player, PlayedReport, hand_configs, load_config,
                               served_from_crazyflies)
from dandelion.haptics.direction import IDENTITY, quaternion_is_valid, velocity_from_poses
from dandelion.haptics.prediction import LatencyModel
from dandelion.msg import Contact, DroneHealth, HapticsPlayed, VibrationCommand, VibrationEdge
from dandelion.ros import contract

DEFAULT_CONFIG = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                               "..", "..", "..", "config", "haptics.yaml"))


def contact_message(event: int, pattern=None) -> Contact:
    """A Contact stamped now with ``event`` (Contact.BEGIN / END). For a dandelion.haptics.Pattern the surface
    is its texture's name and the direction its direction's name, so the node's surface table is not involved."""
    m = Contact()
    m.header.stamp = rospy.Time.now()
    m.event = event
    if pattern is not None:
        m.surface, m.direction = pattern.texture.value, pattern.direction.value
    return m


def vibration_topic(drone: str) -> str:
    """cf<id> -> /cf<id>/vibration (contract.drone_vibration_topic)."""
    if not drone.startswith("cf") or not drone[2:].isdigit():
        raise ValueError(f"drone name {drone!r} is not cf<id>")
    return contract.drone_vibration_topic(int(drone[2:]))


class RosVibrationActuator(Actuator):
    """The actuator as seen from the haptics node: VibrationCommand on /cf<i>/vibration. How the frequency
    is rendered is the crazyflie node's business; `mode` reports what it does, per drone: the interface
    the driver found at connect (DroneHealth.vibration_actuator on /cf<i>/health: modified | stock | none)
    and, for stock, the driver's threshold (gated below firmware_min_freq_hz). Before a drone reported
    (or without a crazyflie node) the stock rule is assumed, unless `actuator` forces stock/modified."""

    def __init__(self, drones, firmware_min_freq_hz: float, actuator: str = "auto", latency: LatencyModel = None):
        if actuator not in VIBRATION_ACTUATORS:
            raise ValueError(f"~vibration_actuator must be one of {', '.join(VIBRATION_ACTUATORS)}, "
                             f"got {actuator!r}")
        self.firmware_min_freq_hz = firmware_min_freq_hz
        self.latency = latency          # told of every switch-on (ROS time), to pair it with its felt onset
        self.forced = "" if actuator == "auto" else actuator
        self.actuators = {}          # drone -> the driver's vibration_actuator, from /cf<i>/health
        self.pubs = {d: rospy.Publisher(vibration_topic(d), VibrationCommand, queue_size=20) for d in drones}
        self.subs = [rospy.Subscriber(contract.drone_health_topic(d), DroneHealth, self._on_health, queue_size=5)
                     for d in drones] if not self.forced else []

    def _on_health(self, msg: DroneHealth):
        if msg.vibration_actuator and self.actuators.get(msg.name) != msg.vibration_actuator:
            rospy.loginfo(f"haptics: {msg.name} vibromotor interface: {msg.vibration_actuator}")
            self.actuators[msg.name] = msg.vibration_actuator

    def _publish(self, drone, on, freq_hz, duration_s):
        msg = VibrationCommand()
        msg.header.stamp = rospy.Time.now()
        msg.header.frame_id = drone
        msg.on, msg.freq_hz, msg.duration_s = on, freq_hz, duration_s
        self.pubs[drone].publish(msg)
        if on and self.latency is not None:
            self.latency.command_sent(drone, msg.header.stamp.to_sec(), freq_hz)

    def vibrate(self, drone, freq_hz, duration_s):
        self._publish(drone, True, freq_hz, duration_s)

    def stop(self, drone):
        self._publish(drone, False, 0.0, 0.0)

    def drone_mode(self, drone, freq_hz) -> str:
        a = self.forced or self.actuators.get(drone, "stock")
        if a == "modified":
            return "modified"
        if a == "none":
            return "unavailable"
        return "gated" if freq_hz < self.firmware_min_freq_hz else "firmware"

    def mode(self, freq_hz, drones=()):
        return ",".join(sorted({self.drone_mode(d, freq_hz) for d in (drones or self.pubs)}))


class HandTracker:
    """Latest hand orientation and finite-difference velocity from vicon_bridge (world frame)."""

    def __init__(self, timeout_s: float, hand: str = ""):
        self.timeout_s = timeout_s
        self.hand = hand
        self.lock = threading.Lock()
        self.q = IDENTITY
        self.last = None            # (position, stamp_s, receive monotonic)
        self.velocity = None
        self.bad = 0

    def update(self, msg: TransformStamped):
        t, r = msg.transform.translation, msg.transform.rotation
        q = (r.x, r.y, r.z, r.w)
        p = (t.x, t.y, t.z)
        reason = quaternion_is_valid(q) or ("" if all(math.isfinite(c) for c in p) else "non-finite position")
        if reason:
            self.bad += 1
            rospy.logwarn_throttle(2.0, f"haptics: ignored {self.hand + ' ' if self.hand else ''}hand pose: "
                                       f"{reason} ({self.bad} so far)")
            return
        stamp = msg.header.stamp.to_sec()
        with self.lock:
            if self.last is not None:
                v = velocity_from_poses(self.last[0], self.last[1], p, stamp)
                if v is not None:
                    self.velocity = v
            self.q, self.last = q, (p, stamp, time.monotonic())

    def orientation(self):
        with self.lock:
            fresh = self.last is not None and time.monotonic() - self.last[2] < self.timeout_s
            return self.q if fresh else IDENTITY

    def fallback_velocity(self):
        with self.lock:
            fresh = self.last is not None and time.monotonic() - self.last[2] < self.timeout_s
            return self.velocity if fresh else None


class HapticsNode:
    def __init__(self):
        path = rospy.get_param("~config", DEFAULT_CONFIG)
        base = load_config(path)
        hands_yaml = rospy.get_param("~hands_yaml", "") or ""
        self.hands = load_hands(hands_yaml)
        mapping = rospy.get_param("~finger_drones", {}) or {}
        if not isinstance(mapping, dict):
            raise ConfigError("~finger_drones", "(param)", f"must be a dict finger -> cf<id>, got {mapping!r}")
        cf_yaml = rospy.get_param("~crazyflies_yaml", "")
        served = served_from_crazyflies(load_yaml(cf_yaml), cf_yaml) if cf_yaml else None
        configs = hand_configs(base, self.hands, served, cf_yaml or "crazyflies.yaml",
                               {str(k): str(v) for k, v in mapping.items()}, "~finger_drones")
        if self.hands.default.name not in configs:
            raise ConfigError(cf_yaml or path, "crazyflies", f"no drone serves a finger of the default hand "
                                                              f"{self.hands.default.name!r}")
        self.cfg = configs[self.hands.default.name]
        drones = [f.drone for c in configs.values() for f in c.fingers]
        fw_min = float(rospy.get_param("~firmware_min_freq_hz", base.firmware_min_freq_hz))
        timeout_s = float(rospy.get_param("~mocap_timeout_s", 0.5))
        self.played_pub = rospy.Publisher(contract.HAPTICS_PLAYED, HapticsPlayed, queue_size=50)
        self.latency = LatencyModel(prior_s=float(rospy.get_param("~felt_latency_s", 0.040)),
                                    window=int(rospy.get_param("~latency_window", 7)))
        aim_s = float(rospy.get_param("~felt_aim_s", 0.010))
        if not (math.isfinite(aim_s) and 0 <= aim_s <= 0.1):
            raise ValueError(f"~felt_aim_s must be in [0, 0.1] s, got {aim_s}")
        self.actuator = RosVibrationActuator(drones, fw_min,
                                             str(rospy.get_param("~vibration_actuator", "auto")), self.latency)
        elevate = bool(rospy.get_param("~realtime", True))
        renderers = {}
        for name, c in configs.items():      # one player per hand: a finger's job, and END, are per hand
            player = Player(self.actuator, time.monotonic, on_played=self._played_by(name),
                            max_contact_s=c.max_contact_s, elevate=elevate).start()
            renderers[name] = HapticRenderer(c, player, latency=self.latency, aim_s=aim_s)
        self.router = HandRouter(self.hands, renderers)
        felt_topic = rospy.get_param("~felt_topic", contract.SIM_FELT)
        self.felt_sub = rospy.Subscriber(felt_topic, VibrationEdge, self.on_felt, queue_size=100) if felt_topic else None
        # Each hand's mocap (its frame and fallback velocity); ~hand_subject overrides the default hand's subject.
        self.trackers, self.hand_subs = {}, []
        for i, h in enumerate(self.hands.hands):
            topic = contract.hand_topics(h, i == 0)[0]
            if i == 0 and rospy.has_param("~hand_subject"):
                topic = contract.vicon_topic(rospy.get_param("~hand_subject"))
            self.trackers[h.name] = HandTracker(timeout_s, h.name)
            self.hand_subs.append(rospy.Subscriber(topic, TransformStamped, self.trackers[h.name].update,
                                                   queue_size=10))
        self.hand = self.trackers[self.hands.default.name]
        self.contact_sub = rospy.Subscriber(contract.CONTACT, Contact, self.on_contact, queue_size=20)
        self.link_subs = [rospy.Subscriber(contract.drone_health_topic(d), DroneHealth, self.on_health,
                                           queue_size=5) for d in drones]
        rospy.on_shutdown(self.router.close)
        for h in self.hands.hands:
            if h.name not in configs:
                rospy.logwarn(f"haptics: hand {h.name!r} has no drones (crazyflies.yaml serves none of its "
                              f"fingers): its contacts are ignored")
        rospy.loginfo("haptics: %s; fingers %s; scheduler priority %s", path,
                      "; ".join(("" if len(configs) == 1 else f"{name}: ")
                                + ", ".join(f"{f.name}->{f.drone}" for f in c.fingers) for name, c in configs.items()),
                      renderers[self.hands.default.name].player.priority)

    def on_felt(self, msg: VibrationEdge):
        """A felt onset closes the drone's open latency sample (command -> felt); an offset drops it."""
        if msg.on:
            self.latency.felt_onset(msg.drone, msg.header.stamp.to_sec())
        else:
            self.latency.felt_offset(msg.drone)

    def on_health(self, msg: DroneHealth):
        """A drone whose link is down (the swarm node's link-lost rule) is left out of every pattern."""
        up = msg.link_state not in LINK_DOWN
        if self.router.set_link(msg.name, up):
            (rospy.loginfo if up else rospy.logwarn)(
                f"haptics: {msg.name} link {msg.link_state}: "
                + ("its fingers play again" if up else "its fingers are left out of the patterns"))

    def on_contact(self, msg: Contact):
        received = rospy.Time.now()
        if msg.event == Contact.END:
            out = self.router.end(msg.hand, list(msg.fingers))
            if out.refused:
                rospy.logwarn(f"haptics: {out.refused}")
            return
        if msg.event != Contact.BEGIN:
            rospy.logwarn(f"haptics: refused contact: unknown event {msg.event} (BEGIN=0, END=1)")
            return
        v = msg.hand_velocity
        tracker = self.trackers.get(self.hands.resolve(msg.hand))
        out = self.router.begin(msg.hand, msg.surface, direction=msg.direction, velocity_world=(v.x, v.y, v.z),
                                q_hand=tracker.orientation() if tracker else None, fingers=list(msg.fingers),
                                fallback_velocity=tracker.fallback_velocity() if tracker else None, tag=received,
                                time_to_contact_s=float(msg.time_to_contact_s))
        if out.corrected:
            rospy.logdebug(f"haptics: real contact corrected the prediction for {', '.join(out.corrected)}")
        if out.refused:
            rospy.logwarn(f"haptics: refused contact, nothing vibrates: {out.refused}")
            m = HapticsPlayed()
            m.header.stamp = received
            m.surface, m.direction = msg.surface, msg.direction
            m.hand = out.hand
            self.played_pub.publish(m)

    def _played_by(self, hand: str):
        return lambda r: self.on_played(r, hand)

    def on_played(self, r: PlayedReport, hand: str = ""):
        m = HapticsPlayed()
        m.hand = hand
        m.header.stamp = r.tag if r.tag is not None else rospy.Time.now()
        m.pattern, m.surface = r.plan.name, r.plan.surface
        m.texture, m.direction = r.plan.pattern.texture.value, r.plan.pattern.direction.value
        m.freq_hz = r.plan.freq_hz
        m.actuator_mode = r.actuator_mode
        m.fingers, m.drones = r.fingers, r.drones
        # finite for ROS# subscribers: a cancelled onset (NaN in the report) is sent as UNKNOWN (-1)
        m.planned_onset_s = [finite_or(x) for x in r.planned_onset_s]
        m.sent_onset_s = [finite_or(x) for x in r.sent_onset_s]
        self.played_pub.publish(m)


def main():
    rospy.init_node("haptics")
    try:
        HapticsNode()
    except (ConfigError, ValueError) as exc:
        rospy.logfatal(f"haptics: {exc}")
        raise SystemExit(1)
    rospy.spin()
