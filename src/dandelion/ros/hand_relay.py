"""Hand relay: Unity's hand pose (PoseStamped on /dandelion/hand) republished as a vicon_bridge subject.

Labs without a mocap marker on the hand can use the headset's hand tracking instead; the relay makes it
look like any other vicon_bridge subject (/vicon/hand/hand, TransformStamped), so the swarm node has
one hand input. It logs the first pose it relays. Poses with NaN/Inf or a non-unit quaternion are dropped
with a throttled warning: a bad input never reaches the controllers.

Stamps: Unity stamps with its own machine's clock, which need not agree with the ROS machine's, so the
relay stamps each pose with the time it received it (``~stamp: receive``, the default). ``~stamp: source``
keeps the incoming stamp (a source on the ROS clock); a zero stamp is then replaced by the receive time.

Late poses: a pose that arrives more than ``~max_late_s`` (default 0.25 s) later than the stream's fastest
recent pose is dropped with a throttled warning (dandelion.mocap.lateness, judged from the incoming stamps
whatever the clock offset; 0 turns it off). A starved bridge or network can hold back seconds of poses and
deliver them at once; stamped on receipt they would look fresh, and the swarm would follow, and keep its
drones off, a hand that has since moved. Dropped, they leave a gap: the swarm holds as for a lost stream.
Poses with a zero stamp are not judged.

Several hands (config/hands.yaml): ~hands_yaml and ~hand (a hand's name) relay that hand's Unity pose topic to
its mocap subject's vicon topic (dandelion.ros.contract.hand_topics); one relay per hand. ~input and ~subject
still override.
"""
import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped

from dandelion.hands import load_hands
from dandelion.mocap.frame import pose_problem as frame_pose_problem
from dandelion.mocap.lateness import LateSamples
from dandelion.ros import contract


def pose_problem(position, orientation) -> str:
    """'' when a position (x, y, z) and orientation quaternion (x, y, z, w) are usable, else what is wrong.

    Shared by every node that takes poses from outside (this relay, the swarm node's mocap inputs, the mocap
    node through dandelion.mocap.frame.pose_problem): NaN/Inf or a quaternion whose norm is off by more than
    5 % never reaches the controllers."""
    p, q = position, orientation
    return frame_pose_problem((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


STAMP_CHOICES = ("receive", "source")


class HandRelay:
    def __init__(self):
        hands = load_hands(rospy.get_param("~hands_yaml", "") or "")
        spec = hands.get(rospy.get_param("~hand", "") or "")
        if spec is None:
            raise ValueError(f"~hand {rospy.get_param('~hand')!r} is not a hand of {hands.source} "
                             f"({', '.join(hands.names)})")
        _, pose_topic, _ = contract.hand_topics(spec, spec.name == hands.default.name)
        self.subject = rospy.get_param("~subject", spec.mocap_subject)
        self.frame_id = rospy.get_param("~frame_id", "world")
        self.stamp = rospy.get_param("~stamp", "receive")
        if self.stamp not in STAMP_CHOICES:
            rospy.logwarn(f"hand_relay: ~stamp {self.stamp!r} is not one of {', '.join(STAMP_CHOICES)}; "
                          "using receive")
            self.stamp = "receive"
        max_late_s = float(rospy.get_param("~max_late_s", 0.25))
        self.lateness = LateSamples(max_late_s) if max_late_s > 0 else None
        self.dropped = 0
        self.relayed = 0
        self.pub = rospy.Publisher(contract.vicon_topic(self.subject), TransformStamped, queue_size=10)
        self.sub = rospy.Subscriber(rospy.get_param("~input", pose_topic), PoseStamped,
                                    self.on_pose, queue_size=10)

    def on_pose(self, msg: PoseStamped):
        reason = pose_problem(msg.pose.position, msg.pose.orientation)
        if reason:
            self.dropped += 1
            rospy.logwarn_throttle(1.0, f"hand_relay: dropped hand pose from {self.sub.name}: {reason} "
                                        f"({self.dropped} dropped so far)")
            return
        now, stamp_s = rospy.Time.now(), msg.header.stamp.to_sec()
        late = self.lateness
        if late is not None and stamp_s > 0 and late.is_late(stamp_s, now.to_sec()):
            rospy.logwarn_throttle(1.0, f"hand_relay: dropped a hand pose from {self.sub.name} that arrived "
                                        f"{late.last_late_s:.2f} s late (> ~max_late_s {late.max_late_s:g} s; "
                                        f"{late.refused} late so far): a stalled bridge or network")
            return
        out = TransformStamped()
        keep = self.stamp == "source" and stamp_s > 0
        out.header.stamp = msg.header.stamp if keep else now
        out.header.frame_id = self.frame_id
        out.child_frame_id = self.subject
        out.transform.translation.x = msg.pose.position.x
        out.transform.translation.y = msg.pose.position.y
        out.transform.translation.z = msg.pose.position.z
        out.transform.rotation = msg.pose.orientation
        self.pub.publish(out)
        self.relayed += 1
        if self.relayed == 1:
            # The one line that tells a Unity developer the scene's hand has arrived.
            rospy.loginfo(f"hand_relay: first hand pose on {self.sub.name} (frame {msg.header.frame_id!r}), "
                          f"relayed to {self.pub.name} as subject {self.subject!r}")


def main():
    rospy.init_node("hand_relay")
    try:
        HandRelay()
    except ValueError as exc:
        rospy.logfatal(f"hand_relay: {exc}")
        raise SystemExit(2)
    rospy.spin()
