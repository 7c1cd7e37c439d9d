#!/usr/bin/env python3
"""rostest (tests/ros/unity_session.test): a Unity scene drives `sim.launch hand:=false` over the bridge.

The client (dandelion.testing.ros_sharp) is a real websocket client that frames rosbridge v2 exactly as ROS#
does: ASCII JSON in binary messages (split into 1024-byte frames when longer), advertise ids equal to the
topic, `"id": null` on every publish, subscribes with `throttle_rate`, `queue_length: 1`,
`fragment_size: 2147483647` and `compression: "none"`. It plays the scene's scripts: HandPosePublisher (the hand on /dandelion/hand at
90 Hz), ContactPublisher (/dandelion/proximity once on entering, /dandelion/contact with the touched
object's tag as surface, direction "" and the hand's velocity) and SwarmStateView (/dandelion/state), plus
/dandelion/haptics/played. The script is dandelion.sim.session "patterns": all 12 contacts, 3 surfaces x 4
directions, while the drones follow.

Asserted: the session goes IDLE -> TAKEOFF -> APPROACH -> FOLLOW -> LAND -> IDLE, FOLLOW holds through all 12
contacts and the drones move with the hand (but for holds on stale mocap that resume, when a stall of this
shared host delays the hand's or a drone's stream past the mocap timeout: counted and printed); each contact
is played as its pattern (texture from the tag, direction from the velocity) and rendered by every simulated
drone (/sim/vibration: an on edge at the texture's frequency, every motor off after END); the client sees
FOLLOW and the 12 patterns over the bridge; after proximity false every drone lands, motors off; the README's
log lines appear word for word.
Printed, not asserted (figures, not thresholds): proximity -> FOLLOW, contact frame -> rendered edge."""
import os
import statistics
import unittest

import numpy as np
import rospy
import rostest

from dandelion.msg import VibrationEdge
from dandelion.ros import contract
from dandelion.ros.waits import Inbox, publisher_reaches_all, wait_for_param, wait_for_publisher_links
from dandelion.sim import session as sessions
from dandelion.testing.ros_sharp import RosSharpClient, Scene
from swarm_watch import SwarmWatch

HAND_RATE_HZ = 90.0
TEXTURE = {"soft": ("S", 3.3), "elastic": ("E", 8.0), "rigid": ("R", 100.0)}
DIRECTION = {"forward": "F", "backward": "B", "right": "R", "left": "L"}
DRONES = ("cf1", "cf2", "cf3")


