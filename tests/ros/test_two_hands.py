#!/usr/bin/env python3
"""rostest: both hands, ten software Crazyflies (five per hand) through cflib, the crazyflie node and the swarm
node's per-hand sessions, the two-hand script (dandelion.sim.session.two_hands): the right hand comes and
touches alone, the left comes and touches alone, both touch at once, the right leaves while the left stays,
then the left leaves. Asserted from /dandelion/state's hands[]: each hand's own session sequence; both hands
followed at once, each by its own drones; the right hand's drones landed while the left hand's kept
following; every contact named its hand; the separations held (all drones, both hands); all landed."""
import math
import unittest

import numpy as np
import rospy
import rostest

from dandelion.core.formation import formation_offsets
from dandelion.msg import VibrationEdge
from swarm_watch import SwarmWatch, min_valid

RIGHT = [f"cf{i}" for i in range(1, 6)]
LEFT = [f"cf{i}" for i in range(6, 11)]
# How far in xy a following drone may be from its hand: its formation point's reach plus 0.2 m of lag while the
# hand moves (the drones lag a moving hand; more on a loaded host).
REACH_M = float(np.linalg.norm(formation_offsets(len(RIGHT))[:, :2], axis=1).max()) + 0.2
EXPECTED = ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "LAND", "IDLE"]


def hand(m, name):
    return next(h for h in m.hands if h.name == name)


def session_sequence(states, name):
    """A hand's state changes, and how many holds: a hold on a stall of the loaded host (HOLD, then back to
    where it was, through APPROACH once it followed) is counted apart, not as a new phase."""
    seq = [hand(m, name).state for m in states]
    holds = sum(1 for a, b in zip(seq, seq[1:]) if b == "HOLD" and a != "HOLD")

    def collapse(xs):
        return [x for i, x in enumerate(xs) if i == 0 or x != xs[i - 1]]
    clean = collapse([s for s in seq if s != "HOLD"])
    resumed = []
    for s in clean:
        if s == "APPROACH" and "FOLLOW" in resumed and "LAND" not in resumed:
            continue
        resumed.append(s)
    return collapse(resumed), holds


