#!/usr/bin/env python3
"""rostest: what a client publishes right after it advertises reaches rospy subscribers. Two bridges from
bridge.launch: one whose replay window is long (so that no step depends on how fast a subscriber
connects on a loaded machine) and one whose window is short (what comes after it is not replayed).

- a subscriber that exists before the advertise gets all 10 of a burst sent at once (text frames, raw
  websocket client), and the same as ROS# sends it (binary frames) and through an implicit advertise
  (publish with type);
- a subscriber that comes after the burst, within the window, gets all 10 in order;
- a subscriber that connects while a stream is flowing (the bridge's own, for a second client) gets every
  message once, in order, and so does the one that was there first;
- a latched topic: a late subscriber gets every message once (the latch is not doubled);
- after the window nothing old is replayed: a late subscriber gets only new messages, in order.
"""
import json
import threading
import time
import unittest

import rospy
import rostest
from std_msgs.msg import String
from websockets.sync.client import connect

WAIT_S = 20.0  # the most any step waits for messages to arrive (an upper bound, never a threshold)


def bridge_port(node):
    deadline = time.monotonic() + 30
    while not rospy.has_param(f"/{node}/bound_port"):
        if time.monotonic() > deadline:
            raise AssertionError(f"{node} never reported its port")
        time.sleep(0.1)
    return rospy.get_param(f"/{node}/bound_port")


class Collector:
    """A rospy subscriber that keeps every message's text."""

    def __init__(self, topic):
        self.got = []
        self._cv = threading.Condition()
        self.sub = rospy.Subscriber(topic, String, self._on, queue_size=1000)

    def _on(self, m):
        with self._cv:
            self.got.append(m.data)
            self._cv.notify_all()

    def wait_for(self, n, timeout_s=WAIT_S):
        """Every message once ``n`` have come (or the wait ended); then a moment more, to catch extras."""
        with self._cv:
            self._cv.wait_for(lambda: len(self.got) >= n, timeout_s)
        time.sleep(0.3)
        with self._cv:
            return list(self.got)

    def wait_connected(self):
        deadline = time.monotonic() + WAIT_S
        while self.sub.get_num_connections() < 1:
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.sub.resolved_name}: no publisher connected")
            time.sleep(0.01)


def advertise(topic, **extra):
    return json.dumps({"op": "advertise", "topic": topic, "type": "std_msgs/String", "id": "adv:" + topic,
                       **extra})


def publish(topic, text, **extra):
    return json.dumps({"op": "publish", "topic": topic, "msg": {"data": text}, **extra})


def handled(ws):
    """Returns once the bridge has handled every frame this client sent before (one client's frames are
    handled in order; a rosapi call answers after them)."""
    ws.send(json.dumps({"op": "call_service", "service": "/rosapi/get_time", "id": "sync"}))
    while True:
        f = json.loads(ws.recv(timeout=WAIT_S))
        if f.get("op") == "service_response" and f.get("id") == "sync":
            return


class FirstMessagesTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.url = f"ws://127.0.0.1:{bridge_port('unity_bridge')}"
        cls.url_short = f"ws://127.0.0.1:{bridge_port('unity_bridge_short')}"

    def burst(self, topic, n=10):
        return [f"{topic} {i}" for i in range(n)]

    def check_burst_reaches_the_earlier_subscriber(self, topic, first=(), binary=False, **publish_extra):
        """A rospy subscriber first; then ``first`` and a burst of 10 publishes, sent at once."""
        c = Collector(topic)
        want = self.burst(topic)
        with connect(self.url, open_timeout=10) as ws:
            for f in [*first, *(publish(topic, text, **publish_extra) for text in want)]:
                ws.send(f.encode("ascii") if binary else f)
            self.assertEqual(c.wait_for(len(want)), want)

    def test_subscriber_before_the_advertise_gets_the_whole_burst(self):
        self.check_burst_reaches_the_earlier_subscriber("/first/before", [advertise("/first/before")])

    def test_implicit_advertise_gets_the_whole_burst(self):
        self.check_burst_reaches_the_earlier_subscriber("/first/implicit", type="std_msgs/String")

    def test_rossharp_burst_reaches_a_subscriber_that_was_there_first(self):
        # As ROS# sends it: ASCII JSON in binary frames, "id": null, ROS 2's type form.
        topic = "/first/rossharp"
        adv = json.dumps({"op": "advertise", "id": None, "topic": topic, "type": "std_msgs/msg/String"})
        self.check_burst_reaches_the_earlier_subscriber(topic, [adv], binary=True, id=None)

    def test_subscriber_that_comes_during_the_window_gets_the_whole_burst(self):
        topic = "/first/during"
        want = self.burst(topic)
        with connect(self.url, open_timeout=10) as ws:
            ws.send(advertise(topic))
            for text in want:
                ws.send(publish(topic, text))
            handled(ws)  # all 10 are published (to nobody) before the subscriber exists
            c = Collector(topic)
            self.assertEqual(c.wait_for(len(want)), want)
            # and what comes next is delivered as usual, after the replay
            ws.send(publish(topic, "next"))
            self.assertEqual(c.wait_for(len(want) + 1), want + ["next"])

    def test_subscriber_joining_a_flowing_stream_gets_each_message_once_in_order(self):
        # The late subscriber is the bridge's own rospy subscriber, for a second client (a second node:
        # rospy shares one connection among a node's subscribers of a topic, so a second one here would
        # only see what this node's connection gets).
        topic = "/first/stream"
        early = Collector(topic)
        sent, late = [], []
        with connect(self.url, open_timeout=10) as ws, connect(self.url, open_timeout=10) as other:
            ws.send(advertise(topic, queue_size=1000))

            def send(n):
                for _ in range(n):
                    sent.append(f"{topic} {len(sent)}")
                    ws.send(publish(topic, sent[-1]))

            def take(timeout_s):
                try:
                    late.append(json.loads(other.recv(timeout=timeout_s))["msg"]["data"])
                    return True
                except TimeoutError:
                    return False
            send(100)
            handled(ws)
            other.send(json.dumps({"op": "subscribe", "topic": topic, "type": "std_msgs/String",
                                   "queue_length": 2000}))
            # The stream goes on while the bridge subscribes and connects (at most 900 more, so that all of
            # them fit the replay's 1000), and 100 more once the second client gets messages.
            while len(sent) < 1000 and not take(0):
                send(1)
                time.sleep(0.0005)
            send(100)
            while len(late) < len(sent) and take(WAIT_S):
                pass
            take(0.3)  # nothing more (a duplicate) follows
            self.assertEqual(early.wait_for(len(sent)), sent)
            self.assertEqual(late, sent)

    def test_latched_topic_late_subscriber_gets_each_message_once(self):
        topic = "/first/latched"
        want = self.burst(topic, 5)
        with connect(self.url, open_timeout=10) as ws:
            ws.send(advertise(topic, latch=True))
            for text in want:
                ws.send(publish(topic, text))
            handled(ws)
            c = Collector(topic)
            self.assertEqual(c.wait_for(len(want)), want)

    def test_after_the_window_nothing_old_is_replayed(self):
        topic = "/first/after"
        with connect(self.url_short, open_timeout=10) as ws:
            ws.send(advertise(topic))
            for text in self.burst(topic, 3):
                ws.send(publish(topic, text))
            handled(ws)
            time.sleep(1.5)  # the short bridge's window (0.3 s) is over: the wait only has to be longer
            c = Collector(topic)
            c.wait_connected()
            # The subscriber's side may count its connection before the bridge's side has added it, so
            # publish until one arrives: what arrives is new, in order, and none of the burst.
            lates = []
            while not c.got and len(lates) < 2000:
                lates.append(f"late {len(lates)}")
                ws.send(publish(topic, lates[-1]))
                time.sleep(0.01)
            got = c.wait_for(1)
            self.assertTrue(got, "no message reached the late subscriber")
            self.assertIn(got[0], lates)
            start = lates.index(got[0])
            self.assertEqual(got, lates[start:start + len(got)])

if __name__ == "__main__":
    rospy.init_node("test_bridge_first_messages")
    rostest.rosrun("dandelion", "bridge_first_messages", FirstMessagesTest)
