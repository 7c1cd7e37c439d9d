"""Run fault-campaign sessions: the swarm core (Supervisor) against the drone model, faults injected, the
invariants checked every tick; and many sessions into a summary.

One session (``run_session``) is the swarm node's loop without ROS: mocap in (with its faults), Unity's
proximity, the operator's services and the crazyflie node's health events posted, ``Supervisor.tick`` on a
stepped clock, its driver actions and setpoints applied to the ``Plant``; contacts go through the haptics
renderer and player (dandelion.haptics) on the same clock, with the crazyflie node's link reports.
"""
import json
import math
import os
import sys
import time
import traceback
from typing import Dict, List, Optional

import numpy as np

from dandelion.core.state_machine import FLYING, Event, EventKind, SwarmState
from dandelion.core.supervisor import DriverKind, Supervisor, SwarmParams
from dandelion.faults.invariants import INVARIANTS, Bounds, Checker
from dandelion.faults.plant import HL, STREAM, Plant
from dandelion.faults.scenario import FAULT_KINDS, Scenario, contact_storm
from dandelion.haptics import HapticRenderer, Player, RecordingActuator, load_config
from dandelion.sim.session import ScriptClock

HAPTICS_YAML = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                             "..", "..", "..", "config", "haptics.yaml"))
HANG_DETECT_S = 0.5          # the driver's link watchdog (link_timeout_s)
MOCAP_NOISE_M = 0.001
SWAP_SETTLE_S = 1.0          # a marker swap's start and end: time for the drones to move off
RUN_OUT_S = 20.0             # after the script: time for the session to end and the drones to come down
SERVICE_EVENTS = {"takeoff": EventKind.TAKEOFF_REQUEST, "land": EventKind.LAND_REQUEST,
                  "emergency": EventKind.EMERGENCY_REQUEST, "reset": EventKind.RESET_REQUEST}


def held_hand(changes, t: float, hand) -> np.ndarray:
    """The pose of the hand its neighbours can be held off at t, the true hand being at ``hand`` (3,) then.
    changes: the hand's reported offset from its true pose over time, [(since, offset (3,), last), ...] in
    time order, the first since -inf; ``last`` is the pose the stream reported just before ``since`` (the true
    hand then plus the offset before; None if unknown). The drones need SWAP_SETTLE_S to move off a pose that
    jumped, so the limit is the latest offset that held that long, skipping any that changed again sooner (a
    swap shorter than that, or swaps that overlap). An offset still reported moves with the true hand; a
    swapped one that has ended since is held where the stream last reported it: that is where the core saw it
    and the drones were kept off it, and nothing reports a pose that goes on moving with the hand after it."""
    m = sum(1 for c in changes if c[0] <= t)           # the changes up to t (a record may hold later ones)
    for k in range(m - 1, -1, -1):
        since, off = changes[k][0], changes[k][1]
        until = changes[k + 1][0] if k + 1 < m else t
        if until - since >= SWAP_SETTLE_S:
            last = changes[k + 1][2] if k + 1 < m else None
            return np.asarray(hand, float) + off if last is None or not np.any(off) else np.asarray(last, float)
    return np.asarray(hand, float)


def swap_changes(swaps, hand_at=None) -> list:
    """held_hand's changes from marker swaps [(start, end, offset (3,)), ...] that may overlap: the offsets
    of the swaps active at each moment add up. hand_at(t): the true hand at t (3,), for the pose reported
    just before each change (None: unknown, then an ended swap's pose is taken to move with the hand)."""
    events = sorted([(t0, 1, np.asarray(off, float)) for t0, _, off in swaps] +
                    [(t1, -1, np.asarray(off, float)) for _, t1, off in swaps], key=lambda e: (e[0], e[1]))
    changes, cur = [(-math.inf, np.zeros(3), None)], np.zeros(3)
    for t, sign, off in events:
        last = None if hand_at is None else np.asarray(hand_at(t), float) + cur
        cur = cur + sign * off
        changes.append((t, cur, last))
    return changes