class TwoHandsTest(unittest.TestCase):
    def test_two_hands_session(self):
        w = SwarmWatch(10)
        edges = []
        rospy.Subscriber("/sim/vibration", VibrationEdge, lambda m: edges.append((rospy.get_time(), m)),
                         queue_size=500)
        w.wait_state("IDLE", 90)
        def over():
            with w.lock:
                states = [m for _, m in w.states if len(m.hands) == 2]
            return all(session_sequence(states, h)[0][-2:] == ["LAND", "IDLE"] for h in ("right", "left"))
        w.wait(over, 200, "both hands' sessions over")
        w.wait(w.all_landed, 20, "every drone landed with motors off")
        states = [m for _, m in w.states if len(m.hands) == 2]
        self.assertEqual([h.name for h in states[-1].hands], ["right", "left"])
        self.assertEqual(list(hand(states[-1], "right").drones), RIGHT)
        self.assertEqual(list(hand(states[-1], "left").drones), LEFT)
        for name in ("right", "left"):
            seq, holds = session_sequence(states, name)
            rospy.loginfo(f"two_hands: {name} sequence {seq}, {holds} hold(s) on stale mocap")
            self.assertEqual(seq, EXPECTED, name)
        # The top-level fields describe the default (right) hand.
        self.assertTrue(all(m.state == hand(m, "right").state for m in states))
        self.assertTrue(all(d.hand == ("right" if d.name in RIGHT else "left") for d in states[-1].drones))

        # Both hands followed at once, each by its own drones (over its hand, in the formation's height).
        both = [m for m in states if hand(m, "right").state == "FOLLOW" and hand(m, "left").state == "FOLLOW"]
        both_s = both[-1].header.stamp.to_sec() - both[0].header.stamp.to_sec() if both else 0.0
        self.assertGreater(both_s, 3.0, "both hands followed at once for the touch together")
        for m in both[len(both) // 2:]:
            for name, drones in (("right", RIGHT), ("left", LEFT)):
                hp = hand(m, name).hand.position
                for d in m.drones:
                    if d.name in drones:
                        self.assertLess(math.hypot(d.position.x - hp.x, d.position.y - hp.y), REACH_M, (name, d.name))
                        # above its hand (the formation is 0.3 m above it; a drone lags a hand that moves up,
                        # by 0.21 m at the worst tick of a run on the fully loaded host)
                        self.assertGreater(d.position.z, hp.z, (name, d.name))

        # The right hand left: its drones landed while the left hand's stayed with their hand (FOLLOW, or back on
        # the way to it after a hold on a stall: APPROACH, HOLD; never LAND before the right hand's session ended).
        after = [m for m in states if m.header.stamp.to_sec() > both[-1].header.stamp.to_sec()]
        right_idle = next((k for k, m in enumerate(after) if hand(m, "right").state == "IDLE"), None)
        self.assertIsNotNone(right_idle, "the right hand's session ended")
        self.assertTrue(all(hand(m, "left").state in ("FOLLOW", "APPROACH", "HOLD") for m in after[:right_idle + 1]),
                        "the left hand's drones kept following while the right hand's landed")
        m = after[right_idle]
        z = {d.name: d.position.z for d in m.drones}
        self.assertTrue(all(z[n] < 0.1 for n in RIGHT), z)
        self.assertTrue(all(z[n] > 0.5 for n in LEFT), z)
        lp = hand(m, "left").hand.position
        self.assertTrue(all(math.hypot(d.position.x - lp.x, d.position.y - lp.y) < REACH_M for d in m.drones
                            if d.name in LEFT), "the left hand's drones over the left hand")
        left_follow_s = sum(1 for x in after[:right_idle + 1] if hand(x, "left").state == "FOLLOW") / max(
            1, right_idle + 1)
        rospy.loginfo(f"two_hands: while the right hand left, the left hand's session was in FOLLOW "
                      f"{100 * left_follow_s:.0f} % of the time")

        # Separations over every drone and both hands, throughout.
        dmin = rospy.get_param("/swarm/safety/min_drone_separation_m")
        hmin = rospy.get_param("/swarm/safety/min_hand_separation_m")
        dd = min_valid(m.min_drone_separation_m for m in states)
        dh = min_valid(m.min_hand_separation_m for m in states)
        per_hand = {n: min_valid(hand(m, n).min_hand_separation_m for m in states) for n in ("right", "left")}
        rospy.loginfo(f"two_hands: min drone-drone {dd:.3f} m (limit {dmin}), min drone-hand {dh:.3f} m (limit "
                      f"{hmin}), per hand {per_hand}; both hands followed for {both_s:.1f} s")
        # On true positions the fault campaign's bounds (docs/safety.md): the setpoint limits less 5 cm.
        self.assertGreater(dd, dmin - 0.05)
        self.assertGreater(dh, hmin - 0.05)
        self.assertTrue(all(v > hmin - 0.05 for v in per_hand.values()), per_hand)

        # Every contact named its hand: right soft-forward and elastic-right, left rigid-backward, elastic-left
        # and soft-right (BEGIN and END each).
        by_hand = {}
        for c in w.contacts:
            by_hand.setdefault(c.hand, []).append((c.event, c.surface, c.direction))
        self.assertEqual(sorted(by_hand), ["left", "right"])
        self.assertEqual([s for e, s, _ in by_hand["right"] if e == 0], ["soft", "elastic"])
        self.assertEqual([s for e, s, _ in by_hand["left"] if e == 0], ["rigid", "elastic", "soft"])
        self.assertEqual(len(w.logged("swarm", "malformed")), 0)

        if rospy.get_param("~check_haptics_routing", False):
            # Each hand's contacts are rendered on that hand's drones: every BEGIN has onsets on its hand's
            # drones within 2 s (host stalls here reach 1 s), and every onset on a drone falls in a contact of
            # that drone's own hand (BEGIN to END, plus 1 s for a sweep in flight and the stalls).
            spans = {"right": [], "left": []}
            open_at = {}
            for c in w.contacts:
                t = c.header.stamp.to_sec()
                if c.event == 0:
                    open_at[c.hand] = t
                elif c.hand in open_at:
                    spans[c.hand].append((open_at.pop(c.hand), t + 1.0))
            for h, t0 in open_at.items():
                spans[h].append((t0, float("inf")))
            for name, drones in (("right", RIGHT), ("left", LEFT)):
                for t0, _ in spans[name]:
                    on = [m.drone for t, m in edges if m.on and t0 <= t <= t0 + 2.0 and m.drone in drones]
                    self.assertTrue(on, (name, t0, len(edges)))
            for t, m in edges:
                if m.on:
                    name = "right" if m.drone in RIGHT else "left"
                    self.assertTrue(any(t0 <= t <= t1 for t0, t1 in spans[name]),
                                    (m.drone, t, "an onset outside every contact of its own hand", spans))


if __name__ == "__main__":
    rospy.init_node("test_two_hands")
    rostest.rosrun("dandelion", "two_hands", TwoHandsTest)
