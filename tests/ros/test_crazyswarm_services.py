#!/usr/bin/env python3
"""rostest: three software Crazyflies flown only through Crazyswarm's services of the crazyflie node, as a lab
script flies them. Group masks; a figure-8 (poly4d pieces) uploaded per drone, started per drone on cf1 and
at the node level for group 2 (cf2, cf3) while cf1 must stay put; /cf<i>/pose compared with the uploaded
polynomial at each pose's stamp since the start (the start offset fitted once per flight, within 0.5 s); go_to
absolute with a yaw, relative per drone and per group; land and takeoff keeping that yaw; land for all. Bad
requests (unknown trajectory, empty or oversized uploads, wrong coefficient counts, NaN, negative or zero
durations, a go_to on the ground) are answered success=false naming the problem, while the drones keep
hovering where they were."""
import math
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
from geometry_msgs.msg import Point, PoseStamped

from dandelion.msg import DroneHealth, TrajectoryPolynomialPiece
from dandelion.ros import contract
from dandelion.ros.waits import Inbox
from dandelion.sim.figure8 import figure8_pieces
from dandelion.srv import GoTo, Land, SetGroupMask, StartTrajectory, Takeoff, UploadTrajectory

NAMES = ["cf1", "cf2", "cf3"]
HOME = {"cf1": (0.0, 0.3), "cf2": (0.0, 0.0), "cf3": (0.0, -0.3)}
NODE = "/" + contract.CRAZYFLIE_NODE
FIG8_S = 6.0
FIG8 = figure8_pieces(a=0.25, b=0.12, duration_s=FIG8_S, n_pieces=12)   # peak speed 0.57 m/s
TRAJ_ID = 3
TRACK_M = 0.05         # the task's bound: the pose follows the polynomial within 5 cm
STILL_M = 0.05         # a hovering drone that was told nothing (a figure-8 or go_to would move it > 0.1 m)


def poly_at(pieces, t):
    """(x, y, z) of the uploaded pieces at t s from the start (held at the end)."""
    for c, d in pieces:
        if t <= d:
            return np.array([np.polynomial.polynomial.polyval(max(t, 0.0), c[:, k]) for k in range(3)])
        t -= d
    c, d = pieces[-1]
    return np.array([np.polynomial.polynomial.polyval(d, c[:, k]) for k in range(3)])


def piece_msgs(pieces):
    return [TrajectoryPolynomialPiece(poly_x=c[:, 0].tolist(), poly_y=c[:, 1].tolist(), poly_z=c[:, 2].tolist(),
                                      poly_yaw=c[:, 3].tolist(), duration=rospy.Duration.from_sec(d))
            for c, d in pieces]


def yaw_deg(pose):
    q = pose.orientation
    return math.degrees(2.0 * math.atan2(q.z, q.w))


