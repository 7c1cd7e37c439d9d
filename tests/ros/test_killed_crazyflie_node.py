#!/usr/bin/env python3
"""rostest: the crazyflie node (the only process talking to the drones) is killed with SIGKILL while it
streams setpoints. Nothing on the host can land the drones any more; the firmware's own setpoint watchdog
must: level out and hold height once the last setpoint is older than 0.5 s, motors off and locked once it
is older than 2 s. Checked on what the software Crazyflies report (/sim/events, with the setpoint's age in
sim time) and on their true poses (/vicon/cf<i>/cf<i>)."""
import os
import signal
import time
import unittest

import rospy
import rostest
from std_msgs.msg import String

from dandelion.msg import DroneCommand, DroneHealth
from dandelion.ros import contract
from true_heights import TrueHeights
from dandelion.ros.waits import Inbox, node_pid
from dandelion.sim.commander import SHUTDOWN_TIMEOUT_S, STABILIZE_TIMEOUT_S

NAMES = ["cf1", "cf2", "cf3"]
HOME = {"cf1": (0.0, 0.3), "cf2": (0.0, 0.0), "cf3": (0.0, -0.3)}
NODE = "/dandelion/crazyflie"
# The firmware checks the watchdog on its control tick (the sim's 100 Hz); the sim's physics loop may
# resynchronise after falling 0.25 s behind on a loaded host. An age past the bound by more than this is
# a watchdog that did not fire. (Ages are printed to the ms: a 0.5004 s age reads "0.500".)
TICK_SLACK_S = 0.35


def parse_event(text):
    """("cf1", 12.3456, "locked: ...") from a /sim/events string."""
    drone, t, what = text.split(" ", 2)
    return drone, float(t), what


def age_in(what):
    """The setpoint age a watchdog event reports: '... no setpoint for 2.004 s (> 2 s)' -> 2.004."""
    return float(what.split("no setpoint for ", 1)[1].split(" ", 1)[0])


class KilledCrazyflieNodeTest(unittest.TestCase):
    def setUp(self):
        self.inbox = Inbox()
        self.health, self.events = {}, []
        on_health = self.inbox.callback(lambda m, n: self.health.__setitem__(n, m))
        self.subs = [rospy.Subscriber(contract.drone_health_topic(n), DroneHealth, on_health, n) for n in NAMES]
        self.truth = TrueHeights(NAMES)
        self.subs.append(rospy.Subscriber(contract.SIM_EVENTS, String,
                                          self.inbox.callback(lambda m: self.events.append(parse_event(m.data))),
                                          queue_size=100))
        self.cmd = {n: rospy.Publisher(contract.drone_cmd_topic(i + 1), DroneCommand, queue_size=10)
                    for i, n in enumerate(NAMES)}
        rospy.wait_for_service(NODE + "/takeoff", timeout=60)

    def send(self, x_off):
        for n in NAMES:
            m = DroneCommand()
            m.header.stamp = rospy.Time.now()
            m.mode = DroneCommand.FULL_STATE
            m.position.x, m.position.y, m.position.z = HOME[n][0] + x_off, HOME[n][1], 0.5
            self.cmd[n].publish(m)

    def test_firmware_watchdog_levels_out_then_stops_the_motors(self):
        wait = self.inbox.wait
        self.assertTrue(wait(lambda: all(n in self.health and self.health[n].link_up for n in NAMES), 60),
                        f"links not up: {self.health}")
        from dandelion.srv import Takeoff
        res = rospy.ServiceProxy(NODE + "/takeoff", Takeoff)(groupMask=0, height=0.0)   # the node's 0.5 m, 1 s
        self.assertTrue(res.success, res.message)
        self.assertTrue(wait(lambda: all(abs(self.truth.now(n) - 0.5) < 0.1 for n in NAMES), 20),
                        {n: self.truth.now(n) for n in NAMES})
        # Stream (as the swarm node does) until the drones are in streamed control, then a little more.
        deadline = time.monotonic() + 20
        while not all(self.health[n].flight_mode == "streaming" for n in NAMES):
            self.assertLess(time.monotonic(), deadline, {n: self.health[n].flight_mode for n in NAMES})
            self.send(0.1)
            time.sleep(0.02)
        for _ in range(50):
            self.send(0.1)
            time.sleep(0.02)
        pid = node_pid(NODE)
        before = len(self.events)    # what the firmware did before (takeoff-time events arrived long ago)
        os.kill(pid, signal.SIGKILL)
        t_kill = time.monotonic()
        self.send(0.1)           # nobody listens any more: the drones' last setpoint is from before the kill
        # Every drone: level out after 0.5 s, then locked (motors off) after 2 s, both in the firmware's bounds.
        def watchdog_events():
            got = {}
            for d, t, what in self.events[before:]:
                if "setpoint watchdog" in what:
                    got.setdefault(d, {})["lock" if what.startswith("locked:") else "level"] = (t, what)
            return got
        self.assertTrue(wait(lambda: all(len(watchdog_events().get(n, {})) == 2 for n in NAMES), 20),
                        f"watchdog events: {watchdog_events()}, all since the kill: {self.events[before:]}")
        got = watchdog_events()
        for n in NAMES:
            (t_level, level), (t_lock, lock) = got[n]["level"], got[n]["lock"]
            self.assertTrue(STABILIZE_TIMEOUT_S <= age_in(level) <= STABILIZE_TIMEOUT_S + TICK_SLACK_S, (n, level))
            self.assertTrue(SHUTDOWN_TIMEOUT_S <= age_in(lock) <= SHUTDOWN_TIMEOUT_S + TICK_SLACK_S, (n, lock))
            self.assertLess(t_level, t_lock, n)
            # In between, the drone held its height (level-out keeps the height loop): truth samples taken
            # between the two events (sim time is the same monotonic clock as this process's).
            held = self.truth.between(n, t_level + 0.05, t_lock - 0.05)
            self.assertTrue(held, f"{n}: no true pose between level-out and lock")
            self.assertGreater(min(held), 0.3, f"{n}: lost height while levelled out: min z {min(held):.3f} m")
        # Motors off: they fall and stay on the ground.
        self.assertTrue(wait(lambda: all(self.truth.now(n) < 0.05 for n in NAMES), 20),
                        {n: self.truth.now(n) for n in NAMES})
        rospy.loginfo("killed crazyflie node at t=%.3f; watchdog ages: %s", t_kill,
                      {n: (age_in(got[n]["level"][1]), age_in(got[n]["lock"][1])) for n in NAMES})


if __name__ == "__main__":
    rospy.init_node("test_killed_crazyflie_node")
    rostest.rosrun("dandelion", "killed_crazyflie_node", KilledCrazyflieNodeTest)
