#!/usr/bin/env python3
"""rostest for dandelion.ros.waits: a Subscriber is connected only once the publisher has answered the
TCPROS handshake. rospy counts the link as soon as it hands the connect to a thread, so a publisher that
accepts the socket and never answers shows get_num_connections() == 1 while nothing can reach the subscriber;
is_connected must say False there, and True for a real publisher."""
import socket
import threading
import unittest
from xmlrpc.server import SimpleXMLRPCServer

import rosgraph
import rospy
import rostest
from std_msgs.msg import String

from dandelion.ros.waits import is_connected, wait_for_connections

SILENT_TOPIC = "/test/waits_silent"
LIVE_TOPIC = "/test/waits_live"


class SilentPublisher:
    """A node the master lists as publishing SILENT_TOPIC: its XML-RPC server hands out a TCPROS port whose
    socket is accepted and then never spoken to."""

    def __init__(self):
        self.tcp = socket.socket()
        self.tcp.bind(("127.0.0.1", 0))
        self.tcp.listen(4)
        self.accepted = []
        threading.Thread(target=self._accept, daemon=True).start()
        self.rpc = SimpleXMLRPCServer(("127.0.0.1", 0), logRequests=False, allow_none=True)
        port = self.tcp.getsockname()[1]
        self.rpc.register_function(lambda caller, topic, protocols: [1, "", ["TCPROS", "127.0.0.1", port]],
                                   "requestTopic")
        self.rpc.register_function(lambda caller: [1, "", 0], "getPid")
        threading.Thread(target=self.rpc.serve_forever, daemon=True).start()
        self.uri = "http://127.0.0.1:%d/" % self.rpc.server_address[1]
        self.master = rosgraph.Master("/silent_publisher")
        self.master.registerPublisher(SILENT_TOPIC, "std_msgs/String", self.uri)

    def _accept(self):
        while True:
            try:
                conn, _ = self.tcp.accept()
            except OSError:
                return
            self.accepted.append(conn)

    def close(self):
        self.master.unregisterPublisher(SILENT_TOPIC, self.uri)
        self.rpc.shutdown()
        self.tcp.close()


class WaitsTest(unittest.TestCase):
    def test_1_a_publisher_that_never_answers_the_handshake_is_not_a_connection(self):
        silent = SilentPublisher()
        try:
            sub = rospy.Subscriber(SILENT_TOPIC, String, lambda m: None)
            deadline = rospy.Time.now() + rospy.Duration(20)
            while not silent.accepted and rospy.Time.now() < deadline:
                rospy.sleep(0.05)
            self.assertTrue(silent.accepted, "the subscriber never opened the silent publisher's socket")
            self.assertEqual(sub.get_num_connections(), 1, "rospy counts the half-open link (this test's premise)")
            self.assertFalse(is_connected(sub))
            self.assertFalse(wait_for_connections([sub], 0.5))
            sub.unregister()
        finally:
            silent.close()

    def test_2_a_real_publisher_connects_both_ends(self):
        pub = rospy.Publisher(LIVE_TOPIC, String, queue_size=1)
        got = threading.Event()
        sub = rospy.Subscriber(LIVE_TOPIC, String, lambda m: got.set())
        self.assertTrue(wait_for_connections([pub, sub], 20))
        self.assertTrue(is_connected(sub) and is_connected(pub))
        pub.publish(String("hello"))
        self.assertTrue(got.wait(10), "connected, yet the message did not arrive")


if __name__ == "__main__":
    rospy.init_node("test_waits")
    rostest.rosrun("dandelion", "waits", WaitsTest)
