"""The swarm loop without ROS (dandelion.core.supervisor): a whole scripted session against the shared drone
model (dandelion.core.dynamics), faster than real time, plus the safety paths and the config validation.

The drones' high-level commander (takeoff/land, which the crazyflie node and the firmware do in the real
stack) is emulated here by ``Plant``: the firmware's 7th-order takeoff/land polynomial to a height, then
motors off at the end of a land. The rostests (tests/ros/) run the same loop through ROS, cflib and the
software Crazyflies."""
from dataclasses import replace
import math

import numpy as np
import pytest

from dandelion.config import ConfigError
from dandelion.core.dynamics import DroneDynamics, DroneModelParams
from dandelion.core.setpoint import SetpointMode, Setpoints
from dandelion.core.state_machine import Event, EventKind, SwarmState
from dandelion.core.supervisor import DriverKind, Supervisor, SwarmParams
from dandelion.sim.session import ScriptClock, build

START = np.array([[0.0, 0.3, 0.0], [0.0, 0.0, 0.0], [0.0, -0.3, 0.0]])   # config/crazyflies.yaml
DT = 0.01
NOISE_M = 1e-4      # a live tracker's noise, where a test feeds it (a pose repeated bit for bit can be stale)


def poly7(tau):
    tau = min(max(tau, 0.0), 1.0)
    return 35 * tau ** 4 - 84 * tau ** 5 + 70 * tau ** 6 - 20 * tau ** 7


class Plant:
    """N drones (DroneDynamics) with a minimal high-level commander: takeoff/land along the firmware's
    polynomial, streamed setpoints override it, a land ends with the motors off."""

    def __init__(self, start, height_m=0.5, takeoff_s=2.0, land_s=2.5, seed=1):
        # 5 ms substeps (the model default is 2 ms): the same closed loop, 2.5x cheaper for a unit test.
        self.dyn = DroneDynamics(start, DroneModelParams(max_substep_s=0.005), seed=seed)
        self.n = self.dyn.n
        self.height_m, self.takeoff_s, self.land_s = height_m, takeoff_s, land_s
        self.plan = [None] * self.n         # (t0, from (3,), to (3,), duration, motors_off_at_end)
        self.ref = self.dyn.position.copy()
        self.vref = np.zeros((self.n, 3))
        self.aff = np.zeros((self.n, 3))
        self.link = np.ones(self.n, bool)
        self.motors_off_at = {}             # drone -> time its firmware's setpoint watchdog stops it (link lost)

    def takeoff(self, now, idx=None):
        for i in (range(self.n) if idx is None else [idx]):
            if self.link[i]:
                p = self.dyn.position[i]
                self.plan[i] = (now, p.copy(), np.array([p[0], p[1], self.height_m]), self.takeoff_s, False)
                self.dyn.motors_on[i] = True

    def land(self, now, idx=None):
        for i in (range(self.n) if idx is None else [idx]):
            if self.link[i] and self.dyn.motors_on[i]:
                p = self.ref[i]
                self.plan[i] = (now, p.copy(), np.array([p[0], p[1], 0.0]), self.land_s, True)

    def stop(self):
        self.dyn.motors_on[:] = False
        self.plan = [None] * self.n

    def stream(self, i, sp, k):
        if not self.link[i] or not self.dyn.motors_on[i]:
            return
        self.plan[i] = None
        p, v, a = sp.effective()
        self.ref[i], self.vref[i], self.aff[i] = p[k], v[k], a[k]

    def step(self, now):
        for i, t_off in list(self.motors_off_at.items()):
            if now >= t_off:
                self.dyn.motors_on[i] = False
                del self.motors_off_at[i]
        for i, pl in enumerate(self.plan):
            if pl is None:
                continue
            t0, a, b, dur, off = pl
            s = poly7((now - t0) / dur)
            self.ref[i], self.vref[i], self.aff[i] = a + (b - a) * s, 0.0, 0.0
            if off and now - t0 >= dur:
                self.dyn.motors_on[i] = False
                self.plan[i] = None
        self.dyn.step(DT, self.ref, self.vref, self.aff)


def carry_out(actions, plant, t, log=None):
    """Do what the driver actions ask of the plant (the crazyflie node's services); log: (t, action) appended."""
    for a in actions:
        if log is not None:
            log.append((t, a))
        if a.kind == DriverKind.TAKEOFF:
            plant.takeoff(t)
        elif a.kind == DriverKind.TAKEOFF_DRONE:
            plant.takeoff(t, a.drone)
        elif a.kind == DriverKind.LAND:
            plant.land(t)
        elif a.kind == DriverKind.LAND_DRONE:
            plant.land(t, a.drone)
        elif a.kind == DriverKind.EMERGENCY_STOP:
            plant.stop()
        elif a.kind == DriverKind.EMERGENCY_DRONE:
            plant.dyn.motors_on[a.drone] = False
            plant.plan[a.drone] = None


