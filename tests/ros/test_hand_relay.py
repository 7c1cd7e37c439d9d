#!/usr/bin/env python3
"""rostest: a hand pose published on /dandelion/hand comes back on /vicon/hand/hand unchanged;
stamped with the time the relay received it (Unity's clock is another machine's); a NaN pose and a pose
with a broken quaternion do not, nor do poses held back for seconds and delivered late (judged from their
own stamps, on a clock far from ROS time)."""
import math
import unittest

import rospy
import rostest
from geometry_msgs.msg import PoseStamped, TransformStamped

from dandelion.ros import contract
from dandelion.ros.waits import Inbox, wait_for_connections


class HandRelayTest(unittest.TestCase):
    def setUp(self):
        self.received = []
        self.inbox = Inbox()
        self.sub = rospy.Subscriber(contract.vicon_topic("hand"), TransformStamped,
                                    self.inbox.callback(self.received.append))
        self.pub = rospy.Publisher(contract.HAND_POSE, PoseStamped, queue_size=10)
        wait_for_connections([self.pub, self.sub], 20)

    def pose(self, x, y, z, qw=1.0, qx=0.0, stamp=None):
        m = PoseStamped()
        m.header.stamp = stamp if stamp is not None else rospy.Time(100, 5)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        m.pose.orientation.w, m.pose.orientation.x = qw, qx
        return m

    def wait_for(self, n, timeout_s=5.0):
        self.inbox.wait(lambda: len(self.received) >= n, timeout_s)
        with self.inbox.cv:
            return list(self.received)

    def test_round_trip_and_rejection(self):
        before = rospy.Time.now()
        self.pub.publish(self.pose(float("nan"), 0.0, 1.0))
        self.pub.publish(self.pose(0.0, 0.0, 1.0, qw=3.0))
        self.pub.publish(self.pose(0.25, -0.5, 1.25))
        # A last valid pose: one connection keeps the order, so once it is back, anything the relay wrongly
        # let through has arrived before it.
        self.pub.publish(self.pose(0.5, 0.5, 1.5))
        got = self.wait_for(2)
        after = rospy.Time.now()
        self.assertEqual([m.transform.translation.x for m in got], [0.25, 0.5],
                         f"expected exactly the two valid poses, got {len(got)} messages")
        t = got[0]
        self.assertEqual(t.child_frame_id, "hand")
        self.assertNotEqual(t.header.stamp, rospy.Time(100, 5))  # not the sender's clock
        self.assertTrue(before <= t.header.stamp <= after, (before, t.header.stamp, after))
        self.assertAlmostEqual(t.transform.translation.x, 0.25)
        self.assertAlmostEqual(t.transform.translation.y, -0.5)
        self.assertAlmostEqual(t.transform.translation.z, 1.25)
        self.assertTrue(all(math.isfinite(v) for v in (t.transform.rotation.w, t.transform.rotation.x)))

    def test_poses_held_back_and_delivered_late_are_dropped(self):
        # A Unity clock far from ROS time, a 50 Hz stream, then poses stamped 2 s before the stream's newest
        # (a bridge that held them back) and one fresh pose: the held-back ones are not relayed.
        received, inbox = [], Inbox()
        sub = rospy.Subscriber(contract.vicon_topic("late_hand"), TransformStamped, inbox.callback(received.append))
        pub = rospy.Publisher("/test/late_hand", PoseStamped, queue_size=50)
        self.assertTrue(wait_for_connections([pub, sub], 20), "the second relay never connected")
        t0 = rospy.Time.now()
        unity = lambda: rospy.Time.from_sec((rospy.Time.now() - t0).to_sec() + 4000.0)  # noqa: E731
        for _ in range(25):
            pub.publish(self.pose(0.1, 0.0, 1.0, stamp=unity()))
            rospy.sleep(0.02)
        late = unity() - rospy.Duration(2.0)
        for k in range(5):
            pub.publish(self.pose(9.0, 0.0, 1.0, stamp=late + rospy.Duration(0.02 * k)))
        # The last pose is stamped 0.5 s ahead: whatever this host's load, it cannot count as late.
        pub.publish(self.pose(0.7, 0.0, 1.0, stamp=unity() + rospy.Duration(0.5)))
        inbox.wait(lambda: any(m.transform.translation.x == 0.7 for m in received), 10.0)
        with inbox.cv:
            xs = [m.transform.translation.x for m in received]
        self.assertNotIn(9.0, xs, "a pose delivered 2 s late was relayed")
        self.assertEqual(xs[-1], 0.7)
        self.assertIn(0.1, xs)


if __name__ == "__main__":
    rospy.init_node("test_hand_relay")
    rostest.rosrun("dandelion", "hand_relay_round_trip", HandRelayTest)
