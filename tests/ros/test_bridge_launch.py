#!/usr/bin/env python3
"""rostest: launch/bridge.launch brings up unity_bridge with its ~params (port, topics_glob); a roslibpy
client publishes through it to this rospy node, which answers on another topic; the client reads a
parameter and /client_count, and /rosapi/topics lists only what topics_glob allows. The launch file's
tcp_endpoint_port brings up the ROS-TCP-Connector endpoint (a second bridge.launch, started here on a port
the OS gave out a moment ago: 0 would turn the endpoint off): a frame client publishes through it too."""
import io
import json
import os
import queue
import socket
import struct
import subprocess
import time
import unittest

import roslibpy
import rospy
import rostest
from std_msgs.msg import String

from dandelion.ros.waits import wait_for_param
from dandelion.testing.processes import free_port, stop_process_group


class BridgeLaunchTest(unittest.TestCase):
    def setUp(self):
        deadline = time.monotonic() + 30
        while not rospy.has_param("/unity_bridge/bound_port"):  # set once the bridge listens
            self.assertLess(time.monotonic(), deadline, "unity_bridge never reported its port")
            time.sleep(0.1)
        self.ros = None

    def connect_roslibpy(self):
        deadline = time.monotonic() + 30
        self.ros = roslibpy.Ros("127.0.0.1", rospy.get_param("/unity_bridge/bound_port"))
        while True:  # the bridge node may still be starting
            try:
                self.ros.run(timeout=2)
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    def tearDown(self):
        if self.ros is not None:
            self.ros.close()

    def test_round_trip(self):
        self.connect_roslibpy()
        out = rospy.Publisher("/bridge_rostest/out", String, queue_size=10)
        rospy.Subscriber("/bridge_rostest/in", String, lambda m: out.publish(String("ros saw " + m.data)))
        got = queue.Queue()
        roslibpy.Topic(self.ros, "/bridge_rostest/out", "std_msgs/String").subscribe(got.put)
        pub = roslibpy.Topic(self.ros, "/bridge_rostest/in", "std_msgs/String")
        pub.advertise()
        reply = None
        for _ in range(100):
            pub.publish(roslibpy.Message({"data": "hello"}))
            try:
                reply = got.get(timeout=0.2)
                break
            except queue.Empty:
                pass
        self.assertEqual(reply, {"data": "ros saw hello"})
        self.assertEqual(roslibpy.Param(self.ros, "/bridge_rostest/gain").get(timeout=10), 2.5)
        counts = queue.Queue()
        roslibpy.Topic(self.ros, "/client_count", "std_msgs/Int32").subscribe(counts.put)
        self.assertGreaterEqual(counts.get(timeout=10)["data"], 1)
        topics = self.ros.get_topics()
        self.assertIn("/bridge_rostest/out", topics)
        self.assertTrue(all(t.startswith(("/bridge_rostest/", "/client_count", "/rosout")) for t in topics), topics)

    def test_tcp_endpoint(self):
        launch = subprocess.Popen(["roslaunch", "dandelion", "bridge.launch", "port:=0", "node_name:=unity_bridge_tcp",
                                   f"tcp_endpoint_port:={free_port()}"], env=os.environ.copy(),
                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, start_new_session=True)
        try:
            self.tcp_round_trip(wait_for_param("/unity_bridge_tcp/tcp_endpoint_bound_port", 60))
        finally:
            stop_process_group(launch)

    def tcp_round_trip(self, port):
        got = queue.Queue()
        rospy.Subscriber("/bridge_rostest/tcp", String, got.put)
        sock = socket.create_connection(("127.0.0.1", port), timeout=10)

        def send(dest, payload):
            sock.sendall(struct.pack("<I", len(dest)) + dest.encode() + struct.pack("<I", len(payload)) + payload)
        buf = b""
        while len(buf) < 4 or len(buf) < 8 + struct.unpack_from("<I", buf)[0]:
            buf += sock.recv(4096)
        n = struct.unpack_from("<I", buf)[0]
        self.assertEqual(buf[4:4 + n], b"__handshake")
        send("__publish", json.dumps({"topic": "/bridge_rostest/tcp", "message_name": "std_msgs/String",
                                      "queue_size": 10, "latch": False}).encode())
        data = io.BytesIO()
        String("from tcp").serialize(data)
        msg = None
        for _ in range(100):
            send("/bridge_rostest/tcp", data.getvalue())
            try:
                msg = got.get(timeout=0.2)
                break
            except queue.Empty:
                pass
        sock.close()
        self.assertEqual(msg.data if msg else None, "from tcp")


if __name__ == "__main__":
    rospy.init_node("test_bridge_launch")
    rostest.rosrun("dandelion", "bridge_launch_round_trip", BridgeLaunchTest)