def run_session(script="short", topology="star", overrides=None, faults=None, t_max=120.0, mode="full_state",
                until_idle=False):
    """The scripted session, stepped at DT; it ends at t_max or, once the script is done (with until_idle: at
    once), when the swarm is back in IDLE."""
    cfg = {"topology": topology, "follow": {"setpoint_mode": mode}}
    cfg.update(overrides or {})
    params = SwarmParams.from_dict(cfg, "test")
    sup = Supervisor(params, 3, now_s=0.0)
    plant = Plant(START)
    session = build(script)
    clock = ScriptClock(session)
    t, script_t = 0.0, 0.0
    log = {"states": [SwarmState.IDLE], "t": [], "hand": [], "drones": [], "state": [], "error": [],
           "min_dd": [], "min_dh": [], "actions": [], "commanded": []}
    faults = faults or {}
    while t < t_max:
        t = round(t + DT, 6)
        prev = script_t
        script_t = clock.advance(DT, sup.machine.state.value)
        for e in session.events_between(prev, script_t):
            if e.kind == "proximity":
                sup.post(Event(EventKind.PROXIMITY_ENTER if e.value else EventKind.PROXIMITY_LEAVE), t)
        hp, _ = session.hand(script_t)
        if session.hand_visible(script_t):
            sup.set_hand(hp, t)
        for i in range(3):
            if i == 0 and t >= faults.get("drone_gone_at", math.inf):
                continue
            if "nan_drone_at" in faults and abs(t - faults["nan_drone_at"]) < DT / 2 and i == 0:
                assert not sup.set_drone(i, [np.nan, 0, 0], t)
                continue
            sup.set_drone(i, plant.dyn.position[i].copy(), t)
        if "fault" in faults and faults["fault"][0](sup, t):
            faults["fault"][1](sup, plant, t)
            faults.pop("fault")
        out = sup.tick(t)
        carry_out(out.driver_actions, plant, t, log["actions"])
        if out.setpoints is not None:
            assert np.all(np.isfinite(out.setpoints.position[out.commanded]))
            for i in np.flatnonzero(out.commanded):
                plant.stream(i, out.setpoints, i)
        plant.step(t)
        if out.state is not log["states"][-1]:
            log["states"].append(out.state)
        log["t"].append(t); log["hand"].append(hp); log["drones"].append(plant.dyn.position.copy())
        log["state"].append(out.state); log["error"].append(out.error); log["commanded"].append(out.commanded)
        log["min_dd"].append(out.min_drone_separation_m); log["min_dh"].append(out.min_hand_separation_m)
        if (clock.done or until_idle) and out.state is SwarmState.IDLE and len(log["states"]) > 1:
            break
    for k in ("hand", "drones", "error", "min_dd", "min_dh"):
        log[k] = np.array(log[k])
    log["plant"], log["sup"], log["clock"] = plant, sup, clock
    return log


@pytest.fixture(scope="module")
def star_session():
    return run_session()


def test_session_goes_through_every_phase_and_ends_landed(star_session):
    log = star_session
    S = SwarmState
    assert log["states"] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND, S.IDLE]
    assert not log["clock"].timed_out
    plant = log["plant"]
    assert not plant.dyn.motors_on.any() and np.all(plant.dyn.position[:, 2] < 0.02)
    kinds = [a.kind for _, a in log["actions"]]
    assert kinds == [DriverKind.TAKEOFF, DriverKind.LAND]


def test_session_keeps_the_separations(star_session):
    log = star_session
    sp = log["sup"].params.control.safety
    flying = np.array([s in (SwarmState.APPROACH, SwarmState.FOLLOW) for s in log["state"]])
    # Measured (not setpoint) distances: the safety filter acts on setpoints, the drones lag them and
    # jitter by ~1 cm, so allow 3 cm below the configured minima.
    assert np.nanmin(log["min_dd"][flying]) > sp.min_drone_separation_m - 0.03
    assert np.nanmin(log["min_dh"]) > sp.min_hand_separation_m - 0.03


def tracking_bound_m(params, v_hand_m_s, move_m):
    """Steady-state lag of a star link in full-state mode: K_v/K seconds behind a hand moving at v
    (docs/control.md), so the error is at most v·K_v/K, and never more than one whole move (the hand stops after
    each); plus ~3σ of hover jitter (1 cm) and the approach tolerance the follow starts from."""
    imp = params.control.impedance
    lag_s = imp.velocity_gain_ns_m / imp.stiffness_n_m
    return min(v_hand_m_s * lag_s, move_m) + 0.03 + params.approach_arrive_tol_m


def test_tracking_error_is_bounded_by_the_link_lag(star_session):
    log = star_session
    follow = np.array([s is SwarmState.FOLLOW for s in log["state"]])
    err = np.linalg.norm(log["error"][follow], axis=2)
    bound = tracking_bound_m(log["sup"].params, 0.2, 0.12)
    assert err.max() < bound, (err.max(), bound)
    # ... and the drones do follow: at rest between moves the error falls well below the bound.
    assert np.median(err) < bound / 2


@pytest.mark.parametrize("topology", ["ring", "tree", "apf", "rigid"])
def test_every_topology_flies_the_session(topology):
    log = run_session(topology=topology)
    assert log["states"][-1] is SwarmState.IDLE and SwarmState.FOLLOW in log["states"]
    assert not log["plant"].dyn.motors_on.any()


def test_a_land_with_the_hand_below_moves_clear_of_it_first():
    """Land requested mid-follow, the hand right below the drones: they move out of the hand's column
    (land.clear_radius_m) before the high-level commander takes them straight down."""
    def when(sup, t):
        return sup.machine.state is SwarmState.FOLLOW and t - sup.machine.since_s > 2.0

    def do(sup, plant, t):
        sup.post(Event(EventKind.LAND_REQUEST), t)
    log = run_session(script="hold", faults={"fault": (when, do)}, t_max=60.0, until_idle=True)
    S = SwarmState
    assert log["states"][:5] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND]
    land = np.array([s is S.LAND for s in log["state"]])
    d, h = log["drones"][land], log["hand"][land]
    r = log["sup"].params.land_clear_radius_m
    low = d[:, :, 2] < h[:, None, 2] + 0.1          # at or below the hand's height while landing ...
    horiz = np.linalg.norm(d[:, :, :2] - h[:, None, :2], axis=2)
    assert low.any() and np.all(horiz[low] > r - 0.03)   # ... only outside its column
    assert np.nanmin(log["min_dh"][land]) > log["sup"].params.control.safety.min_hand_separation_m
    t_land = [t for t, a in log["actions"] if a.kind == DriverKind.LAND][0]
    t_enter = log["t"][int(np.argmax(land))]
    assert 0.1 < t_land - t_enter <= log["sup"].params.land_clear_timeout_s + 0.02
    # Without the clearing (radius 0) the land starts at once and the middle drone (offset 0.2 m ahead of the
    # hand's centre, ~0.1 m beyond the fingertips) comes down past the hand far closer.
    log0 = run_session(script="hold", faults={"fault": (when, do)}, t_max=60.0, until_idle=True,
                       overrides={"land": {"clear_radius_m": 0.0}})
    land0 = np.array([s is S.LAND for s in log0["state"]])
    assert np.nanmin(log["min_dh"][land]) > np.nanmin(log0["min_dh"][land0]) + 0.1


