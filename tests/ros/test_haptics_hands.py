#!/usr/bin/env python3
"""rostest for the haptics node with two hands (tests/ros/haptics_hands.test): Contact.hand routes each contact
to its hand's five drones (right cf1-5, left cf6-10), in that hand's direction order.

Order is checked on the node's send stamps; spacing within +-50 ms of the 150 ms rigid step (a third of it, as
tests/ros/test_haptics_node.py), so a loaded machine cannot flip the order yet a wrong rank fails."""
import unittest

import rospy
import rostest
from rosgraph_msgs.msg import Log

from dandelion.msg import Contact

from haptics_listener import listen

RIGHT = ("cf1", "cf2", "cf3", "cf4", "cf5")       # thumb, index, middle, ring, little
LEFT = ("cf6", "cf7", "cf8", "cf9", "cf10")
TOL_S = 0.05


class HapticsHandsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        listen(cls, RIGHT + LEFT)

    def wait(self, pred, timeout_s=10.0):
        return self.inbox.wait(pred, timeout_s)

    def contact(self, event, hand="", surface="", direction="", fingers=()):
        m = Contact()
        m.header.stamp = rospy.Time.now()
        m.event, m.hand, m.surface, m.direction, m.fingers = event, hand, surface, direction, list(fingers)
        self.pub.publish(m)

    def counts(self):
        with self.cv:
            return len(self.commands), len(self.played), len(self.logs)

    def play(self, hand, **kw):
        n_cmd, n_played, _ = self.counts()
        self.contact(Contact.BEGIN, hand, **kw)
        self.assertTrue(self.wait(lambda: len(self.played) > n_played), "no HapticsPlayed")
        rospy.sleep(0.1)
        self.contact(Contact.END, hand)
        rospy.sleep(0.3)
        with self.cv:
            return self.played[n_played], self.commands[n_cmd:]

    def check_sweep(self, cmds, order):
        ons = [(d, m) for d, m in cmds if m.on]
        self.assertEqual({d for d, _ in ons}, set(order), "only the hand's own drones vibrate")
        first = {}
        for d, m in ons:
            first.setdefault(d, m.header.stamp.to_sec())
        self.assertEqual(sorted(first, key=first.get), list(order))
        t0 = first[order[0]]
        for rank, d in enumerate(order):
            self.assertAlmostEqual(first[d] - t0, 0.15 * rank, delta=TOL_S)

    def test_1_left_hand_moving_right_plays_on_the_left_drones_from_its_little_finger(self):
        played, cmds = self.play("left", surface="wood", direction="right")
        self.assertEqual((played.pattern, played.hand), ("RR", "left"))
        self.assertEqual(list(played.fingers), ["thumb", "index", "middle", "ring", "little"])
        self.assertEqual(list(played.drones), list(LEFT))
        self.check_sweep(cmds, tuple(reversed(LEFT)))     # world right: little (leftmost) ... thumb

    def test_2_empty_hand_is_the_right_hand_from_its_thumb(self):
        played, cmds = self.play("", surface="wood", direction="right")
        self.assertEqual((played.pattern, played.hand), ("RR", "right"))
        self.check_sweep(cmds, RIGHT)                      # world right: thumb (leftmost) ... little

    def test_3_fingers_are_the_named_hands(self):
        played, cmds = self.play("left", surface="rubber", direction="none", fingers=["index", "ring"])
        self.assertEqual((played.hand, list(played.drones)), ("left", ["cf7", "cf9"]))
        self.assertEqual({d for d, m in cmds if m.on}, {"cf7", "cf9"})

    def test_4_end_on_one_hand_leaves_the_other_playing(self):
        n_cmd, n_played, _ = self.counts()
        # soft, no direction: one 0.6 s pulse per finger, the sweep repeating every 1.0 s while the contact lasts
        self.contact(Contact.BEGIN, "right", surface="soft", direction="none")
        self.contact(Contact.BEGIN, "left", surface="soft", direction="none")
        self.assertTrue(self.wait(lambda: len(self.played) >= n_played + 2))
        self.contact(Contact.END, "left")
        rospy.sleep(0.2)
        with self.cv:
            n_end = len(self.commands)
        # the right hand's sweep comes round again (its second switch-on of every drone) after the left's END
        self.assertTrue(self.wait(lambda: all(sum(1 for d, m in self.commands[n_cmd:] if m.on and d == r) >= 2
                                              for r in RIGHT), 10.0), "the right hand stopped repeating")
        self.contact(Contact.END, "right")
        rospy.sleep(0.3)
        with self.cv:
            self.assertEqual([d for d, m in self.commands[n_end:] if m.on and d in LEFT], [],
                             "the left hand played after its END")
            self.assertEqual(sorted(p.hand for p in self.played[n_played:n_played + 2]), ["left", "right"])

    def test_5_unknown_hand_is_refused_with_a_warning_naming_it(self):
        n_cmd, n_played, n_log = self.counts()
        self.contact(Contact.BEGIN, "middle_hand", surface="wood", direction="right")
        self.assertTrue(self.wait(lambda: len(self.played) > n_played), "no HapticsPlayed for the refusal")
        self.assertTrue(self.wait(lambda: any("unknown hand 'middle_hand'" in l.msg and l.level == Log.WARN
                                              for l in self.logs[n_log:])), "no warning naming the hand")
        rospy.sleep(0.5)      # anything wrongly played would have gone out by now (rank 0 is sent at once)
        with self.cv:
            self.assertEqual(self.commands[n_cmd:], [])
            self.assertEqual((self.played[n_played].pattern, self.played[n_played].hand), ("", "middle_hand"))


if __name__ == "__main__":
    rospy.init_node("test_haptics_hands")
    rostest.rosrun("dandelion", "haptics_hands", HapticsHandsTest)
