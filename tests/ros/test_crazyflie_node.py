#!/usr/bin/env python3
"""rostest: the crazyflie node flies three software Crazyflies through cflib: takeoff (service), streamed
setpoints on /cf<i>/cmd_full_state, poses on /cf<i>/pose, mocap forwarded as extpos (health shows it),
a vibration command reaching the sim's motor, Crazyswarm's per-drone land, a drone dying (its health says
so, the others keep flying), land for all, a per-drone emergency stop; then a land taken back: a setpoint
stamped before the land service was called leaves the drone landing, setpoints stamped after it take it back."""
import time
import unittest

import rospy
import rostest
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Log
from std_msgs.msg import String
from std_srvs.srv import Trigger

from dandelion.msg import DroneCommand, DroneHealth, VibrationCommand, VibrationEdge
from dandelion.ros import contract
from dandelion.ros.waits import Inbox, wait_for_connections
from dandelion.srv import Land, Takeoff

NAMES = ["cf1", "cf2", "cf3"]
HOME = {"cf1": (0.0, 0.3), "cf2": (0.0, 0.0), "cf3": (0.0, -0.3)}


class CrazyflieNodeTest(unittest.TestCase):
    def setUp(self):
        self.inbox = Inbox()
        self.wait = self.inbox.wait
        self.pose = {}
        self.health = {}
        self.edges = []
        self.cf2_health = []      # every /cf2/health message (event-triggered ones included)
        self.logs = []            # the crazyflie node's /rosout lines
        on_pose = self.inbox.callback(lambda msg, n: self.pose.__setitem__(n, msg))
        on_health = self.inbox.callback(lambda msg, n: self.health.__setitem__(n, msg))
        self.subs = [rospy.Subscriber(f"/{n}/pose", PoseStamped, on_pose, n) for n in NAMES]
        self.subs += [rospy.Subscriber(f"/{n}/health", DroneHealth, on_health, n) for n in NAMES]
        self.subs.append(rospy.Subscriber(contract.SIM_VIBRATION, VibrationEdge, self.inbox.callback(self.edges.append)))
        self.subs.append(rospy.Subscriber("/cf2/health", DroneHealth, self.inbox.callback(self.cf2_health.append),
                                          queue_size=100))
        self.subs.append(rospy.Subscriber("/rosout", Log, self.inbox.callback(
            lambda m: self.logs.append(m.msg) if m.name == "/dandelion/crazyflie" else None), queue_size=100))
        self.cmd = {n: rospy.Publisher(contract.drone_cmd_topic(i + 1), DroneCommand, queue_size=10)
                    for i, n in enumerate(NAMES)}
        self.vib = rospy.Publisher(contract.drone_vibration_topic(1), VibrationCommand, queue_size=10)
        self.fault = rospy.Publisher("/sim/fault", String, queue_size=10)
        for s in ("/dandelion/crazyflie/takeoff", "/dandelion/crazyflie/land", "/cf2/land", "/cf2/takeoff",
                  "/cf1/emergency"):
            rospy.wait_for_service(s, timeout=60)
        wait_for_connections([self.fault], 20)

    def z(self, n):
        return self.pose[n].pose.position.z

    def setpoint(self, name, position, stamp):
        m = DroneCommand()
        m.header.stamp = stamp
        m.mode = DroneCommand.POSITION
        m.position.x, m.position.y, m.position.z = position
        self.cmd[name].publish(m)

    def stream(self, names, seconds, dx_m):
        """Setpoints at 50 Hz moving each drone dx_m along x from its home over `seconds`, then holding."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds + 0.5:
            s = min(1.0, (time.monotonic() - t0) / seconds)
            for n in names:
                m = DroneCommand()
                m.header.stamp = rospy.Time.now()
                m.mode = DroneCommand.FULL_STATE
                m.position.x, m.position.y, m.position.z = HOME[n][0] + s * dx_m, HOME[n][1], 0.5
                m.velocity.x = dx_m / seconds if s < 1.0 else 0.0
                self.cmd[n].publish(m)
            time.sleep(0.02)

    def test_takeoff_stream_vibrate_land(self):
        self.assertTrue(self.wait(lambda: all(n in self.health and self.health[n].link_up for n in NAMES), 30),
                        f"links not up: {self.health}")
        self.assertTrue(self.wait(lambda: all(n in self.pose for n in NAMES), 10), "no poses published")
        # The sim's mocap (/vicon/cf<i>/cf<i>) reaches the node and goes on to the drones as extpos.
        self.assertTrue(self.wait(lambda: all(0 <= self.health[n].extpos_age_s < 0.5 for n in NAMES), 10),
                        {n: self.health[n].extpos_age_s for n in NAMES})
        res = rospy.ServiceProxy("/dandelion/crazyflie/takeoff", Takeoff)(groupMask=0, height=0.0)   # node defaults
        self.assertTrue(res.success, res.message)
        self.assertTrue(self.wait(lambda: all(abs(self.z(n) - 0.5) < 0.08 for n in NAMES), 10),
                        {n: self.z(n) for n in NAMES})
        self.stream(NAMES, 1.5, 0.2)
        for n in NAMES:
            p = self.pose[n].pose.position
            # 0.2 m along x, the rest held: 0.08 m covers the controller's settling and the estimate's noise.
            self.assertAlmostEqual(p.x, HOME[n][0] + 0.2, delta=0.08, msg=n)
            self.assertAlmostEqual(p.y, HOME[n][1], delta=0.08, msg=n)
            self.assertAlmostEqual(p.z, 0.5, delta=0.08, msg=n)
            self.assertEqual(self.health[n].flight_mode, "streaming", n)
        # Vibration at 8 Hz for 0.3 s on cf1: the sim's motor turns on, then off.
        v = VibrationCommand(on=True, freq_hz=8.0, duration_s=0.3)
        self.vib.publish(v)
        self.assertTrue(self.wait(lambda: [e.on for e in self.edges if e.drone == "cf1"][:2] == [True, False], 10),
                        [(e.drone, e.on) for e in self.edges])
        self.assertAlmostEqual([e for e in self.edges if e.drone == "cf1"][0].freq_hz, 8.0, delta=0.1)
        # Crazyswarm's per-drone land: cf2 lands, the others keep hovering (handed back to the HL commander).
        res = rospy.ServiceProxy("/cf2/land", Land)(groupMask=0, height=0.0)
        self.assertTrue(res.success, res.message)
        self.assertTrue(self.wait(lambda: self.z("cf2") < 0.05, 10), self.z("cf2"))
        for n in ("cf1", "cf3"):
            self.assertAlmostEqual(self.z(n), 0.5, delta=0.1, msg=n)
        # cf3 dies (sim fault): its health says so within a bounded time, cf1 keeps hovering.
        self.fault.publish(String(data="cf3 die"))
        self.assertTrue(self.wait(lambda: self.health["cf3"].link_state in ("lost", "dead"), 5),
                        self.health["cf3"])
        self.assertIn(self.health["cf3"].health, ("link_lost", "link_dead"))
        self.assertTrue(self.health["cf1"].link_up)
        self.assertAlmostEqual(self.z("cf1"), 0.5, delta=0.1)
        res = rospy.ServiceProxy("/dandelion/crazyflie/land", Land)(groupMask=0, height=0.0, duration=rospy.Duration(1.0))
        self.assertFalse(res.success)      # refused for the dead cf3, and it says so; sent to cf1 and cf2
        self.assertIn("refused for cf3", res.message)
        self.assertIn("cf1", res.message)
        self.assertTrue(self.wait(lambda: self.z("cf1") < 0.05, 10), self.z("cf1"))
        self.assertTrue(self.wait(lambda: not self.health["cf1"].flying, 5))
        res = rospy.ServiceProxy("/cf1/emergency", Trigger)()
        self.assertTrue(res.success, res.message)
        self.assertTrue(self.wait(lambda: self.health["cf1"].flight_mode == "stopped", 5))
        self.land_taken_back()

    def land_taken_back(self):
        """cf2 takes off and lands (3 s) through its services. A setpoint stamped before the land was called,
        arriving after it (as one the swarm node published just before its land may), is ignored, and the
        node says why; setpoints stamped after the land take cf2 back: it stops descending."""
        res = rospy.ServiceProxy("/cf2/takeoff", Takeoff)(groupMask=0, height=0.0)
        self.assertTrue(res.success, res.message)
        self.assertTrue(self.wait(lambda: abs(self.z("cf2") - 0.5) < 0.08
                                  and self.health["cf2"].flight_mode == "hover", 10),
                        (self.z("cf2"), self.health["cf2"].flight_mode))
        before = rospy.Time.now()
        res = rospy.ServiceProxy("/cf2/land", Land)(groupMask=0, height=0.0, duration=rospy.Duration(3.0))
        self.assertTrue(res.success, res.message)
        self.setpoint("cf2", (0.0, 0.0, 0.5), before)
        refused = "cf2: setpoint ignored: landing: setpoint issued before its land"
        self.assertTrue(self.wait(lambda: any(refused in m for m in self.logs), 10), self.logs[-5:])
        self.assertTrue(self.wait(lambda: self.health["cf2"].flight_mode == "landing", 5), self.health["cf2"])
        self.assertTrue(self.wait(lambda: self.z("cf2") < 0.42, 5), self.z("cf2"))     # well into its descent
        self.assertFalse([h.last_event for h in self.cf2_health if h.last_event.startswith("land_taken_back")])
        p = self.pose["cf2"].pose.position
        hold = (p.x, p.y, p.z)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.5:          # past the end of the 3 s land
            self.setpoint("cf2", hold, rospy.Time.now())
            time.sleep(0.02)
        back = [h for h in self.cf2_health if h.last_event.startswith("land_taken_back")]
        self.assertTrue(back and back[0].flight_mode == "streaming", [h.last_event for h in self.cf2_health[-5:]])
        self.assertIn("after the land", back[0].last_event)
        # It held where it was taken back (it was descending then: 0.08 m for that and the estimate's noise);
        # landed, it would be on the floor by now.
        self.assertAlmostEqual(self.z("cf2"), hold[2], delta=0.08)
        self.assertGreater(self.z("cf2"), 0.2)
        res = rospy.ServiceProxy("/cf2/land", Land)(groupMask=0, height=0.0)
        self.assertTrue(res.success, res.message)
        self.assertTrue(self.wait(lambda: self.z("cf2") < 0.05, 10), self.z("cf2"))


if __name__ == "__main__":
    rospy.init_node("test_crazyflie_node", anonymous=True)
    rostest.rosrun("dandelion", "crazyflie_node_fly", CrazyflieNodeTest)