def readme_log_lines():
    """The log lines the README's "Drive the simulation from your Unity scene" shows, without the
    "[INFO] [...]: " prefix (the section's first code block that starts with "[INFO]")."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "README.md")
    section = open(path).read().split("## Drive the simulation from your Unity scene", 1)[1].split("\n## ", 1)[0]
    blocks = section.split("```")[1::2]
    block = next(b for b in blocks if b.strip().startswith("[INFO]"))
    return [line.split("]: ", 1)[1] for line in block.strip().splitlines()]


def without_resumed_holds(sequence):
    """The state sequence with each HOLD that resumed taken out (with the APPROACH it resumed through, which
    can be too short to be seen), repeats merged: FOLLOW HOLD APPROACH FOLLOW -> FOLLOW. A HOLD that ends in
    LAND stays."""
    out, i = [], 0
    while i < len(sequence):
        if sequence[i] == "HOLD" and sequence[i + 1:i + 2] in (["APPROACH"], ["FOLLOW"]):
            i += 2 if sequence[i + 1] == "APPROACH" else 1
            continue
        if not out or out[-1] != sequence[i]:
            out.append(sequence[i])
        i += 1
    return out


class UnitySessionTest(unittest.TestCase):
    def test_unity_scene_flies_a_whole_session(self):
        w = SwarmWatch(3)
        inbox = Inbox()
        edges = []
        self.edge_sub = rospy.Subscriber(contract.SIM_VIBRATION, VibrationEdge, inbox.callback(
            lambda m: edges.append((m.header.stamp.to_sec(), m.drone, m.on, m.freq_hz))), queue_size=1000)
        port = wait_for_param("/unity_bridge/bound_port", 60)
        w.wait_state("IDLE", 60)
        w.wait(lambda: len(w.health) == 3 and all(h.link_up for h in w.health.values()), 60, "3 drones linked")

        client = RosSharpClient(f"ws://127.0.0.1:{port}")
        self.addCleanup(client.close)
        client.subscribe(contract.STATE, "dandelion/SwarmState", throttle_rate_ms=20)
        client.subscribe(contract.HAPTICS_PLAYED, "dandelion/HapticsPlayed")
        client.advertise(contract.HAND_POSE, "geometry_msgs/PoseStamped")
        client.advertise(contract.PROXIMITY, "std_msgs/Bool")
        client.advertise(contract.CONTACT, "dandelion/Contact")
        # ContactPublisher sends proximity once: it must find the swarm node already connected.
        scene_topics = [contract.HAND_POSE, contract.PROXIMITY, contract.CONTACT]
        if not wait_for_publisher_links("/unity_bridge", scene_topics, 30):
            self.fail("no subscriber, or not all connected to the bridge, on "
                      f"{[t for t in scene_topics if not publisher_reaches_all('/unity_bridge', t)]}")
        self.assertTrue(client.wait(lambda: client.received.get(contract.STATE), 10),
                        "no /dandelion/state over the bridge")

        session = sessions.build("patterns", follow_timeout_s=90.0)
        scene = Scene(client, session, rate_hz=HAND_RATE_HZ)
        scene.start()
        self.addCleanup(scene.stop.set)
        w.wait(lambda: scene.clock.done or scene.error, session.duration_s + 150, "the scene's script to end")
        self.assertIsNone(scene.error)
        self.assertEqual(scene.clock.timed_out, [], "the script went on without FOLLOW")
        w.wait_sequence_ends(["FOLLOW", "LAND", "IDLE"], 60)
        w.wait(w.all_landed, 30, "every drone landed with motors off")
        # A stall of this shared host can hold a mocap stream (the client's hand, the sim's drones) past the
        # mocap timeout: the swarm then holds (FOLLOW -> HOLD, mocap_stale) and resumes (HOLD -> APPROACH ->
        # FOLLOW), as it must. That, and only that, may interrupt FOLLOW; each one is counted and printed.
        seq = w.sequence
        self.assertEqual(without_resumed_holds(seq), ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "LAND", "IDLE"], seq)
        holds = w.during(("HOLD",))
        self.assertTrue(all(m.last_event.startswith("mocap_stale") for m in holds),
                        sorted({m.last_event for m in holds}))
        scene.stop.set()
        scene.thread.join(timeout=5)
        rospy.sleep(0.5)

        sent = scene.sent
        t_prox = next(t for t, e in sent if e.kind == "proximity" and e.value)
        t_leave = next(t for t, e in sent if e.kind == "proximity" and not e.value)
        begins = [(t, e) for t, e in sent if e.kind == "contact" and e.event == sessions.BEGIN]
        ends = [t for t, e in sent if e.kind == "contact" and e.event == sessions.END]
        self.assertEqual(len(begins), 12)
        self.assertEqual(len(ends), 12)

        # The hand came from the client through the relay: the swarm node saw it, and followed it.
        states = [(t, m) for t, m in list(w.states)]
        during = [m for t, m in states if begins[0][0] <= t <= ends[-1] + 0.5]
        following = [m for m in during if m.state == "FOLLOW"]
        self.assertTrue(following and all(m.hand_valid for m in following))
        self.assertEqual({m.state for m in during} - {"FOLLOW"} - ({"HOLD", "APPROACH"} if holds else set()),
                         set())
        moved = []
        for k, (t0, e) in enumerate(begins):
            t1 = begins[k + 1][0] if k + 1 < len(begins) else ends[-1] + 0.6
            a = next(m for t, m in states if t >= t0)
            b = next(m for t, m in reversed(states) if t <= t1)
            mean = [np.mean([[d.position.x, d.position.y] for d in m.drones], axis=0) for m in (a, b)]
            hand = [np.array([m.hand.position.x, m.hand.position.y]) for m in (a, b)]
            u = np.array(sessions.DIRECTIONS[e.direction][:2])
            moved.append((float(np.dot(mean[1] - mean[0], u)), float(np.dot(hand[1] - hand[0], u))))
        for (drones_m, hand_m), (_, e) in zip(moved, begins):
            self.assertGreater(hand_m, 0.1, f"the hand did not move {e.direction}")
            self.assertGreater(drones_m, hand_m / 4, f"the drones did not follow the hand {e.direction}: {moved}")

        # Every contact played as its pattern and rendered by every drone.
        want = [TEXTURE[e.surface][0] + DIRECTION[e.direction] for _, e in begins]
        w.wait(lambda: len(w.played) >= 12, 10, "12 haptic patterns")
        self.assertEqual([p.pattern for p in w.played], want)
        self.assertEqual([p["pattern"] for p in client.messages(contract.HAPTICS_PLAYED)], want)
        with inbox.cv:
            edges = sorted(edges)
        first_edge_s, onset_err_s = [], []
        for k, ((t0, e), played) in enumerate(zip(begins, w.played)):
            t1 = begins[k + 1][0] if k + 1 < len(begins) else t_leave + 5.0
            window = [x for x in edges if t0 <= x[0] < t1]
            planned = dict(zip(played.drones, played.planned_onset_s))
            for d in DRONES:
                mine = [x for x in window if x[1] == d]
                on = next((x for x in mine if x[2]), None)
                self.assertIsNotNone(on, f"contact {k} ({played.pattern}): {d} never vibrated")
                self.assertAlmostEqual(on[3], TEXTURE[e.surface][1], delta=1e-3 * TEXTURE[e.surface][1])
                self.assertFalse(mine[-1][2], f"contact {k} ({played.pattern}): {d} left vibrating after END")
                onset_err_s.append(on[0] - (t0 + planned[d]))
            first_edge_s.append(min(x[0] for x in window if x[2]) - t0)

        # The client saw the session over the bridge as a scene shows it.
        seen = [m["state"] for m in client.messages(contract.STATE)]
        self.assertIn("FOLLOW", seen)
        self.assertEqual(seen[-1], "IDLE")
        # Every log line the README's Unity section shows, word for word, and nothing about a stale hand.
        lines = readme_log_lines()
        self.assertGreaterEqual(len(lines), 7)
        with w.lock:
            logged = {m.msg for m in w.rosout}
        for line in lines:
            self.assertIn(line, logged)
        self.assertEqual(len(w.logged("swarm", "contact BEGIN surface=")), 12)
        self.assertFalse(w.logged("swarm", "mocap is stale"))

        t_follow = next(t for t, m in states if m.state == "FOLLOW")
        t_idle = next(t for t, m in states if t > t_leave and m.state == "IDLE")
        ms = [x * 1e3 for x in first_edge_s]
        err = [x * 1e3 for x in onset_err_s]
        print(f"unity_session: proximity -> FOLLOW {t_follow - t_prox:.2f} s; proximity false -> IDLE "
              f"{t_idle - t_leave:.2f} s; contact frame -> first rendered edge over {len(ms)} contacts: median "
              f"{statistics.median(ms):.1f} ms, max {max(ms):.1f} ms; each finger's rendered onset vs frame + "
              f"planned onset over {len(err)}: median {statistics.median(err):.1f} ms, max {max(err):.1f} ms; "
              f"drones moved {min(d for d, _ in moved):.3f}..{max(d for d, _ in moved):.3f} m per touch "
              f"(hand {min(h for _, h in moved):.3f} m); mocap stalls past the timeout (holds): "
              f"{seq.count('HOLD')}, FOLLOW for {len(following) / max(1, len(during)):.0%} of the contacts' "
              f"states", flush=True)


if __name__ == "__main__":
    rospy.init_node("test_unity_session")
    rostest.rosrun("dandelion", "unity_session", UnitySessionTest)
