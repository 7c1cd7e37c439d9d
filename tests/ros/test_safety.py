#!/usr/bin/env python3
"""rostest (tests/ros/safety.test): the safety paths of the whole simulated system, four sessions one after
another on one launch. The test is Vicon (the hand at rest at the object on /vicon/hand/hand, 100 Hz) and
Unity (proximity through the bridge, a raw websocket client speaking rosbridge v2 as ROS# does).

Session 1, while the swarm follows:
  a. NaN and broken-quaternion poses on the hand's and a drone's mocap topics and malformed contacts: refused
     with warnings naming the topic, FOLLOW throughout, every setpoint finite;
  b. set_topology at run time: ring is taken, an unknown name is refused;
  c. a burst of malformed Unity messages through the bridge (broken JSON, unknown ops, wrong field types,
     a type clash, then 200 contacts that convert but make no sense): error status frames, warnings, FOLLOW;
  d. a second client advertises proximity and leaves while Unity stays: nothing ends (longer than the grace);
  e. Unity disconnects without ever saying false: the session ends (FOLLOW -> LAND -> IDLE) although the
     hand is still tracked.
Session 2: a well-formed client after the burst (roslibpy) starts a session and ends it with /dandelion/land;
  once the high-level commander lands cf2, the hand moves in under it: the swarm's land watch takes cf2 back
  through the crazyflie node (a stream stamped after the land), moves it clear and lands it alone, and no
  drone comes within the hand separation bound.
Session 3: the hand's mocap disappears mid-follow: FOLLOW -> HOLD (hover in place) -> LAND -> IDLE.
Session 4: cf1's battery goes critical (sim fault): the crazyflie node leaves its land to the swarm, which
lands it alone, the others go on; then cf3's link goes
silent (sim fault "hang": cflib never notices over UDP, the driver's watchdog does): the swarm lands.
The test methods run in name order; each session starts from IDLE with every drone landed."""
import json
import math
import threading
import unittest

import numpy as np
import rospy
import rostest
from geometry_msgs.msg import TransformStamped, Vector3
from std_msgs.msg import String

from dandelion.msg import Contact, DroneCommand
from dandelion.ros import contract
from dandelion.ros.waits import wait_for_connections, wait_for_param, wait_for_publisher_links
from swarm_watch import SwarmWatch, min_valid

HAND_M = (-0.5, 0.0, 0.7)
BRIDGE = "/unity_bridge"
FOLLOW_S = 90                       # launch and takeoff to FOLLOW on a loaded host


def burst_frames():
    """What a broken Unity sends: frames the bridge must refuse, then contacts that convert but make no
    sense (the swarm node's and the haptics node's validation must refuse them)."""
    adv = [{"op": "advertise", "topic": contract.CONTACT, "type": "dandelion/Contact"},
           {"op": "advertise", "topic": contract.PROXIMITY, "type": "std_msgs/Bool"}]
    bad = ["this is not json", "{\"op\": ", "[]", "{}", json.dumps({"op": "warp_drive"}),
           json.dumps({"op": "publish", "topic": contract.PROXIMITY, "msg": {"data": "yes"}}),
           json.dumps({"op": "publish", "topic": contract.PROXIMITY, "msg": {"dta": True}}),
           json.dumps({"op": "publish", "topic": contract.CONTACT, "msg": {"event": "begin", "surface": 5}}),
           json.dumps({"op": "publish", "topic": contract.CONTACT, "msg": {"event": 300}}),
           json.dumps({"op": "advertise", "topic": contract.CONTACT, "type": "std_msgs/String"}),
           json.dumps({"op": "publish", "topic": contract.CONTACT, "msg": "contact!"})]
    nonsense = [{"event": 7, "surface": "soft"}, {"event": 0, "surface": ""},
                {"event": 0, "surface": "soft", "direction": "diagonal"},
                {"event": 0, "surface": "soft", "hand_velocity": {"x": None, "y": 0.0, "z": 0.0}}]
    flood = [json.dumps({"op": "publish", "topic": contract.CONTACT, "msg": nonsense[k % 4]}) for k in range(200)]
    return [json.dumps(a) for a in adv], bad + flood


class Unity:
    """Unity's ContactPublisher as a raw websocket client: advertises /dandelion/proximity and publishes it."""

    def __init__(self, port):
        from websockets.sync.client import connect
        self.ws = connect(f"ws://127.0.0.1:{port}", open_timeout=10)
        self.ws.send(json.dumps({"op": "advertise", "topic": contract.PROXIMITY, "type": "std_msgs/Bool"}))
        # The bridge's publisher must reach the swarm node before a publish counts.
        if not wait_for_publisher_links(BRIDGE, [contract.PROXIMITY], 30):
            raise AssertionError("the bridge's /dandelion/proximity publisher never reached its subscribers")

    def proximity(self, on):
        self.ws.send(json.dumps({"op": "publish", "topic": contract.PROXIMITY, "msg": {"data": bool(on)}}))

    def close(self):
        self.ws.close()