def test_set_topology_at_run_time_and_refusal():
    params = SwarmParams.from_dict({}, "test")
    sup = Supervisor(params, 3)
    ok, msg = sup.set_topology("ring", 0.0)
    assert ok and sup.topology == "ring" and sup.follow.name == "ring"
    ok, msg = sup.set_topology("pentagram", 0.0)
    assert not ok and "pentagram" in msg and sup.topology == "ring"


def test_hand_mocap_lost_mid_follow_holds_then_lands():
    log = run_session(script="hand_dropout")
    S = SwarmState
    assert log["states"] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.HOLD, S.LAND, S.IDLE]
    # While holding, the drones stay where they were (no one chases a hand nobody sees).
    hold = np.array([s is S.HOLD for s in log["state"]])
    d = log["drones"][hold]
    assert np.max(np.linalg.norm(d - d[0], axis=2)) < 0.1
    assert not log["plant"].dyn.motors_on.any()


def test_battery_critical_lands_that_drone_and_the_others_follow_on():
    def when(sup, t):
        return sup.machine.state is SwarmState.FOLLOW and t - sup.machine.since_s > 1.0

    def do(sup, plant, t):
        sup.post(Event(EventKind.BATTERY_CRITICAL, drone=2, detail="3.0 V"), t)
    log = run_session(faults={"fault": (when, do)})
    acts = [a for _, a in log["actions"]]
    assert [a.kind for a in acts] == [DriverKind.TAKEOFF, DriverKind.LAND_DRONE, DriverKind.LAND]
    assert acts[1].drone == 2
    assert log["states"][-1] is SwarmState.IDLE and not log["plant"].dyn.motors_on.any()


def test_a_drone_landing_alone_moves_clear_of_the_hand_first():
    """Found by the fault campaign: a drone landing alone (battery critical) came straight down past the
    fingers (0.14 m from the hand). It is now streamed out of the hand's column first, then landed."""
    def when(sup, t):
        return sup.machine.state is SwarmState.FOLLOW and t - sup.machine.since_s > 1.0

    at = []

    def do(sup, plant, t):
        at.append(t)
        sup.post(Event(EventKind.BATTERY_CRITICAL, drone=1, detail="3.0 V"), t)
    log = run_session(faults={"fault": (when, do)})
    acts = [(t, a) for t, a in log["actions"] if a.kind == DriverKind.LAND_DRONE]
    assert len(acts) == 1 and acts[0][1].drone == 1
    assert acts[0][0] - at[0] > 0.3                                    # streamed out first, then landed
    t = np.array(log["t"])
    i0 = int(np.searchsorted(t, at[0]))
    i1 = int(np.searchsorted(t, acts[0][0]))
    moved = log["drones"][i1][1, :2] - log["drones"][i0][1, :2]
    away = log["drones"][i0][1, :2] - log["hand"][i0][:2]
    assert np.dot(moved, away / np.linalg.norm(away)) > 0.1           # out of the hand's column, radially
    after = t > acts[0][0]
    dh = np.linalg.norm(log["drones"][after][:, 1] - log["hand"][after], axis=1)
    assert dh.min() > 0.2


def test_with_one_drone_s_mocap_gone_the_others_still_move_clear_before_landing():
    """Found by the fault campaign: one stale drone made the land skip moving clear of the hand for all of
    them, and the middle drone came straight down 0.148 m from the hand. Only the stale one holds now."""
    log = run_session(faults={"drone_gone_at": 24.0}, script="hold", t_max=60.0, until_idle=True)
    S = SwarmState
    assert log["states"][:6] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.HOLD, S.LAND]
    st = np.array([s is S.LAND for s in log["state"]])
    d, h = log["drones"][st][:, 1], log["hand"][st]
    below = d[:, 2] < h[:, 2] + 0.1                      # drone 1 (middle) coming down past the hand's height
    assert below.any()
    assert np.linalg.norm(d[below][0, :2] - h[below][0, :2]) > 0.3
    assert np.linalg.norm(d - h, axis=1).min() > 0.2


def test_a_drone_sitting_the_session_out_is_not_taken_off():
    """Found by the fault campaign: the takeoff went to the crazyflie node's swarm-wide service, which takes
    off every drone, also one that sits the session out with a spent battery."""
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    sup.set_hand([-0.5, 0.0, 0.7], 0.0)
    for i, p in enumerate(START):
        sup.set_drone(i, p, 0.0)
    sup.post(Event(EventKind.BATTERY_CRITICAL, drone=1, detail="3.0 V"), 0.0)
    sup.tick(0.0)
    out = sup.handle(Event(EventKind.TAKEOFF_REQUEST), 0.01)
    assert [(a.kind, a.drone) for a in out.driver_actions] == [(DriverKind.TAKEOFF_DRONE, 0),
                                                                (DriverKind.TAKEOFF_DRONE, 2)]
    full = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    assert [a.kind for a in full.handle(Event(EventKind.TAKEOFF_REQUEST), 0.0).driver_actions] == \
        [DriverKind.TAKEOFF]


def test_a_drone_sitting_out_does_not_pull_the_follow_formation_toward_the_floor():
    """Found by the fault campaign (seed 1: 1321): the tree's hub (D2) sat the session out on the ground and
    the follow controller started its reference where that drone was, on the floor; the others hang from it,
    so their setpoints were dragged down and sideways at up to 0.4 m/s and a drone, lagging, came 0.143 m
    from the hand. A drone out of the swarm now starts at its formation point: in the first 2 s of FOLLOW the
    flying drones stay within 0.2 m of theirs (0.48 m before)."""
    def sit_out(sup, plant, t):
        sup.post(Event(EventKind.BATTERY_CRITICAL, drone=1, detail="3.0 V"), t)
    log = run_session(topology="tree", faults={"fault": (lambda sup, t: t >= 0.05, sit_out)}, t_max=40.0)
    follow = np.array([s is SwarmState.FOLLOW for s in log["state"]])
    assert follow.any() and np.allclose(log["drones"][follow][:, 1], START[1])   # the hub stayed down
    first = np.argmax(follow)
    err = np.linalg.norm(log["error"][first:first + int(2.0 / DT)][:, [0, 2]], axis=2)
    assert err.max() < 0.2, err.max()


def _three_on_the_ground():
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    sup.set_hand([-0.5, 0.0, 0.7], 0.0)
    for i, p in enumerate(START):
        sup.set_drone(i, p, 0.0)
    return sup


