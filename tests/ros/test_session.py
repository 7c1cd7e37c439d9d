#!/usr/bin/env python3
"""rostest: the whole scripted session with 3 software Crazyflies through cflib, the crazyflie node and the
swarm node: proximity -> takeoff -> approach -> follow the scripted hand -> contact events -> leave -> land
-> IDLE. Asserts the state sequence, the separations (drone-drone, drone-hand: never below the configured
minimum), the tracking error bound (see tracking_bound_m) and that every drone ended landed, motors off."""
import math
import unittest

import numpy as np
import rospy
import rostest

from swarm_watch import SwarmWatch, min_valid


def tracking_bound_m():
    """Star topology, full-state setpoints: in steady motion a link lags the hand by K_v/K s (docs/control.md "Impedance
    link": 0.6 s), so the error is at most v_hand·K_v/K, and never more than one move of the script (the hand rests
    after each); the drone's own tracking of a full-state setpoint adds little. Plus: the approach tolerance the follow
    starts from, ~3σ of hover jitter and mocap noise (3 cm), and the pipeline (mocap → cflib → drone, ≲ 100 ms on this
    host) at the hand's peak speed."""
    kv = rospy.get_param("/swarm/impedance/velocity_gain_ns_m")
    k = rospy.get_param("/swarm/impedance/stiffness_n_m")
    tol = rospy.get_param("/swarm/approach/arrive_tol_m")
    v_peak, move = 0.2, 0.12            # the "short" script's moves (dandelion.sim.session)
    return min(v_peak * kv / k, move) + tol + 0.03 + v_peak * 0.1


class SessionTest(unittest.TestCase):
    def test_whole_session(self):
        w = SwarmWatch(3)
        w.wait_state("IDLE", 60)
        w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 150)
        w.wait(w.all_landed, 20, "every drone landed with motors off")
        self.assertEqual(w.sequence, ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "LAND", "IDLE"])

        flying = w.during(("APPROACH", "FOLLOW", "HOLD", "LAND"))
        dmin = rospy.get_param("/swarm/safety/min_drone_separation_m")
        hmin = rospy.get_param("/swarm/safety/min_hand_separation_m")
        dd = min_valid(m.min_drone_separation_m for m in flying)
        dh = min_valid(m.min_hand_separation_m for m in flying)
        rospy.loginfo(f"session: min drone-drone {dd:.3f} m (limit {dmin}), min drone-hand {dh:.3f} m (limit {hmin})")
        self.assertGreater(dd, dmin)
        self.assertGreater(dh, hmin)

        follow = w.during(("FOLLOW",))
        follow_s = follow[-1].header.stamp.to_sec() - follow[0].header.stamp.to_sec()
        err = np.array([[math.sqrt(d.error.x ** 2 + d.error.y ** 2 + d.error.z ** 2) for d in m.drones]
                        for m in follow])
        bound = tracking_bound_m()
        rospy.loginfo(f"session: FOLLOW for {follow_s:.1f} s ({len(follow) / follow_s:.0f} states/s received), "
                      f"tracking error mean {err.mean():.3f} m, max {err.max():.3f} m (bound {bound:.3f} m)")
        self.assertGreater(follow_s, 8.0, "the script's touches take ~10 s of FOLLOW")
        self.assertLess(err.max(), bound)

        # The scripted Unity side: 4 touches, begin and end each, and the swarm node took every one.
        self.assertEqual(len(w.contacts), 8)
        self.assertEqual(len(w.logged("swarm", "contact BEGIN")), 4)
        self.assertEqual(len(w.logged("swarm", "malformed")), 0)
        for h in w.health.values():
            self.assertTrue(h.link_up, h)
        # The haptics node played one pattern per touch (texture letter + direction letter),
        # and the swarm state showed the motors vibrating while following.
        w.wait(lambda: len(w.played) >= 4, 10, "4 haptic patterns")
        self.assertEqual([m.pattern for m in w.played], ["SF", "RB", "ER", "SL"])
        self.assertTrue(any(d.vibrating for m in follow for d in m.drones))
        # RViz: drones, hand, topology links and the geofence are drawn.
        self.assertLessEqual({"drones", "hand", "links", "geofence", "setpoints"}, w.marker_ns)


if __name__ == "__main__":
    rospy.init_node("test_session")
    rostest.rosrun("dandelion", "session", SessionTest)
