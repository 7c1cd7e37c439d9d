"""Hand source for simulation: a scripted hand on /vicon/hand/hand and the Unity side of the session.

Runs a dandelion.sim.session script on rospy time: publishes the hand pose (geometry_msgs/TransformStamped,
vicon_bridge format) at ~rate_hz, and the script's Unity events on /dandelion/proximity (std_msgs/Bool,
latched, repeated at 2 Hz like a client that publishes its state) and /dandelion/contact (dandelion/Contact).
The script clock waits at the script's barriers for the swarm state (/dandelion/state), so touches happen
while the drones follow, however long takeoff and approach take.

Params: ~script (short | demo | patterns | hand_dropout | square | circle | hold | two_hands), ~object_m [x, y, z]
(where the hand meets the object; two_hands: midway between the two hands' objects), ~rate_hz (100),
~start_delay_s (1.0), ~follow_timeout_s (40), ~unity (true: also publish proximity and contact), ~subject (hand),
~frame_id (world), ~wait_links_s (0: start at once; > 0: the script starts only once /dandelion/state shows
every drone of this hand with its link up, or after this long: a launch of many drones takes a while to
connect them all).

Several hands (config/hands.yaml): ~hands_yaml and ~hand (a hand's name; one node per hand) make this node that
hand: its mocap subject's vicon topic, its proximity topic (dandelion.ros.contract.hand_topics), Contact.hand
set to its name, and the script's barriers wait on that hand's session (or the other hand's) in
/dandelion/state's hands[].
"""
import rospy
from geometry_msgs.msg import TransformStamped, Vector3
from std_msgs.msg import Bool

from dandelion.hands import load_hands
from dandelion.msg import Contact, SwarmState
from dandelion.ros import contract
from dandelion.sim import session as sessions


