#!/usr/bin/env python3
"""rostest: one crazyflie node process (and one sim process) per radio (tests/ros/radios.test).

Four software Crazyflies on two channels: radio 0 = cf1, cf2; radio 1 = cf3, cf4. The swarm node's takeoff
goes out to both radios' processes; every drone is served (its /cf<i>/pose, published by its radio's process,
rises). Delivered setpoints are counted by the software Crazyflies themselves (their ~stats service: streamed
setpoints received by each firmware) against the setpoints the swarm published, so nothing here depends on
how fast the machine is: radio 1's links hang (/sim/fault) and radio 0's drones still receive what the swarm
sends them, while radio 1's receive nothing. Then radio 1's crazyflie node is killed and the swarm's emergency
stop still reaches radio 0 at once: its answer is logged before radio 1's failure (which names the radio)."""
import json
import os
import signal
import threading
import unittest

import rospy
import rostest
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Log
from std_msgs.msg import String
from std_srvs.srv import Trigger

from dandelion.msg import DroneCommand
from dandelion.ros import contract
from dandelion.ros.waits import node_pid

from swarm_watch import SwarmWatch

RADIOS = {0: ["cf1", "cf2"], 1: ["cf3", "cf4"]}
NAMES = RADIOS[0] + RADIOS[1]


class Counts:
    """Setpoints the swarm published per drone (what the test hears on /cf<i>/cmd_full_state)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.n = {n: 0 for n in NAMES}
        self.subs = [rospy.Subscriber(contract.drone_cmd_topic(int(n[2:])), DroneCommand, self.on, n,
                                      queue_size=1000, tcp_nodelay=True) for n in NAMES]

    def on(self, _msg, name):
        with self.lock:
            self.n[name] += 1

    def snapshot(self):
        with self.lock:
            return dict(self.n)


def sim_received():
    """{drone: streamed setpoints its firmware received} from each radio's sim process."""
    out = {}
    for k in RADIOS:
        srv = f"/{contract.sim_node_name(k)}/stats"
        rospy.wait_for_service(srv, timeout=30)
        stats = json.loads(rospy.ServiceProxy(srv, Trigger)().message)
        assert sorted(stats) == sorted(RADIOS[k]), (srv, sorted(stats))   # each process has its radio's drones
        out.update({n: s["setpoints"] for n, s in stats.items()})
    return out


class RadiosTest(unittest.TestCase):
    def setUp(self):
        self.w = SwarmWatch(len(NAMES))
        self.z = {}
        self.pose_from = {}
        self.subs = [rospy.Subscriber(contract.drone_pose_topic(n), PoseStamped, self.on_pose, n, queue_size=10)
                     for n in NAMES]
        self.counts = Counts()
        self.fault = rospy.Publisher(contract.SIM_FAULT, String, queue_size=10)

    def on_pose(self, msg, name):
        self.z[name] = msg.pose.position.z
        self.pose_from[name] = msg._connection_header.get("callerid", "") if msg._connection_header else ""

    def window(self, drone, n_published):
        """(published, received) per drone over the next n_published setpoints the swarm sends `drone`."""
        p0, r0 = self.counts.snapshot(), sim_received()
        self.w.wait(lambda: self.counts.snapshot()[drone] - p0[drone] >= n_published, 30,
                    f"{n_published} setpoints published to {drone}")
        p1, r1 = self.counts.snapshot(), sim_received()
        return {n: (p1[n] - p0[n], r1[n] - r0[n]) for n in NAMES}

    def test_each_radio_its_process_a_faulted_radio_delays_no_other(self):
        w = self.w
        for k in RADIOS:
            for s in ("takeoff", "land", "emergency"):
                rospy.wait_for_service(contract.crazyflie_service(s, k), timeout=60)
        w.wait_state("FOLLOW", 90)
        # The takeoff went to each radio's process (the swarm's fan-out), and each drone is served by its own.
        for k in RADIOS:
            self.assertTrue(w.logged("swarm", "takeoff (") and
                            w.logged("swarm", f"on radio {k} via {contract.crazyflie_service('takeoff', k)}"),
                            f"no takeoff logged for radio {k}")
        w.wait(lambda: all(self.z.get(n, 0.0) > 0.3 for n in NAMES), 20, f"every /cf<i>/pose up: {self.z}")
        for k, names in RADIOS.items():
            for n in names:
                self.assertEqual(self.pose_from[n], "/" + contract.crazyflie_node_name(k), n)

        healthy = self.window("cf1", 150)
        for n in RADIOS[1]:
            self.fault.publish(String(data=f"{n} hang"))
        # The hang is in force once radio 1's firmwares stop counting; then the measured window.
        w.wait(lambda: self._stalled(RADIOS[1]), 10, "radio 1's drones stop receiving")
        faulted = self.window("cf1", 150)
        print(f"\nsetpoints (published by the swarm, received by the drone): healthy {healthy}; "
              f"radio 1 hung {faulted}")
        for n in RADIOS[0]:
            pub, got = faulted[n]
            hp, hg = healthy[n]
            print(f"{n}: delivered/published healthy {hg / max(hp, 1):.2f}, radio 1 hung {got / max(pub, 1):.2f}")
            self.assertGreater(pub, 100, (n, faulted))
            # A stalled radio-0 process would lose them: its queue_size=1 subscribers keep only the newest. (A
            # keep-alive re-send may add one after a 45 ms gap in the swarm's stream.)
            self.assertGreaterEqual(got, 0.8 * pub, f"{n} on radio 0 lost setpoints while radio 1 hung: {faulted}")
        for n in RADIOS[1]:
            self.assertEqual(faulted[n][1], 0, f"{n}: the hang did not hold: {faulted}")

        # Radio 1's crazyflie node dies. The emergency stop reaches radio 0 at once; radio 1's call fails, named.
        os.kill(node_pid("/" + contract.crazyflie_node_name(1)), signal.SIGKILL)
        res = rospy.ServiceProxy(contract.EMERGENCY, Trigger)()
        self.assertTrue(res.success, res.message)
        w.wait(lambda: w.logged("swarm", "emergency_stop") and w.logged("swarm", "on radio 1", Log.ERROR), 20,
               "the emergency's failure on radio 1 logged")
        w.wait(lambda: all(w.health[n].flight_mode == "stopped" for n in RADIOS[0]), 10,
               "radio 0's drones stopped")
        lines = [m.msg for m in w.logged("swarm", "emergency_stop")]
        ok0 = next(i for i, t in enumerate(lines) if f"on radio 0 via {contract.crazyflie_service('emergency', 0)}" in t)
        bad1 = next(i for i, t in enumerate(lines) if "on radio 1" in t)
        print("emergency, as the swarm logged it:\n  " + "\n  ".join(lines))
        self.assertLess(ok0, bad1, f"radio 0's emergency waited for dead radio 1: {lines}")
        self.assertIn(contract.crazyflie_service("emergency", 1), lines[bad1])
        w.wait(lambda: all(d.position.z < 0.05 for d in w.state.drones if d.name in RADIOS[0]), 10,
               "radio 0's drones on the floor")

    def _stalled(self, names, n=3):
        """True once none of `names` received a setpoint over n successive stats reads 0.1 s apart."""
        a = sim_received()
        for _ in range(n):
            rospy.sleep(0.1)
            b = sim_received()
            if any(b[x] != a[x] for x in names):
                return False
        return True


if __name__ == "__main__":
    rospy.init_node("test_radios")
    rostest.rosrun("dandelion", "radios", RadiosTest)
