#!/usr/bin/env python3
"""rostest: the Unity package's non-Unity logic (connection watch, contact rules, Contact messages, stamps
for both ROS# builds, the message classes deserialized with Newtonsoft.Json) built with Mono's mcs into
tests/unity/harness/Harness.cs and run with mono against the simulated system's live bridge: its
proximity and contacts reach the ROS side (and the haptics node plays the surface), a predicted BEGIN
(ContactPredictor) is played led by its time to contact and a cancelled one sends nothing, and every
/dandelion/state frame deserializes, with the stamp read in the form of the build."""
import glob
import os
import re
import shutil
import subprocess
import tempfile
import unittest

import rospy
import rostest
from std_msgs.msg import Bool

from dandelion.msg import Contact, HapticsPlayed
from dandelion.ros import contract
from dandelion.ros.waits import Inbox

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NEWTONSOFT = (glob.glob("/usr/lib/cli/Newtonsoft.Json-*/Newtonsoft.Json.dll") or [None])[0]


def build(out_dir, define):
    sources = sorted(glob.glob(os.path.join(ROOT, "unity_bridge", "unity", "Runtime", "Core", "*.cs")) +
                     glob.glob(os.path.join(ROOT, "unity_bridge", "unity", "Runtime", "Messages", "*.cs")) +
                     glob.glob(os.path.join(ROOT, "tests", "unity", "stubs", "*.cs")))
    exe = os.path.join(out_dir, f"Harness_{define}.exe")
    r = subprocess.run(["mcs", "-nologo", "-warnaserror+", f"-define:{define}", f"-out:{exe}",
                        f"-r:{NEWTONSOFT}", *sources, os.path.join(ROOT, "tests", "unity", "harness", "Harness.cs")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return exe


@unittest.skipIf(shutil.which("mcs") is None or shutil.which("mono") is None or NEWTONSOFT is None,
                 "mono-mcs, mono-devel and libnewtonsoft-json-cil-dev are needed (make apt)")
class UnityHarnessTest(unittest.TestCase):
    def setUp(self):
        self.inbox = Inbox()
        self.proximity, self.contacts, self.played = [], [], []
        rospy.Subscriber(contract.PROXIMITY, Bool, self.inbox.callback(lambda m: self.proximity.append(m.data)))
        rospy.Subscriber(contract.CONTACT, Contact, self.inbox.callback(self.contacts.append))
        rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, self.inbox.callback(self.played.append))

    def run_harness(self, exe, query):
        port = None
        for _ in range(300):
            port = rospy.get_param("/unity_bridge/bound_port", None)
            if port:
                break
            rospy.sleep(0.1)
        self.assertTrue(port, "the bridge did not set /unity_bridge/bound_port")
        r = subprocess.run(["mono", exe, f"ws://127.0.0.1:{port}/{query}", "4"], capture_output=True,
                           text=True, timeout=120)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        return r.stdout.splitlines()

    def check_run(self, lines, run):
        n_before, p_before = 9 * run, 6 * run  # contacts and proximity messages per run
        links = [ln for ln in lines if ln.startswith("LINK")]
        self.assertEqual(links, ["LINK up generation=1 polls_before=" + links[0].rsplit("=", 1)[1],
                                 "LINK Down", "LINK up generation=2"], lines)
        tracks = [ln for ln in lines if ln.startswith("TRACK")]
        self.assertEqual(tracks, ["TRACK ProximityOn ", "TRACK Begin sponge", "TRACK None ", "TRACK None ",
                                  "TRACK End sponge", "TRACK ProximityOff ", "TRACK None ",
                                  "TRACK Begin wood", "TRACK End wood"])
        # the predictor's rules: one predicted BEGIN per approach; the touch then leaving: no cancel;
        # leaving untouched: END
        predicts = [ln for ln in lines if ln.startswith("PREDICT")]
        self.assertEqual(predicts, [
            "PREDICT ProximityOn  0.000", "PREDICT None  0.000", "PREDICT Begin sponge 0.750", "PREDICT None  0.000",
            "PREDICT Begin sponge 0.000", "PREDICT End sponge 0.000", "PREDICT ProximityOff  0.000",
            "PREDICT None  0.000",
            "PREDICT ProximityOn  0.000", "PREDICT None  0.000", "PREDICT Begin sponge 2.500", "PREDICT None  0.000",
            "PREDICT ProximityOff  0.000", "PREDICT End sponge 0.000"], lines)
        self.inbox.wait(lambda: len(self.contacts) >= n_before + 9 and len(self.proximity) >= p_before + 6, 10)
        with self.inbox.cv:
            got = [(c.event, c.surface, round(c.hand_velocity.x, 3), round(c.time_to_contact_s, 3))
                   for c in self.contacts[n_before:]]
            prox = self.proximity[p_before:]
        # the last seven came over the second connection, re-advertised
        self.assertEqual(got, [(Contact.BEGIN, "sponge", 0.3, 0.0), (Contact.END, "sponge", 0.3, 0.0),
                               (Contact.BEGIN, "wood", 0.3, 0.0), (Contact.END, "wood", 0.3, 0.0),
                               (Contact.BEGIN, "sponge", 0.3, 0.75), (Contact.BEGIN, "sponge", 0.3, 0.0),
                               (Contact.END, "sponge", 0.3, 0.0),
                               (Contact.BEGIN, "sponge", 0.3, 2.5), (Contact.END, "sponge", 0.3, 0.0)], lines)
        self.assertEqual(prox, [True, False, True, False, True, False], lines)
        done = [ln for ln in lines if ln.startswith("DONE")][0]
        states = int(re.search(r"states=(\d+)", done).group(1))
        self.assertGreater(states, 0, lines)
        self.assertIn("failures=0", done, lines)
        for ln in lines:
            if ln.startswith("STATE"):
                stamp = float(re.search(r"stamp_s=([0-9.]+)", ln).group(1))
                self.assertGreater(stamp, 1.5e9, ln)  # a real ROS time, not 0 (the stamp form was read)
                self.assertIn("drones=3", ln)
                self.assertIn("hand_valid=False", ln)
                self.assertIn("min_hand_m=-1", ln)  # the sentinel, not NaN/null

    def test_ros1_and_ros2_builds_against_the_live_bridge(self):
        with tempfile.TemporaryDirectory() as d:
            ros1, ros2 = build(d, "ROS1"), build(d, "ROS2")
            # ROS 1 build, the bridge's default (null for NaN): the nodes' sentinels keep it finite
            self.check_run(self.run_harness(ros1, ""), 0)
            # ROS 2 build (pkg/msg/Type names, {sec, nanosec} stamps), with ?nonfinite=finite
            self.check_run(self.run_harness(ros2, "?nonfinite=finite"), 1)
        self.inbox.wait(lambda: len(self.played) >= 8, 15)
        with self.inbox.cv:
            played = list(self.played)
        self.assertEqual([(p.surface, p.texture) for p in played],
                         [("sponge", "soft"), ("wood", "rigid"), ("sponge", "soft"), ("sponge", "soft")] * 2, played)
        for run in (0, 1):
            plain, predicted, cancelled = played[4 * run], played[4 * run + 2], played[4 * run + 3]
            # planned onsets are s after the BEGIN was received: a plain contact starts within the aim and the
            # latency spread; the predicted one is led by 0.75 s less the felt latency (at most 214 ms)
            self.assertLess(min(plain.planned_onset_s), 0.25, plain)
            self.assertGreater(min(predicted.planned_onset_s), 0.75 - 0.25, predicted)
            # played (the real BEGIN corrected it): every finger's command went out
            self.assertTrue(all(s >= 0 for s in predicted.sent_onset_s), predicted)
            # the cancel came ~2 s before the first command was due: nothing went out (-1 = cancelled)
            self.assertGreater(min(cancelled.planned_onset_s), 2.5 - 0.25, cancelled)
            self.assertEqual(list(cancelled.sent_onset_s), [-1.0] * len(cancelled.sent_onset_s), cancelled)

if __name__ == "__main__":
    rospy.init_node("test_unity_harness")
    rostest.rosrun("dandelion", "unity_harness", UnityHarnessTest)
