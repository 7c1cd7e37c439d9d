#!/usr/bin/env python3
"""rostest: the swarm node is killed with SIGKILL in FOLLOW, while it streams every drone's setpoints. The
crazyflie node's setpoint watchdog takes over: after setpoint_timeout_s (0.5 s) it hands each drone to the
high-level commander, hovering at its last setpoint (flight mode "hold"), and after hold_land_timeout_s
(5 s) more it lands them (motors off at the end of the land). The firmware's own watchdog never has to act
(no lock on /sim/events): the host landed them."""
import os
import signal
import threading
import time
import unittest

import rospy
import rostest
from geometry_msgs.msg import TransformStamped
from std_msgs.msg import Bool, String

from dandelion.msg import DroneHealth
from dandelion.ros import contract
from true_heights import TrueHeights
from dandelion.ros.waits import Inbox, node_pid, wait_for_connections

NAMES = ["cf1", "cf2", "cf3"]
HAND_M = (-0.5, 0.0, 0.7)


class KilledSwarmNodeTest(unittest.TestCase):
    def setUp(self):
        self.inbox = Inbox()
        self.modes = {n: [] for n in NAMES}          # each flight mode change: (monotonic s, mode)
        self.health, self.events = {}, []
        self.state = None
        self.subs = [rospy.Subscriber(contract.drone_health_topic(n), DroneHealth, self.inbox.callback(self.on_health),
                                      queue_size=50) for n in NAMES]
        self.truth = TrueHeights(NAMES)
        self.subs.append(rospy.Subscriber(contract.SIM_EVENTS, String,
                                          self.inbox.callback(lambda m: self.events.append(m.data)), queue_size=100))
        from dandelion.msg import SwarmState
        self.subs.append(rospy.Subscriber(contract.STATE, SwarmState,
                                          self.inbox.callback(lambda m: setattr(self, "state", m)), queue_size=5))
        self.stop = threading.Event()
        self.hand = rospy.Publisher(contract.vicon_topic(contract.HAND_SUBJECT), TransformStamped, queue_size=10)
        self.proximity = rospy.Publisher(contract.PROXIMITY, Bool, queue_size=1, latch=True)
        threading.Thread(target=self.vicon_hand, daemon=True).start()

    def tearDown(self):
        self.stop.set()

    def vicon_hand(self):
        rate = rospy.Rate(100)
        while not self.stop.is_set() and not rospy.is_shutdown():
            m = TransformStamped()
            m.header.stamp, m.header.frame_id, m.child_frame_id = rospy.Time.now(), "world", "hand"
            m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = HAND_M
            m.transform.rotation.w = 1.0
            self.hand.publish(m)
            rate.sleep()

    def on_health(self, m):
        self.health[m.name] = m
        if not self.modes[m.name] or self.modes[m.name][-1][1] != m.flight_mode:
            self.modes[m.name].append((time.monotonic(), m.flight_mode))

    def test_crazyflie_node_hovers_then_lands_them(self):
        wait = self.inbox.wait
        self.assertTrue(wait(lambda: all(n in self.health and self.health[n].link_up for n in NAMES), 60),
                        f"links not up: {self.health}")
        self.assertTrue(wait_for_connections([self.proximity], 30), "the swarm node never subscribed to proximity")
        self.proximity.publish(Bool(data=True))
        self.assertTrue(wait(lambda: self.state is not None and self.state.state == "FOLLOW"
                             and all(self.health[n].flight_mode == "streaming" for n in NAMES), 90),
                        f"state {self.state and self.state.state}, modes {self.modes}")
        time.sleep(1.0)                             # following the hand for a moment
        os.kill(node_pid("/swarm"), signal.SIGKILL)
        t_kill = time.monotonic()
        n_events = len(self.events)
        # hold (the crazyflie node's setpoint watchdog), then landing, then on the ground: idle.
        def after_kill(n):
            return [m for t, m in self.modes[n] if t > t_kill]
        self.assertTrue(wait(lambda: all(after_kill(n)[-1:] == ["idle"] for n in NAMES), 40),
                        f"flight modes after the kill: { {n: after_kill(n) for n in NAMES} }")
        for n in NAMES:
            self.assertEqual(after_kill(n), ["hold", "landing", "idle"], n)
            t_hold = next(t for t, m in self.modes[n] if t > t_kill and m == "hold")
            t_land = next(t for t, m in self.modes[n] if t > t_kill and m == "landing")
            held = self.truth.between(n, t_hold, t_land)
            self.assertTrue(held, f"{n}: no true pose while in hold")
            self.assertGreater(min(held), 0.3, f"{n}: lost height while holding: min z {min(held):.3f} m")
        self.assertTrue(wait(lambda: all(self.truth.now(n) < 0.05 for n in NAMES), 20),
                        {n: self.truth.now(n) for n in NAMES})
        # Each firmware reports the end of its land (motors off) a little after it touches down.
        def landed():
            return sorted(e.split(" ", 1)[0] for e in self.events[n_events:] if "landed: motors off" in e)
        self.assertTrue(wait(lambda: landed() == NAMES, 20), self.events[n_events:])
        since = self.events[n_events:]
        self.assertFalse([e for e in since if "locked" in e], f"the firmware had to step in: {since}")
        rospy.loginfo("killed swarm node: hold after %s s, landing after %s s",
                      {n: round(next(t for t, m in self.modes[n] if t > t_kill and m == "hold") - t_kill, 3)
                       for n in NAMES},
                      {n: round(next(t for t, m in self.modes[n] if t > t_kill and m == "landing") - t_kill, 3)
                       for n in NAMES})


if __name__ == "__main__":
    rospy.init_node("test_killed_swarm_node")
    rostest.rosrun("dandelion", "killed_swarm_node", KilledSwarmNodeTest)
