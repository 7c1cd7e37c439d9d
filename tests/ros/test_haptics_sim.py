#!/usr/bin/env python3
"""rostest (tests/ros/haptics_sim*.test): the motor edges the software Crazyflies render match the plan.

Private params: ~firmware, what the sim runs (haptics_sim.test: dandelion, the modified firmware, as
sim.launch; haptics_sim_stock.test: stock); ~patterns, which patterns to play (default all 12; the stock
variant plays one per texture: the gate and both firmware tones).
For each pattern (shipped config/haptics.yaml), the first switch-on edge of every drone on
/sim/vibration is compared with the plan the haptics node reports (HapticsPlayed: contact stamp +
planned onset):
  - onset order per direction: fingers of a later rank switch on later; equal ranks together;
  - delays: each rendered onset within TOL_S of stamp + planned onset. TOL_S = 70 ms: the buzzer deck
    applies params on its 10 ms sound tick, cflib's param write and two ROS hops add a few ms, and this
    2-core machine, shared with other test runs, stalls processes for tens of ms (bench: max 67 ms at
    load 9); 70 ms is still under half the shortest delay step (150 ms), so a wrong rank always fails;
  - frequency, modified firmware: every texture rendered by vibro.freq, one on edge at the pattern's
    frequency (float32-exact, 0.1 %) and the next edge is the pulse's end (no gating), mode "modified";
    stock: 100 Hz and 8 Hz rendered by the firmware (edge freq within 1 %); 3.3 Hz gated by the
    host: the motor's on-edges repeat every 1/3.3 s and each lasts half of that (within TOL_S; gating
    at 8 Hz would give 62 ms halves, continuous drive no off edge), i.e. two on-pulses in the 0.6 s pulse;
  - END: every motor ends off.
  - felt (the vibromotor model, /sim/felt): every drone's first felt onset comes in the planned finger order,
    never before that drone's motor was first driven, and each motor is felt stopped after END;
    /sim/vibromotor carries every drone's speed at every physics tick (samples 2 ms apart on the sim's grid).
    Stock, gated 3.3 Hz: the deck's 4 kHz carrier at 50 % duty is half the drive, and a 151 ms burst takes the
    default motor to ~0.44 of rated speed only: never felt (docs/haptics.md), which is asserted.
Predicted contacts (modified firmware): a BEGIN with time_to_contact_s 0.2 s, the real BEGIN 0.2 s later: every
drone's first felt onset comes in the planned finger order and never before the prediction window opens (contact
time - 15 ms); felt - contact figures are printed.
The rendered errors are printed (figures belong to bench/bench_haptics.py, never asserted tightly)."""
import os
import subprocess
import sys
import tempfile
import unittest

import rospy
import rostest
import yaml

from dandelion.haptics import PATTERN_NAMES, Pattern
from dandelion.msg import Contact, DroneHealth, HapticsPlayed, VibrationEdge, VibromotorSpeed
from dandelion.ros import contract
from dandelion.ros.haptics_node import contact_message
from dandelion.ros.waits import Inbox, wait_for_connections, wait_for_param
from dandelion.testing.processes import stop_process_group

DRONES = ("cf1", "cf2", "cf3")
FINGERS = ("index", "middle", "ring")
TOL_S = 0.07


class HapticsSimTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.inbox = Inbox()
        cls.cv = cls.inbox.cv
        cls.firmware = rospy.get_param("~firmware", "dandelion")
        cls.patterns = rospy.get_param("~patterns", " ".join(PATTERN_NAMES)).split()
        cls.edges, cls.played, cls.health, cls.actuator = [], [], {}, {}
        cls.felt, cls.speeds = [], []
        on_felt = cls.inbox.callback(lambda msg: cls.felt.append((msg.header.stamp.to_sec(), msg.drone, msg.on)))
        on_edge = cls.inbox.callback(lambda msg: cls.edges.append((msg.header.stamp.to_sec(), msg.drone, msg.on,
                                                                    msg.freq_hz)))

        def health(msg):
            cls.health[msg.name] = msg.link_up
            cls.actuator[msg.name] = msg.vibration_actuator
        on_health = cls.inbox.callback(health)
        cls.subs = [rospy.Subscriber(contract.SIM_VIBRATION, VibrationEdge, on_edge, queue_size=1000),
                    rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, cls.inbox.callback(cls.played.append),
                                     queue_size=50),
                    rospy.Subscriber(contract.SIM_FELT, VibrationEdge, on_felt, queue_size=1000),
                    rospy.Subscriber(contract.SIM_VIBROMOTOR, VibromotorSpeed, cls.inbox.callback(cls.speeds.append),
                                     queue_size=200)]
        cls.subs += [rospy.Subscriber(f"/{d}/health", DroneHealth, on_health, queue_size=10) for d in DRONES]
        cls.pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=10)
        uris = wait_for_param("/sim_crazyflies/uris", 60)
        names = rospy.get_param("/sim_crazyflies/names")
        assert list(names) == list(DRONES), names
        # crazyflies.yaml for the driver: the sim's ports, and the finger each drone serves
        cls.tmp = tempfile.mkdtemp(prefix="haptics-sim-")
        cf_yaml = os.path.join(cls.tmp, "crazyflies.yaml")
        with open(cf_yaml, "w") as f:
            yaml.safe_dump({"crazyflies": [
                {"id": i + 1, "channel": 80, "initialPosition": [0.0, 0.3 - 0.3 * i, 0.0], "type": "default",
                 "finger": FINGERS[i], "uri": uris[i]} for i in range(3)]}, f)
        cls.log = open(os.path.join(cls.tmp, "crazyflie.log"), "w")
        node = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "nodes", "crazyflie")
        cls.cf = subprocess.Popen([sys.executable, node, "__name:=crazyflie",
                                   f"_crazyflies_yaml:={cf_yaml}", f"_toc_cache_dir:={cls.tmp}"],
                                  stdout=cls.log, stderr=subprocess.STDOUT, start_new_session=True)
        cls.addClassCleanup(cls.stop_crazyflie_node)     # runs even when setUpClass fails below
        ok = cls.inbox.wait(lambda: all(cls.health.get(d) for d in DRONES), 60)
        assert ok, f"the crazyflie node did not connect all drones: {cls.health} (log {cls.log.name})"
        wait_for_connections([cls.pub], 30)
        rospy.sleep(0.5)

    @classmethod
    def stop_crazyflie_node(cls):
        stop_process_group(cls.cf)
        cls.log.close()

    def contact(self, event, pattern=None):
        self.pub.publish(contact_message(event, pattern))

    def play(self, name):
        """BEGIN, wait for the first sweep to be played and rendered, END; (played, edges)."""
        p = Pattern.from_name(name)
        with self.cv:
            n_played, n_edges, n_felt = len(self.played), len(self.edges), len(self.felt)
        self.contact(Contact.BEGIN, p)
        with self.cv:
            self.assertTrue(self.cv.wait_for(lambda: len(self.played) > n_played, timeout=10), f"{name}: no HapticsPlayed")
            played = self.played[n_played]
        last = max(played.planned_onset_s)
        rospy.sleep(last + 0.65)         # the last finger's whole pulse (soft: 0.6 s) and the edges' way back
        self.contact(Contact.END)
        rospy.sleep(0.3)
        with self.cv:
            self.last_felt = self.felt[n_felt:]
            return played, self.edges[n_edges:]

    def test_patterns_rendered_as_planned(self):
        want_actuator = "modified" if self.firmware == "dandelion" else "stock"
        self.assertEqual(self.actuator, {d: want_actuator for d in DRONES})
        errors = []
        for name in self.patterns:
            played, edges = self.play(name)
            self.assertEqual(played.pattern, name)
            t0 = played.header.stamp.to_sec()
            planned = dict(zip(played.drones, played.planned_onset_s))
            first_on = {}
            for t, d, on, f in edges:
                if on and d not in first_on:
                    first_on[d] = (t, f)
            self.assertEqual(set(first_on), set(DRONES), f"{name}: drones that vibrated: {sorted(first_on)}")
            for d in DRONES:
                err = first_on[d][0] - (t0 + planned[d])
                errors.append(err)
                self.assertLess(abs(err), TOL_S, f"{name} {d}: rendered onset {err * 1e3:+.1f} ms off the plan")
            # onset order: a later rank renders later, by about the delay. Ranks from the design: the planned
            # (command) times of equal ranks differ by the drones' felt-latency lead (a few ms)
            design = dict(zip(DRONES, self.plan_onsets(name)))
            by_time = sorted(DRONES, key=lambda d: first_on[d][0])
            by_plan = sorted(DRONES, key=lambda d: (round(design[d], 3), by_time.index(d)))
            self.assertEqual(by_time, by_plan, f"{name}: rendered order {by_time}, planned {by_plan}")
            if self.firmware == "dandelion":
                want = {"S": 3.3, "E": 8.0, "R": 100.0}[name[0]]
                pulse_s = {"S": 0.6, "E": 0.4, "R": 0.3}[name[0]]        # config/haptics.yaml
                for d in DRONES:
                    ds = [(t, on, f) for t, dd, on, f in edges if dd == d]
                    i0 = next(i for i, (_, on, _) in enumerate(ds) if on)
                    self.assertAlmostEqual(ds[i0][2], want, delta=1e-3 * want)
                    self.assertFalse(ds[i0 + 1][1], f"{name} {d}: gating edges with the modified firmware: {ds}")
                    self.assertAlmostEqual(ds[i0 + 1][0] - ds[i0][0], pulse_s, delta=TOL_S)
                self.assertEqual(played.actuator_mode, "modified")
            elif name[0] == "S":
                half = 0.5 / 3.3
                for d in DRONES:
                    ds = [(t, on) for t, dd, on, _ in edges if dd == d]
                    i0 = next(i for i, (_, on) in enumerate(ds) if on)
                    pulse = ds[i0:i0 + 4]
                    self.assertEqual([on for _, on in pulse], [True, False, True, False], f"{name} {d}: {ds}")
                    self.assertAlmostEqual(pulse[1][0] - pulse[0][0], half, delta=TOL_S)
                    self.assertAlmostEqual(pulse[2][0] - pulse[0][0], 2 * half, delta=TOL_S)
                self.assertEqual(played.actuator_mode, "gated")
            else:
                want = 100.0 if name[0] == "R" else 8.0
                for d in DRONES:
                    self.assertAlmostEqual(first_on[d][1], want, delta=0.01 * want)
                self.assertEqual(played.actuator_mode, "firmware")
            for d in DRONES:
                ds = [on for _, dd, on, _ in edges if dd == d]
                self.assertFalse(ds[-1], f"{name} {d}: motor left on after END")
            self.check_felt(name, played, first_on)
        errors.sort()
        print(f"rendered onset error over {len(errors)} onsets: median {errors[len(errors) // 2] * 1e3:.1f} ms, "
              f"min {errors[0] * 1e3:.1f} ms, max {errors[-1] * 1e3:.1f} ms")

        with self.cv:
            speeds = list(self.speeds)
        self.assertTrue(speeds, "nothing on /sim/vibromotor")
        self.assertEqual(list(speeds[-1].drones), list(DRONES))
        self.assertEqual(speeds[-1].motor_type, "pmd_305_000")
        gaps = sorted(b - a for m in speeds for a, b in zip(m.sample_offset_s, m.sample_offset_s[1:]))
        self.assertAlmostEqual(gaps[len(gaps) // 2], 0.002, delta=2e-5)      # one sample per 500 Hz tick
        self.assertTrue(all(len(m.speed) == len(m.sample_offset_s) * 3 == len(m.amplitude_g) for m in speeds))
        self.assertGreater(max(v for m in speeds for v in m.speed), 0.5)
        print(f"felt onset - rendered onset per texture (ms): " + ", ".join(
            f"{k} median {sorted(v)[len(v) // 2] * 1e3:.0f}" for k, v in sorted(self.felt_lag.items())))

    felt_lag = {}

    def test_predicted_contacts_felt_in_order_never_before_the_window(self):
        if self.firmware != "dandelion":
            self.skipTest("predictions are timed for the modified firmware's kick")
        ahead_s = 0.2
        errs = []
        for name in ("RR", "EL", "SF"):
            p = Pattern.from_name(name)
            with self.cv:
                n_played, n_felt = len(self.played), len(self.felt)
            m = contact_message(Contact.BEGIN, p)
            m.time_to_contact_s = ahead_s
            self.pub.publish(m)
            rospy.sleep(ahead_s)
            self.pub.publish(contact_message(Contact.BEGIN, p))         # the real contact
            with self.cv:
                self.assertTrue(self.cv.wait_for(lambda: len(self.played) > n_played, timeout=10))
                played = self.played[n_played]
            rospy.sleep(1.2)
            self.contact(Contact.END)
            rospy.sleep(0.3)
            with self.cv:
                felt = self.felt[n_felt:]
            t_contact = played.header.stamp.to_sec() + ahead_s
            first = {}
            for t, d, on in felt:
                if on and d not in first:
                    first[d] = t
            self.assertEqual(set(first), set(DRONES), f"{name}: felt {felt}")
            design = {"R": 0.15, "E": 0.20, "S": 0.30}[name[0]]
            ranks = {d: round(o / design) for d, o in zip(DRONES, self.plan_onsets(name))}
            for d in DRONES:
                self.assertGreaterEqual(first[d] - t_contact - ranks[d] * design, -0.015,
                                        f"{name} {d}: felt before the prediction window")
                errs.append(first[d] - t_contact - ranks[d] * design)
            by_time = sorted(DRONES, key=lambda d: first[d])
            by_plan = sorted(DRONES, key=lambda d: (ranks[d], by_time.index(d)))
            self.assertEqual(by_time, by_plan, f"{name}: felt order {by_time}")
        errs.sort()
        print(f"predicted {ahead_s:.1f} s ahead: felt onset - (contact + planned onset) over {len(errs)}: "
              f"min {errs[0] * 1e3:+.1f} ms, median {errs[len(errs) // 2] * 1e3:+.1f} ms, max {errs[-1] * 1e3:+.1f} ms")

    @staticmethod
    def plan_onsets(name):
        """The planned onsets of the pattern (s) in drone order, from the shipped config."""
        from dandelion.haptics import load_config
        from dandelion.haptics.model import plan_pattern
        cfg = load_config(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "config",
                                       "haptics.yaml"))
        p = Pattern.from_name(name)
        plan = plan_pattern(cfg, p.texture, p.direction)
        by_drone = {o.drone: o.onset_s for o in plan.onsets}
        return [by_drone[d] for d in DRONES]

    def check_felt(self, name, played, first_on):
        felt = self.last_felt
        if self.firmware != "dandelion" and name[0] == "S":
            self.assertEqual([f for f in felt if f[2]], [], f"{name}: gated 3.3 Hz felt on stock firmware")
            return
        t0 = played.header.stamp.to_sec()
        planned = dict(zip(played.drones, played.planned_onset_s))
        first_felt = {}
        for t, d, on in felt:
            if on and d not in first_felt:
                first_felt[d] = t
        self.assertEqual(set(first_felt), set(DRONES), f"{name}: drones felt: {sorted(first_felt)} ({felt})")
        for d in DRONES:
            self.assertGreaterEqual(first_felt[d], first_on[d][0], f"{name} {d}: felt before the motor was driven")
            self.felt_lag.setdefault(name[0], []).append(first_felt[d] - first_on[d][0])
        design = dict(zip(DRONES, self.plan_onsets(name)))    # HapticsPlayed's onsets include the latency lead
        by_time = sorted(DRONES, key=lambda d: first_felt[d])
        by_plan = sorted(DRONES, key=lambda d: (round(design[d], 3), by_time.index(d)))
        self.assertEqual(by_time, by_plan, f"{name}: felt order {by_time}, planned {by_plan}")
        self.assertGreater(min(first_felt.values()), t0, f"{name}: felt before the contact")
        for d in DRONES:
            ons = [on for _, dd, on in felt if dd == d]
            self.assertFalse(ons[-1], f"{name} {d}: still felt after END")


if __name__ == "__main__":
    rospy.init_node("test_haptics_sim")
    rostest.rosrun("dandelion", "haptics_sim", HapticsSimTest)
