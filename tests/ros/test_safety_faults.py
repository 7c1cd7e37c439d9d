#!/usr/bin/env python3
"""rostest, one session with faults injected while the swarm follows a still hand (the hold script):
  1. NaN poses on a drone's and the hand's mocap topics and a burst of malformed Unity contacts: rejected with
     warnings naming the problem, the swarm keeps following, every setpoint stays finite;
  2. one drone's battery goes critical (sim fault): that drone lands alone, the others keep following;
  3. another drone's link goes silent (sim fault "hang": cflib never notices over UDP, the driver's
     watchdog does): the swarm lands, ends IDLE, nothing is left flying."""
import math
import threading
import unittest

import rospy
import rostest
from geometry_msgs.msg import TransformStamped, Vector3
from std_msgs.msg import String

from dandelion.msg import Contact, DroneCommand
from swarm_watch import SwarmWatch


class FaultsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.w = SwarmWatch(3)
        cls.cmds = []
        cls.lock = threading.Lock()
        cls.cmd_subs = [rospy.Subscriber(f"/cf{i}/cmd_full_state", DroneCommand, cls.on_cmd, queue_size=100)
                        for i in (1, 2, 3)]
        cls.fault = rospy.Publisher("/sim/fault", String, queue_size=10)
        cls.hand_pub = rospy.Publisher("/vicon/hand/hand", TransformStamped, queue_size=10)
        cls.cf2_pub = rospy.Publisher("/vicon/cf2/cf2", TransformStamped, queue_size=10)
        cls.contact_pub = rospy.Publisher("/dandelion/contact", Contact, queue_size=50)

    @classmethod
    def on_cmd(cls, m):
        with cls.lock:
            cls.cmds.append(m)

    def follow_for(self, seconds):
        t0 = rospy.get_time()
        while rospy.get_time() - t0 < seconds:
            self.assertEqual(self.w.state.state, "FOLLOW", f"left FOLLOW: {self.w.state.last_event}")
            rospy.sleep(0.05)

    def test_1_nan_poses_and_malformed_unity_messages(self):
        w = self.w
        w.wait_state("FOLLOW", 90)
        rospy.sleep(1.0)
        nan = float("nan")
        with self.lock:
            self.cmds.clear()
        for k in range(30):
            for pub, child in ((self.hand_pub, "hand"), (self.cf2_pub, "cf2")):
                m = TransformStamped()
                m.header.stamp = rospy.Time.now()
                m.child_frame_id = child
                m.transform.translation = Vector3(nan, 0.0, 1.0) if k % 2 else Vector3(0.0, 0.0, 1.0)
                m.transform.rotation.w = 1.0 if k % 2 else 7.0        # odd: NaN; even: broken quaternion
                pub.publish(m)
            c = Contact()
            c.header.stamp = rospy.Time.now()
            kind = k % 4
            c.event = 9 if kind == 0 else Contact.BEGIN
            c.surface = "" if kind == 1 else "soft"
            c.direction = "diagonal" if kind == 2 else ""
            c.hand_velocity = Vector3(nan, 0.0, 0.0) if kind == 3 else Vector3()
            self.contact_pub.publish(c)
            rospy.sleep(0.02)
        self.follow_for(2.0)
        self.assertTrue(w.logged("swarm", "rejected pose on /vicon/hand/hand"))
        self.assertTrue(w.logged("swarm", "rejected pose on /vicon/cf2/cf2"))
        self.assertTrue(w.logged("swarm", "ignored malformed contact"))
        with self.lock:
            cmds = list(self.cmds)
        self.assertGreater(len(cmds), 100)
        for m in cmds:
            vals = (m.position.x, m.position.y, m.position.z, m.velocity.x, m.velocity.y, m.velocity.z)
            self.assertTrue(all(math.isfinite(v) for v in vals), m)

    def test_1b_set_topology_at_run_time(self):
        from dandelion.srv import SetTopology
        w = self.w
        w.wait_state("FOLLOW", 30)
        call = rospy.ServiceProxy("/dandelion/set_topology", SetTopology)
        r = call("ring")
        self.assertTrue(r.success, r.message)
        w.wait(lambda: w.state.topology == "ring", 5, "topology ring in the state")
        r = call("pentagram")
        self.assertFalse(r.success)
        self.assertIn("pentagram", r.message)
        self.follow_for(1.0)
        self.assertEqual(w.state.topology, "ring")
        self.assertTrue(call("star").success)

    def test_2_battery_critical_lands_that_drone(self):
        w = self.w
        w.wait_state("FOLLOW", 30)
        self.fault.publish(String("cf1 battery 0.0"))
        w.wait(lambda: "cf1" in w.health and w.health["cf1"].battery_state == 2, 20, "cf1 battery critical")
        w.wait(lambda: w.state.drones[0].position.z < 0.05 and not w.health["cf1"].flying, 20, "cf1 landed")
        # It moves out of the hand's column first, then its own land goes out (here the battery model may cut
        # its motors before that: SoC 0 shuts down within a second).
        w.wait(lambda: w.logged("swarm", "land_drone"), 10, "cf1's own land requested")
        self.follow_for(1.0)       # the other two go on following
        self.assertGreater(w.state.drones[1].position.z, 0.5)
        self.assertGreater(w.state.drones[2].position.z, 0.5)

    def test_3_link_lost_lands_the_swarm(self):
        w = self.w
        w.wait_state("FOLLOW", 30)
        self.fault.publish(String("cf3 hang"))
        w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 40)
        self.assertIn("link_lost", w.during(("LAND",))[0].last_event)
        # cf2 landed by the land command; cf3 (no link) stops its motors by the firmware's setpoint watchdog.
        w.wait(lambda: all(d.position.z < 0.05 for d in w.state.drones), 20, "every drone on the ground")
        w.wait(lambda: not w.health["cf2"].flying and not w.health["cf1"].flying, 10,
               "cf1 and cf2 report motors off")
        self.assertIn(w.health["cf3"].link_state, ("dead", "lost"))
        self.assertEqual(w.state.state, "IDLE")


if __name__ == "__main__":
    rospy.init_node("test_safety_faults")
    rostest.rosrun("dandelion", "safety_faults", FaultsTest)
