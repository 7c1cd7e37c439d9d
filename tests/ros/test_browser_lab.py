#!/usr/bin/env python3
"""rostest: the browser lab page, in headless Chromium, runs the simulated system. It loads from the bridge
with no request leaving this machine; "run demo" takes the session from IDLE through FOLLOW and back to IDLE
with the patterns of the objects it visits in the haptics log (~demo_objects: 1 visits the soft object, four
patterns; 3 all three objects, the 12 patterns of 3 textures x 4 directions); the emergency stop works from the
button and from Escape, and reset brings the swarm back to IDLE. Set DANDELION_LAB_SCREENSHOT=<png> to
save a screenshot of the page during FOLLOW (docs/browser_lab.png was made so)."""
import os
import sys
import tempfile
import time
import unittest

import rospy
import rostest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "bridge"))
from lab_page import LabPage  # noqa: E402

TEXTURES = "SER"               # the page's objects in order: sponge (soft), rubber (elastic), wood (rigid)
STATE = "document.querySelector('[data-testid=state]').textContent"
TIMELINE = "[...document.getElementById('timeline').children].map((li) => li.dataset.state)"
LOG = "[...document.querySelector('[data-testid=haptics-log]').children].map((li) => li.dataset.pattern)"


class BrowserLabTest(unittest.TestCase):
    def setUp(self):
        rospy.init_node("test_browser_lab", anonymous=True)
        deadline = time.monotonic() + 60
        while not rospy.has_param("/unity_bridge/bound_port"):
            self.assertLess(time.monotonic(), deadline, "the bridge never set ~bound_port")
            time.sleep(0.2)
        self.port = rospy.get_param("/unity_bridge/bound_port")
        self.demo_objects = rospy.get_param("~demo_objects", len(TEXTURES))
        self.patterns = {t + d for t in TEXTURES[:self.demo_objects] for d in "FBRL"}
        self.profile = tempfile.TemporaryDirectory()
        self.page = LabPage(self.profile.name)

    def tearDown(self):
        self.page.close()
        self.profile.cleanup()

    def state_is(self, name, timeout_s):
        self.page.do("wait", js=f"{STATE} === '{name}'", timeout_s=timeout_s)

    def test_demo_and_emergency_from_the_page(self):
        page = self.page
        page.do("goto", url=f"http://127.0.0.1:{self.port}/?demo_objects={self.demo_objects}")
        page.wait_text("connection", "connected")
        self.state_is("IDLE", 90)

        page.do("click", testid="run-demo")
        self.state_is("FOLLOW", 150)
        shot = os.environ.get("DANDELION_LAB_SCREENSHOT")
        if shot:
            page.do("wait", js=f"({LOG}).length >= 5", timeout_s=90)
            page.do("screenshot", path=shot)
        page.do("wait", js=f"(() => {{ const t = {TIMELINE}; const f = t.lastIndexOf('FOLLOW'); "
                           f"return f >= 0 && t.slice(f).includes('IDLE'); }})()", timeout_s=240)
        timeline = page.do("eval", js=TIMELINE)
        rospy.loginfo(f"browser lab: timeline {timeline}")
        self.assertEqual(timeline[0], "IDLE")
        self.assertIn("FOLLOW", timeline)
        # A loaded machine can pause a mocap stream past mocap_timeout_s: the swarm holds and resumes (or
        # lands from HOLD); the session must still end landed.
        self.assertEqual(timeline[-2:], ["LAND", "IDLE"])
        self.assertNotIn("EMERGENCY", timeline)
        played = page.do("eval", js=LOG)
        rospy.loginfo(f"browser lab: haptics log {played}")
        self.assertEqual(set(played), self.patterns, f"haptics log: {played}")
        self.assertFalse(page.do("eval", js="window.lab.demoRunning"))

        # Emergency from the button, then (after reset) from the Escape key, each during a forced takeoff.
        for how in ("button", "escape"):
            page.do("click", testid="takeoff")
            try:
                page.do("wait", js=f"{STATE} !== 'IDLE'", timeout_s=30)
            except AssertionError as e:   # say what the takeoff service answered
                answer = page.do("eval", js="document.getElementById('service-result').textContent")
                raise AssertionError(f"no takeoff after the button ({how}); the page shows: {answer!r}") from e
            if how == "button":
                page.do("click", testid="emergency")
            else:
                page.do("press", key="Escape")
            self.state_is("EMERGENCY", 10)
            page.do("click", testid="reset")
            self.state_is("IDLE", 60)

        local = (f"http://127.0.0.1:{self.port}/", f"ws://127.0.0.1:{self.port}/")
        requests = page.do("requests")
        self.assertTrue(requests)
        self.assertEqual([u for u in requests if not u.startswith(local)], [])
        errors = [line for line in page.do("console") if line.startswith("pageerror")]
        self.assertEqual(errors, [])


if __name__ == "__main__":
    rostest.rosrun("dandelion", "browser_lab", BrowserLabTest)