def takeoffs(out):
    return [(a.kind, a.drone) for a in out.driver_actions if a.kind in (DriverKind.TAKEOFF, DriverKind.TAKEOFF_DRONE)]


def test_a_battery_going_critical_in_the_proximity_tick_keeps_its_drone_down():
    """Found by the fault campaign: the proximity came first in the tick's queue, so the takeoff went out for
    every drone before the critical battery took drone 1 out of the swarm. Health is applied first."""
    sup = _three_on_the_ground()
    sup.post(Event(EventKind.PROXIMITY_ENTER), 0.0)
    sup.post(Event(EventKind.BATTERY_CRITICAL, drone=1, detail="3.0 V"), 0.0)
    assert takeoffs(sup.tick(0.0)) == [(DriverKind.TAKEOFF_DRONE, 0), (DriverKind.TAKEOFF_DRONE, 2)]
    # a service call acts on a health event still queued for the next tick
    sup = _three_on_the_ground()
    sup.post(Event(EventKind.LINK_LOST, drone=2, detail="radio"), 0.0)
    assert takeoffs(sup.handle(Event(EventKind.TAKEOFF_REQUEST), 0.0)) == [(DriverKind.TAKEOFF_DRONE, 0),
                                                                           (DriverKind.TAKEOFF_DRONE, 1)]
    # and other queued events wait for the tick, in the order they came
    sup = _three_on_the_ground()
    sup.post(Event(EventKind.PROXIMITY_ENTER), 0.0)
    sup.post(Event(EventKind.PROXIMITY_LEAVE), 0.0)
    sup.handle(Event(EventKind.RESET_REQUEST), 0.0)
    assert [e.kind for e, _ in sup._pending] == [EventKind.PROXIMITY_ENTER, EventKind.PROXIMITY_LEAVE]


def test_link_lost_lands_the_swarm():
    def when(sup, t):
        return sup.machine.state is SwarmState.FOLLOW and t - sup.machine.since_s > 1.0

    def do(sup, plant, t):
        plant.link[1] = False
        sup.post(Event(EventKind.LINK_LOST, drone=1), t)
    log = run_session(faults={"fault": (when, do)}, t_max=60.0, until_idle=True)
    S = SwarmState
    assert log["states"][:5] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND]


def test_link_lost_with_land_drone_drops_that_drone_and_the_session_goes_on():
    lost_at = []

    def when(sup, t):
        return sup.machine.state is SwarmState.FOLLOW and t - sup.machine.since_s > 1.0

    def do(sup, plant, t):
        plant.link[1] = False
        plant.motors_off_at[1] = t + 2.0          # the firmware: no setpoint for 2 s, motors off
        lost_at.append(t)
        sup.post(Event(EventKind.LINK_LOST, drone=1), t)
    log = run_session(faults={"fault": (when, do)}, overrides={"machine": {"link_loss": "land_drone"}})
    S = SwarmState
    assert log["states"] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND, S.IDLE]
    acts = [a for _, a in log["actions"]]
    assert [a.kind for a in acts] == [DriverKind.TAKEOFF, DriverKind.LAND_DRONE, DriverKind.LAND]
    assert acts[1].drone == 1 and "link lost" in acts[1].reason
    t = np.array(log["t"])
    cmd = np.array(log["commanded"])
    after = (t > lost_at[0]) & (np.array([s is S.FOLLOW for s in log["state"]]))
    assert after.sum() > 500                                  # the session went on for seconds
    assert not cmd[after, 1].any() and cmd[after][:, [0, 2]].all()


def test_drones_out_of_the_swarm_are_obstacles_for_the_others():
    """Found by the fault campaign: the setpoint rows of dropped drones were the controller's phantoms, so
    the others flew into a lost drone drifting where it really was."""
    params = SwarmParams.from_dict({}, "test")
    sup = Supervisor(params, 3, now_s=0.0)
    sup.machine = replace(sup.machine, active=frozenset({0, 2}))
    sp = Setpoints(np.array([[0.0, 0.3, 1.0], [0.0, 0.0, 1.0], [0.0, -0.3, 1.0]]))
    pos = np.array([[0.0, 0.3, 1.0], [0.0, 0.28, 1.0], [0.0, -0.3, 0.01]])   # drone 1 drifted under drone 0
    out, fixed = sup._with_obstacles(sp, pos, np.array([0, 2]))
    assert fixed.tolist() == [False, True, False] and np.allclose(out.position[1], pos[1])
    filtered, _ = sup.safety.apply(out, pos, None, 0.01, fixed)
    assert np.linalg.norm(filtered.position[0] - pos[1]) >= params.control.safety.min_drone_separation_m - 1e-9
    pos[1, 2] = 0.01                                                          # on the floor: no obstacle
    assert sup._with_obstacles(sp, pos, np.array([0, 2]))[1] is None


def test_link_loss_policy_in_the_config():
    assert SwarmParams.from_dict({}, "swarm.yaml").machine.link_loss == "land_swarm"
    p = SwarmParams.from_dict({"machine": {"link_loss": "land_drone"}}, "swarm.yaml")
    assert p.machine.link_loss == "land_drone"
    with pytest.raises(ConfigError, match="machine.link_loss: must be one of land_swarm, land_drone"):
        SwarmParams.from_dict({"machine": {"link_loss": "land"}}, "swarm.yaml")


def test_emergency_stops_the_motors():
    def when(sup, t):
        return sup.machine.state is SwarmState.APPROACH

    def do(sup, plant, t):
        sup.post(Event(EventKind.EMERGENCY_REQUEST), t)
    log = run_session(faults={"fault": (when, do)}, t_max=15.0)
    assert log["states"][-1] is SwarmState.EMERGENCY
    assert [a.kind for _, a in log["actions"]] == [DriverKind.TAKEOFF, DriverKind.EMERGENCY_STOP]
    assert not log["plant"].dyn.motors_on.any()


