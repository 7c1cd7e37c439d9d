#!/usr/bin/env python3
"""rostest: Unity (a websocket client speaking rosbridge v2) starts a session with proximity true and then
disconnects without ever saying false. Proximity is sent on change only, so the swarm node watches its
source: once the bridge drops the client's publisher, proximity counts as false and the session ends after
the grace period, while the hand (Vicon, here this test) is still tracked. A second client that advertises
proximity and leaves while another source remains does not end anything."""
import json
import threading
import unittest

import rospy
import rostest
from geometry_msgs.msg import TransformStamped

from swarm_watch import SwarmWatch

HAND_M = (-0.5, 0.0, 0.7)


def vicon_hand(stop):
    """The hand as vicon_bridge publishes it, at rest at the object, 100 Hz."""
    pub = rospy.Publisher("/vicon/hand/hand", TransformStamped, queue_size=10)
    rate = rospy.Rate(100)
    while not stop.is_set() and not rospy.is_shutdown():
        m = TransformStamped()
        m.header.stamp, m.header.frame_id, m.child_frame_id = rospy.Time.now(), "world", "hand"
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = HAND_M
        m.transform.rotation.w = 1.0
        pub.publish(m)
        rate.sleep()


def unity(port):
    from websockets.sync.client import connect
    ws = connect(f"ws://127.0.0.1:{port}", open_timeout=10)
    ws.send(json.dumps({"op": "advertise", "topic": "/dandelion/proximity", "type": "std_msgs/Bool"}))
    return ws


class UnityGoneTest(unittest.TestCase):
    def test_session_ends_when_the_proximity_source_goes(self):
        stop = threading.Event()
        threading.Thread(target=vicon_hand, args=(stop,), daemon=True).start()
        try:
            w = SwarmWatch(3)
            w.wait(lambda: rospy.has_param("/unity_bridge/bound_port"), 60, "the bridge to listen")
            port = rospy.get_param("/unity_bridge/bound_port")
            ws = unity(port)
            rospy.sleep(1.5)  # the swarm node connects to the bridge's new publisher
            ws.send(json.dumps({"op": "publish", "topic": "/dandelion/proximity", "msg": {"data": True}}))
            w.wait_state("FOLLOW", 90)
            # A second source comes and goes: Unity's own publisher is still there, nothing happens.
            other = unity(port)
            rospy.sleep(1.0)
            other.close()
            rospy.sleep(3.0)  # longer than the 2 s grace period
            self.assertEqual(w.state.state, "FOLLOW", w.sequence)
            self.assertFalse(w.logged("swarm", "went away"))
            # Unity goes without a word.
            ws.close()
            w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 40)
            self.assertTrue(w.logged("swarm", "last publisher of /dandelion/proximity went away"))
            self.assertTrue(w.state.hand_valid, "the hand was tracked all along: the session ended for Unity")
            w.wait(w.all_landed, 20, "every drone landed with motors off")
        finally:
            stop.set()


if __name__ == "__main__":
    rospy.init_node("test_safety_unity_gone")
    rostest.rosrun("dandelion", "safety_unity_gone", UnityGoneTest)