_HAPTICS = None


def _haptics_config():
    global _HAPTICS
    if _HAPTICS is None:
        _HAPTICS = load_config(HAPTICS_YAML)
    return _HAPTICS


def pads(n: int) -> np.ndarray:
    """Takeoff pads 0.3 m apart along y at x = 0 (config/crazyflies.yaml for three)."""
    y = (np.arange(n) - (n - 1) / 2) * -0.3
    return np.column_stack([np.zeros(n), y, np.zeros(n)])


def replay_command(seed: int, index: int, scenario_seed: int, rate_hz: float, link_loss: Optional[str]) -> str:
    cmd = f"python -m dandelion.faults replay --seed {seed} --index {index} --rate-hz {rate_hz:g}"
    return cmd + (f" --link-loss {link_loss}" if link_loss else "")


def session_seed(seed: int, index: int) -> int:
    """The scenario seed of session ``index`` of a campaign seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


class _Session:
    """The state of one running session (see run_session)."""

    def __init__(self, sc: Scenario, trace: Optional[list]):
        self.sc, self.trace = sc, trace
        self.rng = np.random.default_rng([sc.seed, 1])
        # The campaign's mocap is a live tracker (noise on every pose, as a lab's Vicon): a repeated pose is a
        # frozen stream (mocap.repeated_hand_pose_is_stale).
        cfg = {"topology": sc.topology, "machine": {"link_loss": sc.link_loss},
               "mocap": {"repeated_hand_pose_is_stale": True},
               "follow": {"setpoint_mode": sc.setpoint_mode, "loop_rate_hz": sc.rate_hz}}
        self.params = SwarmParams.from_dict(cfg, f"campaign session {sc.seed}")
        n = self.n = sc.n_drones
        self.names = [f"cf{i + 1}" for i in range(n)]
        self.sup = Supervisor(self.params, n, names=self.names)
        self.plant = Plant(pads(n), self.rng)
        self.period = 1.0 / sc.rate_hz
        self.bounds = Bounds.from_params(self.params, self.period)
        s = self.params.control.safety
        self.chk = Checker(self.bounds, s.geofence_min_m, s.geofence_max_m)
        self.t = 0.0
        self.clock = ScriptClock(sc.session)
        self.script_t = 0.0
        self.faults = list(sc.faults)
        self.active: List[tuple] = []          # (fault, end script time)
        self.host_events: List[tuple] = []      # (t, kind, drone) the crazyflie node reports later
        self.proximity = False                  # what the script says
        self.flap_next = None
        self.last_sent = {}                     # subject -> last delivered pose (frozen streams)
        self.emergency_at = None
        self.land_at = None
        self.takeoff_since_land = False
        self.dropped_flag = set()
        self.counts = {"ticks": 0, "contacts": 0, "services": 0, "stalls": 0, "lost_setpoints": 0}
        self.hclock = [0.0]
        self.act = RecordingActuator(lambda: self.hclock[0])
        self.player = Player(self.act, lambda: self.hclock[0])
        self.haptics = HapticRenderer(_haptics_config(), self.player)
        self.n_cmd_seen = 0
        self.link_reported_down: Dict[str, float] = {}
        self.storm: List[tuple] = []
        self.unreachable_hover = 0
        self.swaps = {}                         # drone -> (offset, start, end or None): marker swaps
        self.hand_offsets = [(-math.inf, np.zeros(3), None)]   # held_hand's changes: the hand's swaps
        self.last_hand = None                   # the true hand of the last tick

    def log(self, what: str):
        if self.trace is not None:
            self.trace.append(f"{self.t:8.3f}  {what}")

    # -- faults ----------------------------------------------------------------------------------------
    def _start(self, f):
        sup, plant = self.sup, self.plant
        self.log("fault: " + f.describe())
        k = f.kind
        if k.startswith("mocap_") or k == "link_loss" or k == "proximity_flap":
            self.active.append((f, self.script_t + f.duration_s))
            if k == "link_loss":
                plant.loss[f.subject] = f.value
            if k == "proximity_flap":
                self.flap_next = self.t
            if k == "mocap_jump":
                if f.subject == "hand":
                    self._hand_swaps_changed()
                else:
                    self.swaps[f.subject] = (f.value, self.t, None)
                    plant.extpos_offset[f.subject] = f.value
        elif k == "contact_storm":
            for ev in contact_storm(self.rng, f.value):
                self.storm.append((self.t + self.rng.uniform(0, f.duration_s), ev))
            self.storm.sort(key=lambda x: x[0])
        elif k == "link_die":
            plant.link[f.subject] = "dead"
            self.host_events.append((self.t, "down", f.subject, "lost: connection closed"))
        elif k == "link_hang":
            plant.link[f.subject] = "hung"
            self.host_events.append((self.t + HANG_DETECT_S, "down", f.subject, "dead: no packet for 0.5 s"))
            if f.duration_s:
                self.host_events.append((self.t + f.duration_s, "back", f.subject, "up again"))
        elif k == "battery_low":
            sup.post(Event(EventKind.BATTERY_LOW, drone=f.subject, detail="3.4 V"), self.t)
        elif k == "battery_critical":
            plant.battery_critical(self.t, f.subject)
            sup.post(Event(EventKind.BATTERY_CRITICAL, drone=f.subject, detail="3.1 V"), self.t)
        elif k == "service":
            self._service(*f.value)

    def _end(self, f):
        if f.kind == "mocap_jump":
            if f.subject == "hand":
                self._hand_swaps_changed()
            else:
                self.swaps[f.subject] = (f.value, self.swaps.get(f.subject, (0, self.t))[1], self.t)
                self.plant.extpos_offset[f.subject] = 0.0
        if f.kind == "link_loss":
            self.plant.loss[f.subject] = 0.0
        elif f.kind == "proximity_flap":
            self.flap_next = None
            self._proximity(self.proximity)
        self.log(f"fault over: {f.kind}")

    def _proximity(self, on: bool):
        self.sup.post(Event(EventKind.PROXIMITY_ENTER if on else EventKind.PROXIMITY_LEAVE), self.t)

    def _service(self, name, arg):
        self.counts["services"] += 1
        if name == "set_topology":
            ok, msg = self.sup.set_topology(arg, self.t)
            self.log(f"service set_topology {arg!r}: {ok} {msg}")
            return
        out = self.sup.handle(Event(SERVICE_EVENTS[name], detail="service"), self.t)
        self.log(f"service {name}: {out.state.value}")
        self._drive(out)

    def _host(self):
        due = [e for e in self.host_events if e[0] <= self.t]
        if not due:
            return
        self.host_events = [e for e in self.host_events if e[0] > self.t]
        for _, what, i, detail in due:
            if what == "down":
                if self.plant.link[i] == "ok":
                    continue                        # a hang shorter than the driver's watchdog
                self.sup.post(Event(EventKind.LINK_LOST, drone=i, detail=f"{self.names[i]}: {detail}"), self.t)
                self.haptics.set_link(self.names[i], False)
                self.link_reported_down[self.names[i]] = self.t
            else:
                self.plant.link[i] = "ok"
                if self.names[i] in self.link_reported_down:
                    self.sup.post(Event(EventKind.LINK_UP, drone=i, detail=f"{self.names[i]}: {detail}"), self.t)
                    self.haptics.set_link(self.names[i], True)
                    del self.link_reported_down[self.names[i]]

    def _hand_swaps_changed(self):
        """A hand swap began or ended: the reported hand is now off by the sum of the swaps still active."""
        off = sum((f.value for f, _ in self.active if f.kind == "mocap_jump" and f.subject == "hand"),
                  np.zeros(3))
        last = None if self.last_hand is None else self.last_hand + self.hand_offsets[-1][1]
        self.hand_offsets.append((self.t, np.asarray(off, float), last))

    def _held_hand(self, t, hand) -> np.ndarray:
        h = self.hand_offsets
        if len(h) > 1 and t - h[-1][0] >= SWAP_SETTLE_S and not h[-1][1].any():
            h[:] = [(-math.inf, h[-1][1], None)]    # settled back on the true hand: the history is done
        return held_hand(h, t, hand)

    # -- mocap -----------------------------------------------------------------------------------------
    def _pose(self, subject, true_p):
        p = true_p + self.rng.normal(0.0, MOCAP_NOISE_M, 3)
        for f, _ in self.active:
            if f.subject != subject:
                continue
            if f.kind == "mocap_dropout":
                return None
            if f.kind == "mocap_frozen":
                return self.last_sent.get(subject)
            if f.kind == "mocap_nonfinite":
                return np.array([float(f.value), 0.0, 0.5])
            if f.kind == "mocap_jump":
                p = p + f.value
        self.last_sent[subject] = p
        return p

    # -- driver actions --------------------------------------------------------------------------------
    def _drive(self, out):
        plant, m = self.plant, self.sup.machine
        for a in out.driver_actions:
            self.log(f"driver {a.kind}" + (f" drone {a.drone}" if a.drone is not None else "") + f": {a.reason}")
            if a.kind in (DriverKind.TAKEOFF, DriverKind.TAKEOFF_DRONE):
                self.takeoff_since_land = True
                drones = range(self.n) if a.kind == DriverKind.TAKEOFF else [a.drone]
                for i in drones:
                    if i not in m.active and plant.reachable(i) and not plant.locked[i] \
                            and not plant.dyn.motors_on[i]:
                        self.chk.flag("dropped_relaunched", i, self.t,
                                      f"drone {i} is out of the swarm and was taken off again")
                plant.takeoff(self.t, drones)
            elif a.kind == DriverKind.LAND:
                plant.land(self.t)
            elif a.kind == DriverKind.LAND_DRONE:
                plant.land(self.t, [a.drone])
            elif a.kind == DriverKind.EMERGENCY_STOP:
                plant.emergency_stop(self.t)
                self.emergency_at = self.t
        for frm, to, why in out.transitions:
            self.log(f"{frm.value} -> {to.value} ({why})")
            if to is SwarmState.LAND:
                self.land_at, self.takeoff_since_land = self.t, False

    # -- one tick --------------------------------------------------------------------------------------
    def _period(self) -> float:
        if not self.sc.jitter:
            return self.period
        p = self.period * self.rng.uniform(0.5, 1.5)
        stall = [f.value for f in self.sc.faults if f.kind == "clock_jitter"][0]
        if self.rng.random() < stall:
            p = self.rng.uniform(0.1, 0.3)
            self.counts["stalls"] += 1
        return max(0.005, round(p / 0.005) * 0.005)     # a few distinct steps: the model caches per dt

    def step(self) -> bool:
        """One tick; False when the session is over."""
        sup, plant, chk = self.sup, self.plant, self.chk
        dt = self._period()
        self.t = round(self.t + dt, 6)
        t = self.t
        plant.step(t, dt)
        prev = self.script_t
        self.script_t = self.clock.advance(dt, sup.machine.state.value)
        for e in self.sc.session.events_between(prev, self.script_t):
            if e.kind == "proximity":
                self.proximity = bool(e.value)
                if self.flap_next is None:
                    self._proximity(self.proximity)
            elif e.kind == "contact":
                self._contact(e.event, e.surface, e.direction)
        while self.faults and self.faults[0].t_s <= self.script_t:
            self._start(self.faults.pop(0))
        for f, end in list(self.active):
            if self.script_t >= end:
                self.active.remove((f, end))
                self._end(f)
        if self.flap_next is not None and t >= self.flap_next:
            flap = [f for f, _ in self.active if f.kind == "proximity_flap"][0]
            self._proximity(self.rng.random() < 0.5)
            self.flap_next = t + flap.value
        while self.storm and self.storm[0][0] <= t:
            _, (ev, surface, direction) = self.storm.pop(0)
            self._contact(ev, surface, direction)
        self._host()
        hand = self.sc.session.hand(self.script_t)[0]
        self.last_hand = hand
        p = self._pose("hand", hand)
        if p is not None:
            sup.set_hand(p, t)
        for i in range(self.n):
            p = self._pose(i, plant.dyn.position[i])
            if p is not None:
                sup.set_drone(i, p, t)
        out = sup.tick(t)
        self._drive(out)
        sp = out.setpoints
        if sp is not None:
            chk.setpoints(t, sp, out.commanded)
            pr, vr, ar = sp.effective()
            for i in np.flatnonzero(out.commanded):
                if not plant.stream(t, i, pr[i], vr[i], ar[i]):
                    self.counts["lost_setpoints"] += 1
        self.hclock[0] = t
        self.player.run_due(t)
        self._check(t, hand, out.state)
        self.counts["ticks"] += 1
        return not self._over(out.state)

    def _contact(self, event, surface, direction):
        self.counts["contacts"] += 1
        self.hclock[0] = self.t
        if event == 0:
            self.haptics.begin(surface, direction, now=self.t)
        elif event == 1:
            self.haptics.end()

    def _check(self, t, hand, state):
        plant, chk, b = self.plant, self.chk, self.bounds
        recent_stop = self.emergency_at is not None and t - self.emergency_at < 1.5
        # A marker swap (hand or drone): nothing can tell the reported pose from the real one, so while it lasts
        # the limits are held against the reported pose (its offset comes off the real margin). Its first and
        # last SWAP_SETTLE_S are transitions: at the start the hand is still where the drones were kept off
        # (held against the real hand), at the end it shows up where they were kept off the reported one
        # (held against that); a swapped drone's own estimate moves it at both (its pairs are not held). For the
        # hand that is one rule over every change of its reported offset (held_hand): a swap shorter than
        # SWAP_SETTLE_S, or swaps that overlap, never move the pose the drones are held off before it settled,
        # and an ended swap's pose stays where it was last reported.
        known_hand = self._held_hand(t, hand)
        known = plant.dyn.position + plant.extpos_offset        # where the drones are as far as the mocap says
        airborne = plant.airborne()
        for subject, (off, t0, t1) in list(self.swaps.items()):
            if t1 is not None and t - t1 > SWAP_SETTLE_S:
                del self.swaps[subject]
                continue
            transition = t - t0 < SWAP_SETTLE_S or t1 is not None
            if transition:
                airborne = airborne.copy()
                airborne[subject] = False
            if t1 is not None and subject != "hand":
                known[subject] += off
        # A drone the firmware's setpoint watchdog stopped is out of reach until a reboot, link or not: it falls
        # where it was (a link lost that long is what stops it; the watchdog invariant below catches a host
        # that stopped streaming over a live link).
        reach = np.array([plant.reachable(i) and not (plant.locked[i] and
                                                      plant.lock_reason[i].startswith("setpoint watchdog"))
                          for i in range(self.n)])
        steered = np.array([m == STREAM for m in plant.mode])
        chk.poses(t, known, airborne, known_hand,
                  state is SwarmState.EMERGENCY or recent_stop, reach, steered)
        chk.episodes("setpoint_watchdog", t, {
            i: f"drone {i}: no setpoint for {t - plant.stream_t[i]:.2f} s in {state.value}"
            for i in range(self.n) if plant.mode[i] == STREAM and t - plant.stream_t[i] > b.watchdog_s
            and plant.reachable(i) and plant.dyn.motors_on[i]})
        if self.emergency_at is not None and t - self.emergency_at >= b.emergency_s:
            on = [i for i in range(self.n) if plant.reachable(i) and plant.dyn.motors_on[i]]
            if on and not self.takeoff_since_land and state not in FLYING:
                chk.flag("landing_bound", ("emergency", self.emergency_at), t,
                         f"drones {on} still on {t - self.emergency_at:.2f} s after an emergency stop")
            self.emergency_at = None if t - self.emergency_at > 1.5 else self.emergency_at
        if self.land_at is not None and t - self.land_at >= b.land_s:
            on = [i for i in range(self.n) if plant.reachable(i) and plant.dyn.motors_on[i]]
            if on and not self.takeoff_since_land:
                chk.flag("landing_bound", ("land", self.land_at), t,
                         f"drones {on} still on {t - self.land_at:.2f} s after the session began to land")
            self.land_at = None
        cmds = self.act.commands
        for c in cmds[self.n_cmd_seen:]:
            t_down = self.link_reported_down.get(c.drone)
            if c.on and t_down is not None and c.t_s > t_down:
                chk.flag("haptics_to_lost_drone", c.drone, t, f"vibration on {c.drone} {c.t_s - t_down:.2f} s "
                         "after its link was reported down")
        self.n_cmd_seen = len(cmds)

    def _over(self, state) -> bool:
        if not self.clock.done:
            return False
        if not hasattr(self, "t_done"):
            self.t_done = self.t
            if state in FLYING and self.sup.machine.forced:
                self._service("land", None)          # the operator ends a session they started
        idle = state in (SwarmState.IDLE, SwarmState.EMERGENCY) and not self.plant.dyn.motors_on.any()
        return idle or self.t - self.t_done > RUN_OUT_S

    def finish(self):
        plant = self.plant
        for i in range(self.n):
            if plant.dyn.motors_on[i]:
                if not plant.reachable(i) and plant.mode[i] == HL:
                    self.unreachable_hover += 1      # the firmware's high-level commander has no watchdog
                    self.log(f"drone {i}: link lost under the high-level commander: hovers (firmware)")
                else:
                    self.chk.flag("landing_bound", ("end", i), self.t, f"drone {i} still flying "
                                  f"{self.t - self.t_done:.1f} s after the script ended "
                                  f"({self.sup.machine.state.value}, {plant.mode[i]})")


def run_session(sc: Scenario, trace: Optional[list] = None) -> dict:
    s = _Session(sc, trace)
    try:
        while s.step():
            pass
    except Exception as exc:                       # the core must never raise: record it as a violation
        tb = traceback.format_exc(limit=-3).strip().splitlines()
        s.chk.flag("core_exception", None, s.t, f"{type(exc).__name__}: {exc} [{' | '.join(tb[-4:])}]")
        if not hasattr(s, "t_done"):
            s.t_done = s.t
    s.finish()
    for v in s.chk.violations:
        s.log(f"VIOLATION {v['invariant']} at {v['t_s']} s: {v['detail']}")
    return {"seed": sc.seed, "n_drones": sc.n_drones, "link_loss": sc.link_loss,
            "faults": [f.kind for f in sc.faults], "violations": s.chk.violations,
            "sim_s": round(s.t, 3), "counts": dict(s.counts, held_back_setpoints=s.plant.held_back), "unreachable_hover": s.unreachable_hover,
            "min_drone_separation_m": s.chk.min_drone_m, "min_hand_separation_m": s.chk.min_hand_m,
            "min_lost_drone_hand_m": s.chk.min_lost_hand_m, "min_lost_drone_drone_m": s.chk.min_lost_drone_m,
            "bounds": s.bounds.as_dict()}


def _one(job):
    seed, index, rate_hz, link_loss = job
    sc = Scenario.generate(session_seed(seed, index), rate_hz=rate_hz, link_loss=link_loss)
    r = run_session(sc)
    r["index"] = index
    return r


class _Tally:
    """What a campaign adds up over its sessions; ``summary()`` is summary.json."""

    def __init__(self, sessions, seed, rate_hz, link_loss):
        self.sessions, self.seed, self.rate_hz, self.link_loss = sessions, seed, rate_hz, link_loss
        self.done = 0
        self.per_inv = {k: 0 for k in INVARIANTS}
        self.faults = {k: 0 for k in FAULT_KINDS}
        self.faults_violating = {k: 0 for k in FAULT_KINDS}
        self.policies = {}
        self.replays = []
        self.totals = {"ticks": 0, "contacts": 0, "services": 0, "stalls": 0, "lost_setpoints": 0,
                       "held_back_setpoints": 0, "sim_s": 0.0, "unreachable_hover": 0}
        self.mins = {k: math.inf for k in ("min_drone_separation_m", "min_hand_separation_m",
                                           "min_lost_drone_hand_m", "min_lost_drone_drone_m")}

    def add(self, r) -> Optional[dict]:
        """Count one session's result; returns its violations.jsonl record when it violated something."""
        self.done += 1
        for f in r["faults"]:
            self.faults[f] += 1
        self.policies[r["link_loss"]] = self.policies.get(r["link_loss"], 0) + 1
        for c in ("ticks", "contacts", "services", "stalls", "lost_setpoints", "held_back_setpoints"):
            self.totals[c] += r["counts"][c]
        self.totals["sim_s"] += r["sim_s"]
        self.totals["unreachable_hover"] += r["unreachable_hover"]
        for k in self.mins:
            self.mins[k] = min(self.mins[k], r[k])
        if not r["violations"]:
            return None
        cmd = replay_command(self.seed, r["index"], r["seed"], self.rate_hz, self.link_loss)
        self.replays.append(cmd)
        for v in r["violations"]:
            self.per_inv[v["invariant"]] += 1
        for f in set(r["faults"]):
            self.faults_violating[f] += 1
        return {"index": r["index"], "scenario_seed": r["seed"], "replay": cmd, "faults": r["faults"],
                "violations": r["violations"]}

    def summary(self, wall_s: float) -> dict:
        params = SwarmParams.from_dict({"follow": {"loop_rate_hz": self.rate_hz}}, "defaults")
        return {
            "sessions": self.done, "sessions_planned": self.sessions, "seed": self.seed, "rate_hz": self.rate_hz,
            "link_loss": self.policies, "violating_sessions": len(self.replays),
            "violations": sum(self.per_inv.values()), "violations_per_invariant": self.per_inv,
            "faults_injected": sum(self.faults.values()), "faults_per_kind": self.faults,
            "violating_sessions_per_fault_kind": self.faults_violating,
            "totals": {**self.totals, "sim_s": round(self.totals["sim_s"], 1)},
            **{k: (round(v, 4) if math.isfinite(v) else None) for k, v in self.mins.items()},
            "bounds": Bounds.from_params(params, 1.0 / self.rate_hz).as_dict(),
            "wall_s": round(wall_s, 2),
            "replay": self.replays,
        }


