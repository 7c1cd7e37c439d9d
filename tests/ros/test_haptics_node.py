#!/usr/bin/env python3
"""rostest for the haptics node (tests/ros/haptics_node.test).

Timing tolerances: onsets are compared through the VibrationCommand header stamps (set by the node
when it sends) with +-50 ms, a third of the shortest delay step (150 ms), so a loaded 2-core machine
cannot flip the order yet a wrong delay (0 or 2 steps) fails."""
import math
import threading
import unittest

import rospy
import rostest
from geometry_msgs.msg import TransformStamped
from rosgraph_msgs.msg import Log

from dandelion.msg import Contact, DroneHealth
from dandelion.ros import contract
from dandelion.ros.waits import wait_for_connections

from haptics_listener import listen

DRONES = ("cf1", "cf2", "cf3")
TOL_S = 0.05


class HapticsNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        listen(cls, DRONES)

    def wait(self, pred, timeout_s=10.0):
        return self.inbox.wait(pred, timeout_s)

    def contact(self, event, surface="", direction="", velocity=(0.0, 0.0, 0.0), fingers=()):
        m = Contact()
        m.header.stamp = rospy.Time.now()
        m.event, m.surface, m.direction = event, surface, direction
        m.hand_velocity.x, m.hand_velocity.y, m.hand_velocity.z = velocity
        m.fingers = list(fingers)
        self.pub.publish(m)

    def play(self, **kw):
        with self.cv:
            n_cmd, n_played = len(self.commands), len(self.played)
        self.contact(Contact.BEGIN, **kw)
        self.assertTrue(self.wait(lambda: len(self.played) > n_played), "no HapticsPlayed")
        rospy.sleep(0.1)
        self.contact(Contact.END)
        rospy.sleep(0.3)
        with self.cv:
            return self.played[n_played], self.commands[n_cmd:]

    def test_1_rigid_right_order_delays_and_report(self):
        played, cmds = self.play(surface="2", direction="right")
        self.assertEqual(played.pattern, "RR")
        self.assertEqual((played.texture, played.direction, played.actuator_mode), ("rigid", "right", "firmware"))
        self.assertAlmostEqual(played.freq_hz, 100.0, places=3)
        self.assertEqual(list(played.fingers), ["index", "middle", "ring"])
        self.assertEqual(list(played.drones), list(DRONES))
        for p, want in zip(played.planned_onset_s, (0.0, 0.15, 0.30)):
            self.assertAlmostEqual(p, want, places=6)
        for s, p in zip(played.sent_onset_s, played.planned_onset_s):
            self.assertTrue(math.isfinite(s) and s >= p - 1e-6 and s - p < TOL_S, (s, p))
        ons = [(d, m) for d, m in cmds if m.on]
        self.assertEqual([d for d, _ in ons[:3]], list(DRONES), "onset order of RR: index, middle, ring")
        t = [m.header.stamp.to_sec() for _, m in ons[:3]]
        self.assertAlmostEqual(t[1] - t[0], 0.15, delta=TOL_S)
        self.assertAlmostEqual(t[2] - t[0], 0.30, delta=TOL_S)
        self.assertTrue(all(abs(m.freq_hz - 100.0) < 1e-3 and abs(m.duration_s - 0.30) < 1e-6 for _, m in ons))
        # END: every motor that was switched on was switched off again
        offs = {d for d, m in cmds if not m.on}
        self.assertEqual(offs, set(DRONES))
        self.assertFalse(cmds[-1][1].on)

    def test_2_soft_forward_is_gated_and_index_ring_start_together(self):
        played, cmds = self.play(surface="sponge", direction="forward")
        self.assertEqual((played.pattern, played.actuator_mode), ("SF", "gated"))
        ons = [(d, m) for d, m in cmds if m.on][:3]
        self.assertEqual({d for d, _ in ons[:2]}, {"cf1", "cf3"})
        self.assertEqual(ons[2][0], "cf2")
        t = {d: m.header.stamp.to_sec() for d, m in ons}
        self.assertAlmostEqual(t["cf3"] - t["cf1"], 0.0, delta=TOL_S)
        self.assertAlmostEqual(t["cf2"] - t["cf1"], 0.30, delta=TOL_S)
        self.assertTrue(all(abs(m.freq_hz - 3.3) < 1e-4 for _, m in ons))

    def test_3_direction_from_hand_velocity(self):
        played, _ = self.play(surface="rubber", velocity=(0.05, 0.4, 0.0))    # no mocap hand: identity
        self.assertEqual(played.pattern, "EL")
        played, cmds = self.play(surface="rubber", velocity=(0.01, 0.0, 0.0))  # below threshold: together
        self.assertEqual(played.pattern, "EN")
        self.assertTrue(all(abs(s) < TOL_S for s in played.sent_onset_s))

    def test_5_hand_frame_and_mocap_velocity_from_vicon(self):
        pub = rospy.Publisher(contract.vicon_topic("hand"), TransformStamped, queue_size=10)
        state = {"yaw": math.pi / 2, "vy": 0.0, "stop": False}

        def stream():
            rate, t0 = rospy.Rate(50), rospy.Time.now()
            while not state["stop"] and not rospy.is_shutdown():
                now = rospy.Time.now()
                m = TransformStamped()
                m.header.stamp = now
                m.child_frame_id = "hand"
                m.transform.translation.y = state["vy"] * (now - t0).to_sec()
                m.transform.translation.z = 1.0
                m.transform.rotation.z = math.sin(state["yaw"] / 2)
                m.transform.rotation.w = math.cos(state["yaw"] / 2)
                pub.publish(m)
                rate.sleep()
        th = threading.Thread(target=stream, daemon=True)
        th.start()
        try:
            rospy.sleep(1.0)
            # hand yawed 90 deg: its +x is world +y, so moving along world +x is toward the hand's right
            played, _ = self.play(surface="wood", velocity=(0.4, 0.0, 0.0))
            self.assertEqual(played.pattern, "RR")
            # zero velocity in the Contact: the node uses the mocap hand's own motion (world +y = forward)
            state["vy"] = 0.3
            rospy.sleep(0.5)
            played, _ = self.play(surface="wood")
            self.assertEqual(played.pattern, "RF")
        finally:
            state["stop"] = True
            th.join(2.0)

    def test_6_actuator_mode_follows_what_each_crazyflie_node_drone_reports(self):
        """The test plays the crazyflie node's part: /cf<i>/health with the interface found at connect."""
        pubs = {d: rospy.Publisher(f"/{d}/health", DroneHealth, queue_size=1, latch=True) for d in DRONES}
        wait_for_connections(list(pubs.values()), 30)

        def report(**actuators):
            for d, a in actuators.items():
                m = DroneHealth()
                m.header.stamp, m.name, m.vibration_actuator = rospy.Time.now(), d, a
                pubs[d].publish(m)
            rospy.sleep(0.5)
        report(cf1="modified", cf2="modified", cf3="stock")
        played, _ = self.play(surface="soft", direction="right")
        self.assertEqual(played.actuator_mode, "gated,modified")       # cf3 (ring) is gated at 3.3 Hz
        report(cf3="modified")
        for surface in ("soft", "rigid"):
            played, cmds = self.play(surface=surface, direction="right")
            self.assertEqual(played.actuator_mode, "modified", surface)
            self.assertTrue(cmds, "commands still go out")

    def test_4_bad_surface_and_direction_vibrate_nothing_and_warn(self):
        for kw, word in (({"surface": "lava", "direction": "left"}, "lava"),
                         ({"surface": "wood", "direction": "up"}, "'up'")):
            with self.cv:
                n_cmd, n_played, n_log = len(self.commands), len(self.played), len(self.logs)
            self.contact(Contact.BEGIN, **kw)
            self.assertTrue(self.wait(lambda: len(self.played) > n_played), "no HapticsPlayed for refusal")
            self.assertTrue(self.wait(lambda: any(word in l.msg and l.level == Log.WARN
                                                  for l in self.logs[n_log:])), f"no warning naming {word}")
            rospy.sleep(0.5)    # anything wrongly played would have been sent by now (rank 0 goes at once)
            with self.cv:
                self.assertEqual(self.commands[n_cmd:], [])
                self.assertEqual(self.played[n_played].pattern, "")


if __name__ == "__main__":
    rospy.init_node("test_haptics_node")
    rostest.rosrun("dandelion", "haptics_node", HapticsNodeTest)
