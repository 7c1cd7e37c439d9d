#!/usr/bin/env python3
"""rostest: the mocap node on libmotioncapture's mock backend publishes every body on its vicon_bridge topic
with the configured pose, frame ids and frame-time stamps, once per frame; the NaN body never; ~rate caps
the rate; a body that vanishes stops being published and comes back; a dropped connection (injected), a killed
worker process and a hung one (real) each end in a reconnect, and ~stats reports it."""
import statistics
import unittest
import xmlrpc.client

import psutil
import rosgraph
import rosnode
import rospy
import rostest
from geometry_msgs.msg import TransformStamped
from std_msgs.msg import String

from dandelion.ros import contract
from dandelion.ros.waits import Inbox, wait_for_connections, wait_for_param

WANT = {   # name: (position, quaternion x, y, z, w) as configured in mocap.test
    "hand": ((0.2, -0.1, 1.1), (0.0, 0.0, 0.0, 1.0)),
    "cf1": ((0.1, 0.3, 1.3), (0.0, 0.0, 0.7071068, 0.7071068)),
    "cf2": ((-0.4, 0.5, 0.25), (0.0, 0.0, 0.0, 1.0)),
    "cf7": ((1.0, 2.0, 0.5), (0.0, 0.0, 0.0, 1.0)),
    "cf8": ((-1.0, -2.0, 0.75), (0.0, 0.0, 0.0, 1.0)),
}
WAIT_S = 30.0


class MocapNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.inbox = Inbox()
        cls.msgs = {n: [] for n in list(WANT) + ["ghost"]}
        cls.subs = [rospy.Subscriber(contract.vicon_topic(n), TransformStamped,
                                     cls.inbox.callback(lambda m, n: cls.msgs[n].append(m)), callback_args=n,
                                     queue_size=1000) for n in cls.msgs]
        cls.fault = rospy.Publisher("/mocap_faulty/fault", String, queue_size=10)
        assert wait_for_connections([cls.fault] + [s for s, n in zip(cls.subs, cls.msgs) if n != "ghost"], WAIT_S)

    def count(self, name):
        with self.inbox.cv:
            return len(self.msgs[name])

    def after(self, name, start):
        """Messages of ``name`` from index ``start`` on."""
        with self.inbox.cv:
            return list(self.msgs[name][start:])

    def wait_more(self, name, n, start):
        ok = self.inbox.wait(lambda: len(self.msgs[name]) >= start + n, WAIT_S)
        self.assertTrue(ok, f"{name}: fewer than {n} new messages within {WAIT_S} s")
        return self.after(name, start)

    def stats(self, node):
        return wait_for_param(f"/{node}/stats", WAIT_S)

    def wait_for_gap(self, name, start, gap_s, then=5):
        """Wait until ``name``'s stamps from ``start`` on hold a gap of at least gap_s followed by ``then``
        messages: the reconnect pause, and publishing after it."""
        def gap_index():
            s = [m.header.stamp.to_sec() for m in self.msgs[name][start:]]
            return next((i for i in range(1, len(s)) if s[i] - s[i - 1] >= gap_s), None)

        def done():
            i = gap_index()
            return i is not None and len(self.msgs[name]) - start - i >= then
        self.assertTrue(self.inbox.wait(done, WAIT_S), f"{name}: no pause of {gap_s} s followed by messages")

    def test_bodies_poses_frames_and_rate(self):
        start = {n: self.count(n) for n in ("hand", "cf1", "cf2")}
        got = {n: self.wait_more(n, 50, start[n]) for n in start}
        for name, msgs in got.items():
            pos, quat = WANT[name]
            for m in msgs:
                self.assertEqual(m.header.frame_id, "world")
                self.assertEqual(m.child_frame_id, f"vicon/{name}/{name}")
                t, r = m.transform.translation, m.transform.rotation
                for a, b in zip((t.x, t.y, t.z, r.x, r.y, r.z, r.w), pos + quat):
                    self.assertAlmostEqual(a, b, places=6)
            stamps = [m.header.stamp.to_sec() for m in msgs]
            self.assertEqual(stamps, sorted(stamps))
            self.assertEqual(len(set(stamps)), len(stamps), f"{name}: a frame published twice")
            # The mock sleeps 10 ms per frame: published once per frame, never faster than the system.
            self.assertGreaterEqual(statistics.median(b - a for a, b in zip(stamps, stamps[1:])), 0.0095)
        # Every frame carries every body: the three topics share their stamps.
        common = set.intersection(*({m.header.stamp for m in msgs} for msgs in got.values()))
        self.assertGreaterEqual(len(common), 40)
        self.assertEqual(self.count("ghost"), 0, "the NaN body was published")
        # ~stats is set once a second: wait for a snapshot taken while the frames above were flowing.
        self.assertTrue(self.inbox.wait(lambda: self.stats("mocap")["frame_rate_hz"] > 0, WAIT_S))
        s = self.stats("mocap")
        self.assertTrue(s["connected"])
        self.assertEqual(s["bodies"], ["cf1", "cf2", "hand"])
        self.assertGreater(dict(s["rejected"]).get("ghost", 0), 0)
        self.assertGreater(s["frame_rate_hz"], 0.0)
        self.assertLessEqual(s["frame_rate_hz"], 110.0)
        self.assertGreaterEqual(s["latency_max_ms"], s["latency_p99_ms"])
        self.assertGreaterEqual(s["latency_p99_ms"], s["latency_p50_ms"])
        self.assertGreater(s["latency_p50_ms"], 0.0)

    def test_rate_cap(self):
        msgs = self.wait_more("cf7", 30, self.count("cf7"))
        stamps = [m.header.stamp.to_sec() for m in msgs]
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        self.assertGreaterEqual(min(gaps), 0.75 / 50 - 1e-6, "~rate 50 let frames through closer than 15 ms")

    def test_vanishing_body(self):
        self.wait_more("cf8", 5, self.count("cf8"))
        self.fault.publish(String("hide cf8"))

        def cf7_since_last_cf8(n):
            last = self.msgs["cf8"][-1].header.stamp
            return sum(1 for m in self.msgs["cf7"] if m.header.stamp > last) >= n
        self.assertTrue(self.inbox.wait(lambda: cf7_since_last_cf8(25), WAIT_S),
                        "cf8 is still published after it vanished (or cf7 stopped)")
        hidden_at = self.count("cf8")
        self.assertTrue(self.inbox.wait(lambda: self.stats("mocap_faulty")["bodies"] == ["cf7"], WAIT_S),
                        "~stats still lists cf8")
        self.fault.publish(String("show cf8"))
        back = self.wait_more("cf8", 5, hidden_at)
        pos = WANT["cf8"][0]
        self.assertAlmostEqual(back[-1].transform.translation.y, pos[1], places=6)

    def test_reconnect_after_dropped_connection(self):
        before = self.stats("mocap_faulty")["reconnects"]
        start = self.count("cf7")
        self.wait_more("cf7", 3, start)
        self.fault.publish(String("disconnect"))
        self.wait_for_gap("cf7", start, 0.3)     # backoff_s of mocap_faulty
        self.assertTrue(self.inbox.wait(lambda: self.stats("mocap_faulty")["reconnects"] > before, WAIT_S))

    def test_reconnect_after_worker_killed(self):
        before = self.stats("mocap")["reconnects"]
        worker = self.worker_of("/mocap")
        start = self.count("hand")
        self.wait_more("hand", 3, start)
        worker.kill()
        self.wait_for_gap("hand", start, 0.5)    # backoff_s of mocap
        self.assertTrue(self.inbox.wait(lambda: self.stats("mocap")["reconnects"] > before, WAIT_S))
        self.assertNotEqual(self.worker_of("/mocap").pid, worker.pid)

    def test_reconnect_after_worker_hangs(self):
        before = self.stats("mocap")["reconnects"]
        worker = self.worker_of("/mocap")
        start = self.count("hand")
        self.wait_more("hand", 3, start)
        worker.suspend()                          # a connection that stays open but sends nothing
        self.assertTrue(self.inbox.wait(lambda: "no frame for 1 s" in self.stats("mocap")["last_error"], WAIT_S),
                        "the node did not notice that frames stopped")
        self.wait_for_gap("hand", start, 1.0 + 0.5)   # frame_timeout_s, then backoff_s
        self.assertTrue(self.inbox.wait(lambda: self.stats("mocap")["reconnects"] > before, WAIT_S))
        try:
            left = worker.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            left = False
        self.assertFalse(left, "the hung worker was left behind")

    def worker_of(self, node):
        uri = rosnode.get_api_uri(rosgraph.Master(rospy.get_name()), node)
        _, _, pid = xmlrpc.client.ServerProxy(uri).getPid(rospy.get_name())
        workers = [p for p in psutil.Process(pid).children(recursive=True)
                   if "dandelion.mocap.worker" in " ".join(p.cmdline())]
        self.assertEqual(len(workers), 1, f"{node} (pid {pid}) should have one worker: {workers}")
        return workers[0]


if __name__ == "__main__":
    rospy.init_node("test_mocap_node")
    rostest.rosrun("dandelion", "mocap_node_mock", MocapNodeTest)