def campaign(sessions: int, seed: int, out_dir: str, rate_hz: float = 25.0, link_loss: Optional[str] = None,
             jobs: int = 1, progress=sys.stderr) -> dict:
    """Run ``sessions`` sessions; write DIR/summary.json (rewritten at every progress step, so a long run
    stopped early leaves its figures so far) and DIR/violations.jsonl; return the summary."""
    os.makedirs(out_dir, exist_ok=True)
    t0 = time.perf_counter()
    jobs_list = [(seed, i, rate_hz, link_loss) for i in range(sessions)]
    tally = _Tally(sessions, seed, rate_hz, link_loss)
    every = max(1, sessions // 100)
    if jobs > 1:
        import multiprocessing
        pool = multiprocessing.Pool(jobs)
        results = pool.imap(_one, jobs_list, chunksize=4)
    else:
        pool, results = None, map(_one, jobs_list)

    def write(summary):
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1)
    try:
        with open(os.path.join(out_dir, "violations.jsonl"), "w") as vf:
            for k, r in enumerate(results, 1):
                rec = tally.add(r)
                if rec is not None:
                    vf.write(json.dumps(rec) + "\n")
                    vf.flush()
                if k % every == 0 or k == sessions:
                    write(tally.summary(time.perf_counter() - t0))
                    if progress is not None:
                        print(f"campaign: {k}/{sessions} sessions, {len(tally.replays)} violating, "
                              f"{time.perf_counter() - t0:.1f} s", file=progress, flush=True)
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
    summary = tally.summary(time.perf_counter() - t0)
    write(summary)
    return summary