class HandSource:
    def __init__(self):
        name = rospy.get_param("~script", "short")
        obj = rospy.get_param("~object_m", list(sessions.DEFAULT_OBJECT_M))
        hands = load_hands(rospy.get_param("~hands_yaml", "") or "")
        self.hand = hands.resolve(rospy.get_param("~hand", "") or "")
        spec = hands.get(self.hand)
        if spec is None:
            raise ValueError(f"~hand {self.hand!r} is not a hand of {hands.source} ({', '.join(hands.names)})")
        is_default = spec.name == hands.default.name
        vicon, _, prox = contract.hand_topics(spec, is_default)
        self.session = sessions.build(name, start=obj, follow_timeout_s=float(rospy.get_param("~follow_timeout_s", 40.0)),
                                      hand=self.hand, hands=hands.names)
        self.clock = sessions.ScriptClock(self.session)
        self.rate_hz = float(rospy.get_param("~rate_hz", 100.0))
        self.start_delay_s = float(rospy.get_param("~start_delay_s", 1.0))
        self.wait_links_s = float(rospy.get_param("~wait_links_s", 0.0))
        self.links_up = False
        self.unity = bool(rospy.get_param("~unity", True))
        self.subject = rospy.get_param("~subject", spec.mocap_subject)
        if self.subject != spec.mocap_subject:
            vicon = contract.vicon_topic(self.subject)
        self.frame_id = rospy.get_param("~frame_id", "world")
        self.swarm_state = ""
        self.states = {}          # "" = the swarm's state (the default hand's), and every hand's
        self.proximity = False
        self.pose_pub = rospy.Publisher(vicon, TransformStamped, queue_size=10, tcp_nodelay=True)
        self.prox_pub = rospy.Publisher(prox, Bool, queue_size=10, latch=True)
        self.contact_pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=10)
        self.state_sub = rospy.Subscriber(contract.STATE, SwarmState, self.on_state, queue_size=1)
        rospy.loginfo("hand_source: script %s (%.1f s of script, object at %s)%s", name, self.session.duration_s, obj,
                      f", hand {self.hand} on {vicon} and {prox}" if len(hands.hands) > 1 else "")

    def on_state(self, msg):
        self.swarm_state = msg.state
        states = {h.name: h.state for h in msg.hands}
        states[""] = msg.state
        self.states = states
        mine = [d for d in msg.drones if d.hand == self.hand or not d.hand]
        self.links_up = bool(mine) and all(d.link_up for d in mine)

    def publish_pose(self, stamp, pos):
        m = TransformStamped()
        m.header.stamp = stamp
        m.header.frame_id = self.frame_id
        m.child_frame_id = self.subject
        m.transform.translation = Vector3(*map(float, pos))
        m.transform.rotation.w = 1.0
        self.pose_pub.publish(m)

    def publish_event(self, e, stamp):
        if e.kind == "proximity":
            self.proximity = e.value
            self.prox_pub.publish(Bool(e.value))
            rospy.loginfo("hand_source: t=%.2f proximity %s", self.clock.t_s, e.value)
        elif e.kind == "contact":
            c = Contact()
            c.header.stamp = stamp
            c.event = e.event
            c.surface, c.direction, c.fingers, c.hand = e.surface, e.direction, list(e.fingers), self.hand
            _, v = self.session.hand(e.t_s + 0.2)
            c.hand_velocity = Vector3(*map(float, v))
            self.contact_pub.publish(c)
            rospy.loginfo("hand_source: t=%.2f contact %s %s %s", self.clock.t_s,
                          "BEGIN" if e.event == Contact.BEGIN else "END", e.surface, e.direction)
        elif e.kind in ("hand_dropout", "hand_back"):
            rospy.logwarn("hand_source: t=%.2f hand mocap %s", self.clock.t_s,
                          "drops out" if e.kind == "hand_dropout" else "is back")

    def spin(self):
        rate = rospy.Rate(self.rate_hz)
        start = rospy.get_time()
        if self.wait_links_s > 0:
            deadline = start + self.wait_links_s
            while not rospy.is_shutdown() and not self.links_up and rospy.get_time() < deadline:
                if self.session.hand_visible(0.0):
                    self.publish_pose(rospy.Time.now(), self.session.hand(0.0)[0])
                try:
                    rate.sleep()
                except rospy.ROSInterruptException:
                    return
            rospy.loginfo("hand_source: %s; the script starts", "every drone of hand %s has its link up" % self.hand
                          if self.links_up else "links not all up after %.0f s" % self.wait_links_s)
            start = rospy.get_time()
        last = None
        k = 0
        done_logged = False
        if self.unity:
            self.prox_pub.publish(Bool(False))
        while not rospy.is_shutdown():
            now = rospy.get_time()
            stamp = rospy.Time.now()
            if now - start >= self.start_delay_s:
                if last is None:
                    last = now
                prev = self.clock.t_s
                t = self.clock.advance(now - last, self.states if any(b.hand for b in self.session.barriers)
                                       else self.swarm_state)
                last = now
                if self.unity:
                    for e in self.session.events_between(prev if prev > 0 else -1.0, t):
                        self.publish_event(e, stamp)
                    if k % max(1, int(self.rate_hz / 2)) == 0:
                        self.prox_pub.publish(Bool(self.proximity))
                if self.clock.timed_out and not getattr(self, "_warned", False):
                    self._warned = True
                    rospy.logwarn("hand_source: the swarm did not reach %s in time; the script goes on",
                                  self.clock.timed_out[0].state)
                if self.clock.done and not done_logged:
                    done_logged = True
                    rospy.loginfo("hand_source: script done at t=%.2f", t)
            if self.session.hand_visible(self.clock.t_s):
                self.publish_pose(stamp, self.session.hand(self.clock.t_s)[0])
            k += 1
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                break


def main():
    rospy.init_node("hand_source")
    try:
        node = HandSource()
    except ValueError as exc:
        rospy.logfatal(f"hand_source: {exc}")
        raise SystemExit(2)
    node.spin()