class Hand:
    """The hand as vicon_bridge publishes it, 100 Hz: at rest at the object, or moving in a straight line at
    move_to's speed (well below the swarm's mocap.hand_max_speed_m_s: a hand, not a marker swap); clearing
    `visible` is a mocap dropout."""

    def __init__(self):
        self.pub = rospy.Publisher(contract.vicon_topic(contract.HAND_SUBJECT), TransformStamped, queue_size=10)
        self.visible = threading.Event()
        self.visible.set()
        self.position = np.array(HAND_M, float)
        self._target, self._speed_m_s = self.position.copy(), 1.0
        threading.Thread(target=self._run, daemon=True).start()

    def move_to(self, target, speed_m_s=1.0):
        self._target, self._speed_m_s = np.array(target, float), float(speed_m_s)

    def at_target(self):
        return np.allclose(self.position, self._target)

    def _run(self):
        rate = rospy.Rate(100)
        while not rospy.is_shutdown():
            step = self._target - self.position
            dist = float(np.linalg.norm(step))
            self.position = self._target.copy() if dist <= self._speed_m_s * 0.01 else \
                self.position + step * (self._speed_m_s * 0.01 / dist)
            if self.visible.is_set():
                m = TransformStamped()
                m.header.stamp, m.header.frame_id, m.child_frame_id = rospy.Time.now(), "world", "hand"
                m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = self.position
                m.transform.rotation.w = 1.0
                try:
                    self.pub.publish(m)
                except rospy.ROSException:          # the node is shutting down
                    return
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                return


class SafetyTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.w = SwarmWatch(3)
        cls.hand = Hand()
        cls.cmds = []
        cls.lock = threading.Lock()
        cls.cmd_subs = [rospy.Subscriber(f"/cf{i}/cmd_full_state", DroneCommand, cls.on_cmd, queue_size=100)
                        for i in (1, 2, 3)]
        cls.fault = rospy.Publisher(contract.SIM_FAULT, String, queue_size=10)
        cls.cf2_pub = rospy.Publisher(contract.vicon_topic("cf2"), TransformStamped, queue_size=10)
        cls.contact_pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=50)
        cls.port = wait_for_param("/unity_bridge/bound_port", 60)
        cls.unity = None

    @classmethod
    def on_cmd(cls, m):
        with cls.lock:
            cls.cmds.append(m)

    def follow_for(self, seconds):
        t0 = rospy.get_time()
        while rospy.get_time() - t0 < seconds:
            self.assertEqual(self.w.state.state, "FOLLOW", f"left FOLLOW: {self.w.state.last_event}")
            rospy.sleep(0.05)

    def start_session(self, proximity):
        """From IDLE with every drone landed: proximity false then true (a rising edge) -> FOLLOW. Returns the
        index in the watch's sequence and states where this session starts."""
        w = self.w
        w.wait(lambda: w.state is not None and w.state.state == "IDLE" and w.all_landed(), FOLLOW_S,
               "IDLE with every drone landed")
        mark = len(w.sequence) - 1, len(w.states)
        proximity(False)
        proximity(True)
        w.wait_state("FOLLOW", FOLLOW_S)
        self.assertEqual(w.sequence[mark[0]:], ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW"])
        return mark

    def session_states(self, mark, names):
        with self.w.lock:
            return [m for _, m in self.w.states[mark[1]:] if m.state in names]

    # Session 1 -----------------------------------------------------------------------------------------
    def test_1a_nan_poses_and_malformed_contacts(self):
        w = self.w
        type(self).unity = Unity(self.port)
        self.start_session(self.unity.proximity)
        self.assertTrue(wait_for_connections([self.cf2_pub, self.contact_pub], 30))
        nan = float("nan")
        with self.lock:
            self.cmds.clear()
        for k in range(30):
            for pub, child in ((self.hand.pub, "hand"), (self.cf2_pub, "cf2")):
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
        call = rospy.ServiceProxy(contract.SET_TOPOLOGY, SetTopology)
        r = call("ring")
        self.assertTrue(r.success, r.message)
        w.wait(lambda: w.state.topology == "ring", 5, "topology ring in the state")
        r = call("pentagram")
        self.assertFalse(r.success)
        self.assertIn("pentagram", r.message)
        self.follow_for(1.0)
        self.assertEqual(w.state.topology, "ring")
        self.assertTrue(call("star").success)

    def test_1c_malformed_burst_through_the_bridge(self):
        from websockets.sync.client import connect
        w = self.w
        w.wait_state("FOLLOW", 30)
        replies = []
        advertise, burst = burst_frames()
        with connect(f"ws://127.0.0.1:{self.port}", open_timeout=10) as ws:
            # Advertise first, as ROS# does at start-up: what is published before the bridge's publishers
            # reach their subscribers reaches nobody.
            for f in advertise:
                ws.send(f)
            self.assertTrue(wait_for_publisher_links(BRIDGE, [contract.CONTACT, contract.PROXIMITY], 30))
            for f in burst:
                ws.send(f)
            t0 = rospy.get_time()
            while rospy.get_time() - t0 < 3.0:
                self.assertEqual(w.state.state, "FOLLOW", w.state.last_event)
                try:
                    replies.append(ws.recv(timeout=0.05))
                except TimeoutError:
                    pass
        statuses = [json.loads(r) for r in replies if r.startswith("{")]
        self.assertTrue(any(s.get("op") == "status" and s.get("level") == "error" for s in statuses), replies[:5])
        self.assertTrue(w.logged("swarm", "ignored malformed contact"))
        self.assertEqual(w.state.state, "FOLLOW")

    def test_1d_a_second_proximity_source_leaves_while_unity_stays(self):
        w = self.w
        w.wait_state("FOLLOW", 30)
        other = Unity(self.port)
        other.close()
        self.follow_for(rospy.get_param("/swarm/machine/grace_s") + 1.0)      # past the grace period
        self.assertFalse(w.logged("swarm", "went away"))

    def test_1e_unity_gone_ends_the_session(self):
        w = self.w
        w.wait_state("FOLLOW", 30)
        self.unity.close()                      # without a word
        w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 40)
        self.assertTrue(w.logged("swarm", "last publisher of /dandelion/proximity went away"))
        self.assertTrue(w.state.hand_valid, "the hand was tracked all along: the session ended for Unity")
        w.wait(w.all_landed, 20, "every drone landed with motors off")

    # Session 2 -----------------------------------------------------------------------------------------
    def test_2_a_well_formed_client_after_the_burst(self):
        import roslibpy
        w = self.w
        ros = roslibpy.Ros(host="127.0.0.1", port=self.port)
        ros.run(timeout=10)
        try:
            topic = roslibpy.Topic(ros, contract.PROXIMITY, "std_msgs/Bool")
            topic.advertise()
            self.assertTrue(wait_for_publisher_links(BRIDGE, [contract.PROXIMITY], 30))
            mark = self.start_session(lambda on: topic.publish(roslibpy.Message({"data": on})))
            n_back = len(w.logged("crazyflie", "land_taken_back"))
            res = roslibpy.Service(ros, contract.LAND, "std_srvs/Trigger").call(roslibpy.ServiceRequest(),
                                                                               timeout=10)
            self.assertTrue(res["success"], res)
            # The land watch through the ROS stack: once the high-level commander lands cf2 (after the
            # clearing), the hand moves in under it, 0.2 m above the floor.
            w.wait(lambda: w.health["cf2"].flight_mode == "landing", 20, "cf2 landing")
            p = w.state.drones[1].position
            self.hand.move_to((p.x, p.y, 0.2), speed_m_s=1.5)
            try:
                w.wait(lambda: w.logged("swarm", "taking cf2 back from its land"), 10, "the swarm taking cf2 back")
                w.wait(lambda: len(w.logged("crazyflie", "cf2: land_taken_back")) > 0, 10,
                       "the crazyflie node taking cf2 back")
                w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 40)
                w.wait(w.all_landed, 20, "every drone landed with motors off")
                self.assertTrue(w.logged("swarm", "via /cf2/land"), "cf2 was not landed alone after its clearing")
                self.assertGreater(len(w.logged("crazyflie", "land_taken_back")), n_back)
                landed = self.session_states(mark, ("LAND", "IDLE"))
                closest = min_valid(m.min_hand_separation_m for m in landed)
                q = w.state.drones[1].position
                hand = self.hand.position
                aside = math.hypot(q.x - hand[0], q.y - hand[1])
                rospy.loginfo(f"land watch: closest drone to the hand while landing {closest:.3f} m; cf2 landed "
                              f"{aside:.3f} m from the hand's column")
                self.assertGreater(closest, rospy.get_param("/swarm/safety/min_hand_separation_m") - 0.05)
                self.assertGreater(aside, rospy.get_param("/swarm/land/clear_radius_m") - 0.05, (q, hand))
            finally:
                self.hand.move_to(HAND_M, speed_m_s=1.0)          # back at the object for the next sessions
                w.wait(self.hand.at_target, 10, "the hand back at the object")
        finally:
            ros.close()

    # Session 3 -----------------------------------------------------------------------------------------
    def test_3_hand_mocap_lost_mid_follow(self):
        w = self.w
        type(self).unity = Unity(self.port)
        mark = self.start_session(self.unity.proximity)
        rospy.sleep(1.0)
        self.hand.visible.clear()
        try:
            w.wait_sequence_ends(["HOLD", "LAND", "IDLE"], 40)
        finally:
            self.hand.visible.set()
        w.wait(w.all_landed, 20, "every drone landed with motors off")
        self.assertEqual(w.sequence[mark[0]:], ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "HOLD", "LAND", "IDLE"])
        hold = self.session_states(mark, ("HOLD",))
        self.assertIn(rospy.get_param("/swarm/hand_subject"), hold[0].last_event)
        self.assertFalse(any(m.hand_valid for m in hold[5:]))
        held_s = hold[-1].header.stamp.to_sec() - hold[0].header.stamp.to_sec()
        timeout = rospy.get_param("/swarm/machine/hold_timeout_s")
        rospy.loginfo(f"hand lost: held {held_s:.2f} s (hold_timeout_s {timeout})")
        self.assertLess(held_s, timeout + 1.0)
        # Hover in place: the drones stay within a few cm of where they were when the hand went stale.
        p = np.array([[[d.position.x, d.position.y, d.position.z] for d in m.drones] for m in hold])
        drift = np.linalg.norm(p - p[0], axis=2).max()
        rospy.loginfo(f"hand lost: max drift while holding {drift:.3f} m")
        self.assertLess(drift, 0.1)
        flying = self.session_states(mark, ("APPROACH", "FOLLOW", "HOLD", "LAND"))
        self.assertGreater(min_valid(m.min_drone_separation_m for m in flying),
                           rospy.get_param("/swarm/safety/min_drone_separation_m"))
        self.assertTrue(w.logged("swarm", "FOLLOW -> HOLD"))
        self.assertTrue(w.logged("swarm", "HOLD -> LAND"))

    # Session 4 -----------------------------------------------------------------------------------------
    def test_4a_battery_critical_lands_that_drone(self):
        w = self.w
        type(self).mark4 = self.start_session(self.unity.proximity)
        self.assertTrue(wait_for_connections([self.fault], 30))
        self.fault.publish(String("cf1 battery 0.0"))
        w.wait(lambda: "cf1" in w.health and w.health["cf1"].battery_state == 2, 20, "cf1 battery critical")
        w.wait(lambda: w.state.drones[0].position.z < 0.05 and not w.health["cf1"].flying, 20, "cf1 landed")
        # It moves out of the hand's column first, then its own land goes out (here the battery model may cut
        # its motors before that: SoC 0 shuts down within a second).
        w.wait(lambda: w.logged("swarm", "land_drone"), 10, "cf1's own land requested")
        self.follow_for(1.0)       # the other two go on following
        # The crazyflie node left that land to the swarm (cf1 was streamed): no land of its own (straight down,
        # refusing the move clear of the hand).
        self.assertFalse(w.logged("crazyflie", "auto_land: battery critical"))
        self.assertGreater(w.state.drones[1].position.z, 0.5)
        self.assertGreater(w.state.drones[2].position.z, 0.5)

    def test_4b_link_lost_lands_the_swarm(self):
        w = self.w
        w.wait_state("FOLLOW", 30)
        self.fault.publish(String("cf3 hang"))
        w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 40)
        self.assertIn("link_lost", self.session_states(self.mark4, ("LAND",))[0].last_event)
        # cf2 landed by the land command; cf3 (no link) stops its motors by the firmware's setpoint watchdog.
        w.wait(lambda: all(d.position.z < 0.05 for d in w.state.drones), 20, "every drone on the ground")
        w.wait(lambda: not w.health["cf2"].flying and not w.health["cf1"].flying, 10,
               "cf1 and cf2 report motors off")
        self.assertIn(w.health["cf3"].link_state, ("dead", "lost"))
        self.assertEqual(w.state.state, "IDLE")


if __name__ == "__main__":
    rospy.init_node("test_safety")
    rostest.rosrun("dandelion", "safety", SafetyTest)