class CrazyswarmServicesTest(unittest.TestCase):
    def setUp(self):
        self.inbox = Inbox()
        self.lock = threading.Lock()
        self.track = {n: [] for n in NAMES}          # (stamp s, position (3,)) of every pose
        self.pose, self.health = {}, {}

        def on_pose(msg, n):
            p = msg.pose.position
            with self.lock:
                self.pose[n] = msg.pose
                self.track[n].append((msg.header.stamp.to_sec(), np.array([p.x, p.y, p.z])))
        self.subs = [rospy.Subscriber(contract.drone_pose_topic(n), PoseStamped, self.inbox.callback(on_pose), n,
                                      queue_size=100) for n in NAMES]
        self.subs += [rospy.Subscriber(contract.drone_health_topic(n), DroneHealth,
                                       self.inbox.callback(lambda m, n: self.health.__setitem__(n, m)), n)
                      for n in NAMES]
        for s in ("takeoff", "land", "go_to", "start_trajectory"):
            rospy.wait_for_service(contract.crazyflie_service(s), timeout=60)
        rospy.wait_for_service(contract.drone_service("cf3", "notify_setpoints_stop"), timeout=60)
        self.srv = {}

    # ---- helpers -------------------------------------------------------------------------------------
    def call(self, name, srv, *args, ok=True, **kw):
        """Call a service; assert its success flag; return its message."""
        key = (name, srv)
        if key not in self.srv:
            self.srv[key] = rospy.ServiceProxy(name, srv)
        res = self.srv[key](*args, **kw)
        self.assertEqual(res.success, ok, f"{name}: {res.message}")
        return res.message

    def drone(self, n, service):
        return contract.drone_service(n, service)

    def node(self, service):
        return contract.crazyflie_service(service)

    def where(self, n):
        with self.lock:
            p = self.pose[n].position
        return np.array([p.x, p.y, p.z])

    def since(self, n, t0):
        with self.lock:
            return [(t, p) for t, p in self.track[n] if t >= t0]

    def settle(self, names, target, tol_m=0.05, timeout_s=10.0):
        ok = self.inbox.wait(lambda: all(np.linalg.norm(self.where(n) - target[n]) < tol_m for n in names), timeout_s)
        self.assertTrue(ok, {n: (self.where(n).round(3).tolist(), target[n]) for n in names})

    def hovering_at(self, t1, span_s=0.5):
        """Each drone's mean pose over the span_s before t1 (the estimate's noise averaged out)."""
        return {n: np.mean([p for t, p in self.since(n, t1 - span_s) if t <= t1], axis=0) for n in NAMES}

    def assert_still(self, names, t0, t1, where):
        for n in names:
            samples = [p for t, p in self.since(n, t0) if t <= t1]
            self.assertGreater(len(samples), 20, n)
            worst = max(np.linalg.norm(p - where[n]) for p in samples)
            self.assertLess(worst, STILL_M, f"{n} moved {worst:.3f} m while it was told nothing")

    def fly_figure8(self, start, names, others):
        """start() starts the figure-8 on `names`; checks their poses against the polynomial and that `others`
        stay where they hover. Returns the worst tracking error per flying drone (m)."""
        t_call = rospy.get_time()
        p0 = self.hovering_at(t_call)
        start()
        rospy.sleep(FIG8_S + 1.0)
        worst = {}
        origin = poly_at(FIG8, 0.0)
        for n in names:
            samples = [(t - t_call, p) for t, p in self.since(n, t_call - 0.1)]
            self.assertGreater(len(samples), 150, f"{n}: poses on /{n}/pose during the flight")
            best = None
            # The start offset: the command's trip and the pose log's delay (fitted once, within 0.5 s).
            for dt in np.arange(-0.1, 0.5, 0.01):
                err = max(np.linalg.norm(p - (p0[n] + poly_at(FIG8, t - dt) - origin)) for t, p in samples
                          if t - dt <= FIG8_S + 0.5)
                if best is None or err < best[0]:
                    best = (err, dt)
            worst[n] = best
            self.assertLess(best[0], TRACK_M, f"{n}: max {best[0]:.3f} m from the polynomial (offset {best[1]:.2f} s)")
            # It really flew the figure-8 (not a hover within 5 cm of it).
            xs = [p[0] for _, p in samples]
            self.assertGreater(max(xs) - min(xs), 0.4, f"{n} flew the 0.5 m wide figure-8")
        self.assert_still(others, t_call, t_call + FIG8_S + 1.0, p0)
        return worst

    # ---- the flight ----------------------------------------------------------------------------------
    def test_scripted_flight_through_crazyswarms_services(self):
        self.assertTrue(self.inbox.wait(lambda: all(n in self.health and self.health[n].link_up for n in NAMES)
                                        and all(n in self.pose for n in NAMES), 30), f"links not up: {self.health}")
        zero = rospy.Duration(0)

        # On the ground: refusals, each naming the problem; nothing moves.
        self.assertIn("unknown, not uploaded", self.call(self.drone("cf1", "start_trajectory"), StartTrajectory,
                                                         0, TRAJ_ID, 1.0, False, True, ok=False))
        self.assertIn("take off first", self.call(self.drone("cf1", "go_to"), GoTo, 0, False, Point(0, 0.3, 0.5),
                                                  0.0, rospy.Duration(1.0), ok=False))
        self.assertIn("height nan", self.call(self.drone("cf1", "takeoff"), Takeoff, 0, math.nan, zero, ok=False))
        self.assertIn("duration -1.0 s", self.call(self.node("takeoff"), Takeoff, 0, 0.5, rospy.Duration(-1.0),
                                                   ok=False))
        upload = self.drone("cf1", "upload_trajectory")
        self.assertIn("pieces: empty", self.call(upload, UploadTrajectory, TRAJ_ID, 0, [], ok=False))
        self.assertIn("holds 31 pieces", self.call(upload, UploadTrajectory, TRAJ_ID, 0,
                                                   piece_msgs(FIG8 * 3), ok=False))
        bad = piece_msgs(FIG8[:2])
        bad[1].poly_x = bad[1].poly_x[:7]
        self.assertIn("pieces[1].poly_x: 7 coefficients", self.call(upload, UploadTrajectory, TRAJ_ID, 0, bad,
                                                                     ok=False))
        bad = piece_msgs(FIG8[:2])
        bad[0].poly_z[3] = math.nan
        self.assertIn("pieces[0].poly_z: non-finite", self.call(upload, UploadTrajectory, TRAJ_ID, 0, bad, ok=False))
        self.assertIn("trajectoryId 31", self.call(upload, UploadTrajectory, 31, 0, piece_msgs(FIG8), ok=False))
        # Every drone's group mask is 0 (set at connect): group 4 selects none, and the answer says so.
        msg = self.call(self.node("takeoff"), Takeoff, 4, 0.5, zero, ok=False)
        self.assertIn("no drone; ignored by cf1, cf2, cf3", msg)
        rospy.sleep(0.5)
        self.assertTrue(all(self.where(n)[2] < 0.05 for n in NAMES), {n: self.where(n) for n in NAMES})
        self.assertTrue(all(self.health[n].flight_mode == "idle" for n in NAMES))

        # Groups: cf1 in group 1, cf2 and cf3 in group 2; the figure-8 uploaded to each.
        for n, mask in (("cf1", 1), ("cf2", 2), ("cf3", 2)):
            self.call(self.drone(n, "set_group_mask"), SetGroupMask, mask)
            msg = self.call(self.drone(n, "upload_trajectory"), UploadTrajectory, TRAJ_ID, 0, piece_msgs(FIG8))
            self.assertIn(f"12 pieces ({FIG8_S:.2f} s)", msg)

        # Node-level takeoff, height 0: the node's ~takeoff_height_m (0.5 m) in the request's 1.0 s.
        msg = self.call(self.node("takeoff"), Takeoff, 0, 0.0, rospy.Duration(1.0))
        self.assertIn("sent to cf1, cf2, cf3", msg)
        hover = {n: np.array([*HOME[n], 0.5]) for n in NAMES}
        self.settle(NAMES, hover)
        rospy.sleep(1.0)

        # Per drone: cf1 flies the figure-8; a bad start on cf2 meanwhile changes nothing.
        def start_cf1():
            self.call(self.drone("cf1", "start_trajectory"), StartTrajectory, 0, TRAJ_ID, 1.0, False, True)
            self.assertIn("timescale nan", self.call(self.drone("cf2", "start_trajectory"), StartTrajectory, 0,
                                                     TRAJ_ID, math.nan, False, True, ok=False))
            self.assertIn("unknown", self.call(self.drone("cf3", "start_trajectory"), StartTrajectory, 0, 9, 1.0,
                                               False, True, ok=False))
        w1 = self.fly_figure8(start_cf1, ["cf1"], ["cf2", "cf3"])

        # Node level, group 2: cf2 and cf3 fly it, cf1 (group 1) ignores it and stays.
        def start_group2():
            msg = self.call(self.node("start_trajectory"), StartTrajectory, 2, TRAJ_ID, 1.0, False, True)
            self.assertIn("sent to cf2, cf3; ignored by cf1", msg)
        w2 = self.fly_figure8(start_group2, ["cf2", "cf3"], ["cf1"])
        rospy.loginfo("figure-8 worst tracking (m, start offset s): %s",
                      {n: (round(e, 3), round(dt, 2)) for n, (e, dt) in {**w1, **w2}.items()})

        # go_to: absolute with a yaw (Crazyswarm's radians) on cf1; relative per drone on cf2; relative by group.
        self.call(self.drone("cf1", "go_to"), GoTo, 0, False, Point(0.3, 0.3, 0.7), math.pi / 2, rospy.Duration(1.5))
        self.call(self.drone("cf2", "go_to"), GoTo, 0, True, Point(0.0, 0.0, 0.2), 0.0, rospy.Duration(1.0))
        self.settle(["cf1", "cf2"], {"cf1": np.array([0.3, 0.3, 0.7]), "cf2": np.array([0.0, 0.0, 0.7])})
        self.assertTrue(self.inbox.wait(lambda: abs(yaw_deg(self.pose["cf1"]) - 90.0) < 5.0, 5),
                        yaw_deg(self.pose["cf1"]))
        self.assertIn("goal", self.call(self.drone("cf1", "go_to"), GoTo, 0, False, Point(math.nan, 0, 0.5), 0.0,
                                        rospy.Duration(1.0), ok=False))
        self.assertIn("duration 0.0 s", self.call(self.node("go_to"), GoTo, 0, True, Point(0, 0, 0.1), 0.0, zero,
                                                  ok=False))
        rospy.sleep(0.5)
        t0 = rospy.get_time()
        here = self.hovering_at(t0)
        msg = self.call(self.node("go_to"), GoTo, 2, True, Point(0.1, 0.0, 0.0), 0.0, rospy.Duration(1.0))
        self.assertIn("ignored by cf1", msg)
        self.settle(["cf2", "cf3"], {n: here[n] + [0.1, 0.0, 0.0] for n in ("cf2", "cf3")})
        self.assert_still(["cf1"], t0, rospy.get_time(), here)

        # Land and take off again: cf1 keeps its 90 degree yaw through both.
        self.call(self.drone("cf1", "land"), Land, 0, 0.0, rospy.Duration(1.5))
        self.assertTrue(self.inbox.wait(lambda: self.where("cf1")[2] < 0.05, 10), self.where("cf1"))
        self.assertAlmostEqual(yaw_deg(self.pose["cf1"]), 90.0, delta=5.0)
        self.call(self.drone("cf1", "takeoff"), Takeoff, 0, 0.4, rospy.Duration(1.0))
        self.settle(["cf1"], {"cf1": np.array([0.3, 0.3, 0.4])})
        self.assertAlmostEqual(yaw_deg(self.pose["cf1"]), 90.0, delta=5.0)

        # Land for all (duration 0: the node's ~land_duration_s).
        self.assertIn("sent to cf1, cf2, cf3", self.call(self.node("land"), Land, 0, 0.0, zero))
        self.assertTrue(self.inbox.wait(lambda: all(self.where(n)[2] < 0.05 for n in NAMES), 10),
                        {n: self.where(n) for n in NAMES})
        self.assertTrue(self.inbox.wait(lambda: not any(self.health[n].flying for n in NAMES), 5))


if __name__ == "__main__":
    rospy.init_node("test_crazyswarm_services", anonymous=True)
    rostest.rosrun("dandelion", "crazyswarm_services", CrazyswarmServicesTest)