def test_a_nan_pose_is_refused_and_changes_nothing():
    log = run_session(faults={"nan_drone_at": 20.0})
    assert log["states"] == [SwarmState.IDLE, SwarmState.TAKEOFF, SwarmState.APPROACH, SwarmState.FOLLOW,
                             SwarmState.LAND, SwarmState.IDLE]


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="mocap.timeout_s"):
        SwarmParams.from_dict({"mocap": {"timeout_s": -1}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="machine.grace_s"):
        SwarmParams.from_dict({"machine": {"grace_s": "long"}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="unknown key"):
        SwarmParams.from_dict({"mocapp": {}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="driver.land_service"):
        SwarmParams.from_dict({"driver": {"land_service": "land"}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="impedance.mass_kg"):
        SwarmParams.from_dict({"impedance": {"mass_kg": 0}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="mocap.timeout_s"):
        SwarmParams.from_dict({"mocap": {"timeout_s": 0.001}}, "swarm.yaml")


def test_unknown_topology_in_config_is_refused_when_the_supervisor_is_built():
    params = SwarmParams.from_dict({"topology": "pentagram"}, "swarm.yaml")
    with pytest.raises(ValueError, match="pentagram"):
        Supervisor(params, 3)


def test_driver_names_are_overrides_only_and_health_is_not_configurable():
    """The core keeps no copy of the ROS names: an empty driver section means the contract's (filled in by the
    swarm node); only the services may be overridden, never the health topic."""
    assert SwarmParams.from_dict({}, "t.yaml").driver == {}
    p = SwarmParams.from_dict({"driver": {"land_service": "/other/land"}}, "t.yaml")
    assert p.driver == {"land_service": "/other/land"}
    with pytest.raises(ConfigError, match=r"t.yaml.*driver.drone_health_topic: is no longer configurable.*delete"):
        SwarmParams.from_dict({"driver": {"drone_health_topic": "/{name}/health"}}, "t.yaml")


def test_old_unit_spellings_of_swarm_keys_still_read_with_a_deprecation():
    import warnings
    from dandelion.config import ConfigError
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = SwarmParams.from_dict({"takeoff": {"settle_speed_mps": 0.2}, "land": {"clear_speed_mps": 0.4}}, "lab.yaml")
    assert (p.takeoff_settle_speed_m_s, p.land_clear_speed_m_s) == (0.2, 0.4)
    texts = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    assert "lab.yaml: takeoff.settle_speed_mps is deprecated, use takeoff.settle_speed_m_s" in texts
    assert "lab.yaml: land.clear_speed_mps is deprecated, use land.clear_speed_m_s" in texts
    with pytest.raises(ConfigError, match="takeoff.settle_speed_mps: is the old spelling of takeoff.settle_speed_m_s"):
        SwarmParams.from_dict({"takeoff": {"settle_speed_mps": 0.2, "settle_speed_m_s": 0.1}}, "lab.yaml")


def _feed(sup, t, hand, drones, rng):
    """One mocap sample of the hand and every drone (with a little noise, as a live tracker gives), one tick."""
    sup.set_hand(np.asarray(hand, float) + rng.normal(0.0, NOISE_M, 3), t)
    for i, p in enumerate(drones):
        sup.set_drone(i, np.asarray(p, float) + rng.normal(0.0, NOISE_M, 3), t)
    return sup.tick(t)


def test_the_land_moves_clear_of_the_hand_where_it_is_now():
    """Found by the fault campaign: the targets of the move clear of the hand were chosen against the hand's
    pose when the land began. It was a marker swap 0.31 m off; the swap ended, the real hand was under a
    drone, and the land went on: 0.132 m from the hand. The targets now follow the hand as it is."""
    rng = np.random.default_rng(3)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    sup.machine = replace(sup.machine, state=SwarmState.HOLD)
    drones = np.array([[-0.5, 0.3, 0.9], [-0.5, 0.0, 0.9], [-0.5, -0.3, 0.9]])
    real, swapped = np.array([-0.5, 0.0, 0.7]), np.array([-0.5, 0.45, 0.7])
    _feed(sup, 0.0, swapped, drones, rng)
    sup.post(Event(EventKind.LAND_REQUEST), 0.0)
    t, landed_at = 0.0, None
    while landed_at is None and t < 5.0:
        t = round(t + 0.04, 6)
        out = _feed(sup, t, real if t > 0.2 else swapped, drones, rng)     # the swap ends at 0.2 s
        if out.setpoints is not None:
            drones = np.where(out.commanded[:, None], out.setpoints.position, drones)   # perfect tracking
        if any(a.kind == DriverKind.LAND for a in out.driver_actions):
            landed_at = drones.copy()
    assert landed_at is not None
    r = sup.params.land_clear_radius_m
    assert np.linalg.norm(landed_at[:, :2] - real[:2], axis=1).min() > r - 0.04
    assert np.linalg.norm(landed_at[1, :2] - real[:2]) > r - 0.04      # the drone that was right above it


def test_no_takeoff_while_a_drone_s_pose_on_the_ground_jumped():
    """Found by the fault campaign: a marker swap of a drone on the ground (its pose 0.41 m off, passed on to
    the drone as its position) and the takeoff flew it to correct its estimate, 0.066 m from its neighbour.
    Now that drone counts as stale: the takeoff waits, naming it, until its pose is back where it rests."""
    rng = np.random.default_rng(4)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    hand = [-0.5, 0.0, 0.7]
    t = 0.0
    for _ in range(10):
        t = round(t + 0.04, 6)
        assert not _feed(sup, t, hand, START, rng).log
    swapped = START.copy()
    swapped[2] += [-0.069, -0.385, 0.107]
    t = round(t + 0.04, 6)
    out = _feed(sup, t, hand, swapped, rng)
    assert any("drone 2: its pose jumped 0.41 m" in line for line in out.log)
    out = sup.handle(Event(EventKind.TAKEOFF_REQUEST), t)
    assert not out.driver_actions and not out.transitions and "mocap is stale" in out.log[0]
    sup.post(Event(EventKind.PROXIMITY_ENTER), t)
    for _ in range(25):                                   # a second more: the swap goes on, nothing takes off
        t = round(t + 0.04, 6)
        out = _feed(sup, t, hand, swapped, rng)
        assert not out.driver_actions and out.state is SwarmState.IDLE
    t = round(t + 0.04, 6)
    out = _feed(sup, t, hand, START, rng)                  # the swap ends: the pose is back
    assert [a.kind for a in out.driver_actions] == [DriverKind.TAKEOFF]
    assert any("drone 2: its pose is back" in line for line in out.log)
    # A drone pushed on its pad (a few centimetres, in small steps) is followed, not taken for a swap.
    sup2 = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    for k in range(40):
        moved = START.copy()
        moved[0, 0] += 0.005 * k
        assert not _feed(sup2, round(0.04 * (k + 1), 6), hand, moved, rng).log
    assert sup2.mocap_ok


def test_no_takeoff_while_the_hand_is_over_a_drone_on_the_ground():
    """Found by the fault campaign (seed 1: 2047): a session ended with the drones landed clear of the hand,
    the hand then moved over one of them, and the next session's takeoff (the high-level commander, straight
    up) flew that drone up 0.130 m from the hand. A hand within land.clear_radius_m − 0.05 m of a resting
    drone's column now counts as that drone's mocap being stale: no takeoff, the log names the drone; the
    session starts once the hand has moved off."""
    rng = np.random.default_rng(6)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    over = START[2] + [-0.10, -0.08, 0.55]                 # 0.13 m off drone 3's column, 0.55 m up
    t = round(0.04, 6)
    out = _feed(sup, t, over, START, rng)
    assert any("drone 2: the hand is over it (0.13 m off its column)" in line for line in out.log)
    assert not sup.mocap_ok
    out = sup.handle(Event(EventKind.TAKEOFF_REQUEST), t)
    assert not out.driver_actions and "mocap is stale" in out.log[0]
    sup.post(Event(EventKind.PROXIMITY_ENTER), t)
    for _ in range(25):                                   # a second more: the hand stays, nothing takes off
        t = round(t + 0.04, 6)
        out = _feed(sup, t, over, START, rng)
        assert not out.driver_actions and out.state is SwarmState.IDLE
    logs, took_off_at = [], None
    for k in range(1, 11):                                # the hand moves off in -x at 1 m/s
        t = round(t + 0.04, 6)
        out = _feed(sup, t, over + [-0.04 * k, 0.0, 0.0], START, rng)
        logs += out.log
        if out.driver_actions:
            took_off_at = k
            break
    assert any("drone 2: the hand moved off its column" in line for line in logs)
    assert [a.kind for a in out.driver_actions] == [DriverKind.TAKEOFF]
    # not before the hand was 0.30 m off the column
    assert np.linalg.norm((over + [-0.04 * took_off_at, 0, 0])[:2] - START[2, :2]) >= 0.30
    assert np.linalg.norm((over + [-0.04 * (took_off_at - 1), 0, 0])[:2] - START[2, :2]) < 0.30


def test_a_drone_lost_in_flight_and_back_after_the_session_ended_is_landed():
    """Found by the fault campaign (seed 1: 4131): the only drone flying hung its link during the takeoff, so
    the session landed at once ("no drone left") and counted as landed on that drone's pose, frozen on the
    ground; its link came back in IDLE, where a link up only lets a drone take part in the next session, and
    the high-level commander hovered it until the end (no watchdog there). In IDLE, a drone whose link was
    lost in flight is now landed once its link is back and a fresh pose shows it in the air."""
    rng = np.random.default_rng(7)

    def run(height_when_back):
        sup = Supervisor(SwarmParams.from_dict({}, "test"), 1, now_s=0.0)
        hand, ground = [-0.5, 0.0, 0.7], START[:1]
        t = 0.04
        _feed(sup, t, hand, ground, rng)
        sup.post(Event(EventKind.PROXIMITY_ENTER), t)
        t = 0.08
        assert [a.kind for a in _feed(sup, t, hand, ground, rng).driver_actions] == [DriverKind.TAKEOFF]
        sup.post(Event(EventKind.LINK_LOST, drone=0, detail="cf1: dead"), t + 0.04)
        actions, states = [], []
        for k in range(2, 60):
            t = round(0.04 * (k + 1), 6)
            if k == 20:
                sup.post(Event(EventKind.LINK_UP, drone=0, detail="cf1: up again"), t)
            # the pose stays on the ground (frozen) until the link is back, then shows where the drone is
            out = _feed(sup, t, hand, ground if k < 20 else START[:1] + [0.0, 0.0, height_when_back], rng)
            actions += out.driver_actions
            states.append(out.state)
        assert SwarmState.IDLE in states[:15]                # the session was over before the link came back
        return actions

    landed = [a for a in run(0.5) if a.kind == DriverKind.LAND_DRONE]
    assert len(landed) == 1 and landed[0].drone == 0 and "still in the air (0.50 m)" in landed[0].reason
    assert not [a for a in run(0.0) if a.kind == DriverKind.LAND_DRONE]   # back on the ground: nothing to do


def test_a_frozen_stream_goes_stale_like_a_silent_one():
    """Found by the fault campaign: the hand's stream froze (its last pose kept arriving) while the hand moved
    0.30 m on toward the drones; the approach flew to the old pose, through the real hand (0.023 m). A pose
    equal to the last one bit for bit is no new measurement (mocap.repeated_hand_pose_is_stale, for a live tracker
    such as Vicon): the subject goes stale after mocap.timeout_s."""
    rng = np.random.default_rng(5)
    sup = Supervisor(SwarmParams.from_dict({"mocap": {"repeated_hand_pose_is_stale": True}}, "test"), 3, now_s=0.0)
    hand = np.array([-0.5, 0.0, 0.7])
    frozen = hand + rng.normal(0.0, NOISE_M, 3)
    t = 0.0
    for k in range(20):                                    # 0.8 s of the same pose, drones live
        t = round(t + 0.04, 6)
        sup.set_hand(frozen.copy(), t)
        for i, p in enumerate(START):
            sup.set_drone(i, p + rng.normal(0.0, NOISE_M, 3), t)
        out = sup.tick(t)
        assert out.hand_valid == (t - 0.04 <= sup.params.mocap_timeout_s + 1e-9)   # first seen at 0.04 s
    assert sup.stale_subjects == ["hand"] and not sup.mocap_ok
    assert out.hand_age_s == pytest.approx(t - 0.04)
    out = sup.handle(Event(EventKind.TAKEOFF_REQUEST), t)
    assert not out.driver_actions and "mocap is stale" in out.log[0]
    out = _feed(sup, round(t + 0.04, 6), hand, START, rng)   # live again
    assert out.hand_valid and sup.mocap_ok and sup.stale_subjects == []
    # Off (the default: a scripted or browser hand at rest repeats its pose exactly), a repeat is a new sample.
    off = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    for k in range(20):
        off.set_hand(frozen.copy(), 0.04 * (k + 1))
        assert off.tick(0.04 * (k + 1)).hand_valid
    with pytest.raises(ConfigError, match="mocap.repeated_hand_pose_is_stale"):
        SwarmParams.from_dict({"mocap": {"repeated_hand_pose_is_stale": "yes"}}, "test")


def _land_from_hold(sup, hand, drones, rng, t_max=8.0, seen=None, hand_at=None, descent_m_s=0.3):
    """HOLD, then a land request; every tick feeds mocap (the drones in ``seen`` only; default all), the
    commanded drones track their setpoints perfectly, the others (the high-level commander's land) come
    straight down at descent_m_s once a land went to the driver. hand_at(t): the hand over time. Returns the
    per-tick (t, drones (N, 3), hand, TickResult)."""
    sup.machine = replace(sup.machine, state=SwarmState.HOLD)
    drones = np.array(drones, float)
    landing = np.zeros(len(drones), bool)
    seen = range(len(drones)) if seen is None else seen
    sup.post(Event(EventKind.LAND_REQUEST), 0.0)
    t, log = 0.0, []
    while t < t_max:
        t = round(t + 0.04, 6)
        h = np.asarray(hand if hand_at is None else hand_at(t), float)
        sup.set_hand(h + rng.normal(0.0, NOISE_M, 3), t)
        for i in seen:
            sup.set_drone(i, drones[i] + rng.normal(0.0, NOISE_M, 3), t)
        out = sup.tick(t)
        for a in out.driver_actions:
            if a.kind == DriverKind.LAND:
                landing[:] = True
            elif a.kind == DriverKind.LAND_DRONE:
                landing[a.drone] = True
        if out.setpoints is not None:
            landing &= ~out.commanded
            drones = np.where(out.commanded[:, None], out.setpoints.position, drones)
        drones[landing, 2] = np.maximum(0.0, drones[landing, 2] - descent_m_s * 0.04)
        log.append((t, drones.copy(), h, out))
    return log


def _lands(log, kind=DriverKind.LAND):
    return [(t, d, a) for t, d, _, out in log for a in out.driver_actions if a.kind == kind]


def test_a_blind_drone_moves_clear_of_the_hand_on_its_estimate_before_landing():
    """Found by the fault campaign: a drone whose own mocap was stale when the swarm landed was held where it
    was last seen and came straight down over the fingers (0.112–0.142 m from the hand). It now moves out of
    the hand's column on its onboard estimate (its setpoint, from where it was last seen) like the others; its
    clearing counts as done a while after its setpoint got there, as nothing measures it."""
    rng = np.random.default_rng(5)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    hand = np.array([-0.5, 0.0, 0.6])
    drones = [[-0.4, 0.3, 0.9], [-0.45, 0.02, 0.9], [-0.4, -0.3, 0.9]]
    sup.set_drone(1, drones[1], 0.0)           # drone 1 seen once, then its mocap is gone
    log = _land_from_hold(sup, hand, drones, rng, seen=[0, 2])
    lands = _lands(log)
    assert len(lands) == 1
    t_land, at, _ = lands[0]
    r = sup.params.land_clear_radius_m
    assert np.linalg.norm(at[1, :2] - hand[:2]) > r - 0.01           # the blind drone left the column too
    assert all(out.commanded[1] for t, _, _, out in log if t < t_land)   # streamed all along its clearing
    assert t_land < sup.params.land_clear_timeout_s                   # done, not timed out


def test_a_blind_drone_s_clearing_is_re_aimed_from_where_its_setpoint_took_it():
    """Found by the fault campaign (seed 1: 4117): a blind drone had moved clear on its estimate, then the
    hand moved on toward it and its target had to be chosen again. It was chosen from where the drone was last
    seen, back in the hand's column, so the new target lay across the hand and the drone was sent back over
    it (and past a neighbour: 0.100 m). It is chosen from where the drone's setpoint took it: the drone moves
    on away from the hand."""
    rng = np.random.default_rng(5)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    h0, h1 = np.array([-0.5, 0.0, 0.6]), np.array([-0.25, 0.0, 0.6])
    drones = [[-0.4, 0.3, 0.9], [-0.45, 0.02, 0.9], [-0.4, -0.3, 0.9]]
    sup.set_drone(1, drones[1], 0.0)           # drone 1 seen once, then its mocap is gone

    def hand_at(t):                             # once drone 1 is clear, the hand moves 0.25 m toward it
        return h0 + (h1 - h0) * min(1.0, max(0.0, (t - 0.7) / 0.4))
    log = _land_from_hold(sup, h0, drones, rng, seen=[0, 2], hand_at=hand_at)
    r = sup.params.land_clear_radius_m
    cleared = next(d for t, d, _, _ in log if t >= 0.7)
    assert np.linalg.norm(cleared[1, :2] - h0[:2]) > r - 0.01           # clear of the hand where it was
    after = [np.linalg.norm(d[1, :2] - h[:2]) for t, d, h, _ in log if t >= 0.7]
    assert min(after) > r - 0.01                 # never back over the hand (0.19 m when aimed from the old pose)
    assert len(_lands(log)) == 1


def test_the_land_watch_takes_a_drone_back_when_the_hand_comes_under_it():
    """Found by the fault campaign: the drones were clear of the hand when their land went to the high-level
    commander, then the hand moved on under one of them (or showed up there: its stream had been stale, or a
    marker swap ended) and that drone came straight down on it (0.117–0.143 m). A landing drone with the hand
    now in its column is taken back (streamed: it stops), moved clear and landed again."""
    rng = np.random.default_rng(6)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    drones = [[-0.5, 0.4, 0.9], [-0.5, 0.0, 0.9], [-0.5, -0.4, 0.9]]
    far, under = np.array([-1.1, 0.0, 0.5]), np.array([-0.55, 0.02, 0.5])

    def hand_at(t):                 # the hand moves in under drone 1 at 0.4 m/s once the land began
        return far + (under - far) * min(1.0, max(0.0, t - 0.2) * 0.4 / np.linalg.norm(under - far))
    log = _land_from_hold(sup, far, drones, rng, hand_at=hand_at)
    lands = _lands(log)
    assert len(lands) == 1 and lands[0][0] < 0.1                     # clear of the hand: landed at once
    again = [(t, a.drone) for t, _, a in _lands(log, DriverKind.LAND_DRONE)]
    assert again and {d for _, d in again} == {1}                    # drone 1 taken back, landed again
    assert any(out.commanded[1] for t, _, _, out in log if 0.2 < t < again[0][0])   # streamed meanwhile
    dh = np.array([np.linalg.norm(d[1] - h) for _, d, h, _ in log])
    assert dh.min() > sup.params.control.safety.min_hand_separation_m - 0.01
    _, d_end, h_end, _ = log[-1]
    assert d_end[1, 2] == 0.0 and np.linalg.norm(d_end[1, :2] - h_end[:2]) > sup.params.land_clear_radius_m - 0.04


def test_drones_one_above_the_other_are_spread_apart_before_landing():
    """Found by the fault campaign: the land's clearing left two drones 0.12 m apart horizontally (0.15 m in
    3D, as the safety filter keeps them, but at different heights); the high-level commander took both
    straight down to the floor, where they met (0.097 m). Before a land the drones are now spread to the
    drone separation horizontally, even with no hand under them."""
    rng = np.random.default_rng(7)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    drones = [[-0.2, 0.05, 0.7], [-0.2, 0.0, 0.95], [-0.2, -0.4, 0.8]]
    log = _land_from_hold(sup, [-1.2, 0.0, 0.5], drones, rng)
    lands = _lands(log)
    assert len(lands) == 1
    _, at, _ = lands[0]
    sep = sup.params.control.safety.min_drone_separation_m
    assert np.linalg.norm(at[0, :2] - at[1, :2]) >= sep
    d_end = log[-1][1]
    assert np.all(d_end[:, 2] == 0.0)
    xy = d_end[:, :2]
    assert min(np.linalg.norm(xy[i] - xy[j]) for i in range(3) for j in range(i + 1, 3)) >= sep


def test_a_hand_pose_that_jumps_is_held_back_and_the_drones_keep_off_both_poses():
    """Found by the fault campaign: a marker swap moved the hand's pose 0.3–0.45 m in one sample (or moved it
    back at the swap's end); the follow controller went after it at the safety filter's full speed, through
    where the hand really was (0.146 m), or a swapped pose appeared among the drones (0.137 m). A pose that
    jumped faster than a hand moves is now held back until the stream has been continuous for
    mocap.hand_reacquire_s (the hand goes stale: HOLD), and meanwhile the drones keep off both poses."""
    rng = np.random.default_rng(8)
    sup = Supervisor(SwarmParams.from_dict({}, "test"), 3, now_s=0.0)
    hand = np.array([-0.5, 0.0, 0.6])
    drones = hand + sup.offsets
    sup.machine = replace(sup.machine, state=SwarmState.FOLLOW)
    sup.follow.reset(0.0, hand, drones)
    jumped = drones[1] + [0.0, 0.05, -0.1]           # the swapped pose: 0.11 m from drone 1
    t, log, lines = 0.0, [], []
    while t < 3.0:
        t = round(t + 0.04, 6)
        out = _feed(sup, t, hand if t < 1.0 else jumped, drones, rng)
        lines += out.log
        if out.setpoints is not None:
            drones = np.where(out.commanded[:, None], out.setpoints.position, drones)   # perfect tracking
        log.append((t, drones.copy(), out))
    r = sup.params.control.safety.min_hand_separation_m
    held = [(t, d, out) for t, d, out in log if 1.1 <= t < 2.0]      # mocap.hand_reacquire_s: 1 s
    at_jump = next(d for t, d, _ in log if t >= 1.0)
    assert held and all(out.state in (SwarmState.FOLLOW, SwarmState.HOLD) for _, _, out in held)
    for _, d, _ in held:
        assert np.linalg.norm(d - at_jump, axis=1).max() < 0.12          # not after the jumped pose
        assert min(np.linalg.norm(d - hand, axis=1).min(), np.linalg.norm(d - jumped, axis=1).min()) > r - 1e-6
    assert any("jumped" in line for line in lines) and any("taken as the hand" in line for line in lines)
    assert log[-1][2].hand_valid and np.linalg.norm(log[-1][2].hand_pos - jumped) < 0.01   # then taken


def test_following_a_still_noisy_hand_is_never_braked():
    """The swarm's follow rows are the measured hand plus an offset, so each step carries the hand's mocap
    noise; the Supervisor tells the safety filter so (hand_rows), and a drone following a still hand with
    1 mm of noise is never braked toward it (measured against the hand's smoothed velocity, about one step
    in 200 of the nearest drone read as closing faster than its bound)."""
    params = SwarmParams.from_dict({"follow": {"setpoint_mode": "full_state", "tracking": "feedforward"},
                                    "machine": {"approach_timeout_s": 1.0}}, "test")
    sup = Supervisor(params, 3, now_s=0.0)
    plant = Plant(START)
    rng = np.random.default_rng(5)
    hand = np.array([0.0, 0.0, 0.8])
    sup.post(Event(EventKind.PROXIMITY_ENTER), 0.0)
    t, braked, following = 0.0, [], 0
    while t < 20.0:
        t = round(t + DT, 6)
        sup.set_hand(hand + rng.normal(0.0, 0.001, 3), t)
        for i in range(3):
            sup.set_drone(i, plant.dyn.position[i].copy(), t)
        out = sup.tick(t)
        carry_out(out.driver_actions, plant, t)
        if out.setpoints is not None:
            for i in np.flatnonzero(out.commanded):
                plant.stream(i, out.setpoints, i)
        plant.step(t)
        if out.state is SwarmState.FOLLOW and out.state_age_s > 1.0:
            following += 1
            braked += [v for v in out.violations if "toward the hand" in v]
    assert following > 500
    assert braked == []
