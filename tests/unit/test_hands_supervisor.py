"""Both hands in one workspace (dandelion.core.hands_supervisor): a session per hand, one safety filter, one
emergency stop, in stepped time against the shared drone model (the Plant of test_supervisor).

Ten drones (config/sim/crazyflies_10.yaml), two hands (config/hands_2.yaml), the two-hand script of
dandelion.sim.session (each hand on its own script clock, barriers on either hand's state)."""
import math
import os

import numpy as np
import pytest

from dandelion.config import ConfigError
from dandelion.core.hands_supervisor import HandsSupervisor, parse_hand_sections
from dandelion.core.params import SafetyParams
from dandelion.core.safety import SafetyFilter
from dandelion.core.setpoint import Setpoints
from dandelion.core.state_machine import Event, EventKind, SwarmState
from dandelion.core.supervisor import DriverKind, Supervisor, SwarmParams
from dandelion.drivers.config import load_crazyflies
from dandelion.hands import ONE_HAND, load_hands
from dandelion.sim.session import ScriptClock, build

from test_supervisor import DT, START, Plant, carry_out

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
HANDS = load_hands(os.path.join(ROOT, "config", "hands_2.yaml"))
SWARM = load_crazyflies(os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml"))
DRONE_HANDS = [HANDS.resolve(c.hand) for c in SWARM.crazyflies]
NAMES = SWARM.names
PADS = np.array([c.initial_position_m for c in SWARM.crazyflies], float)
RIGHT, LEFT = np.arange(5), np.arange(5, 10)
S = SwarmState


def make(overrides=None, rate_hz=1.0 / DT):
    cfg = {"follow": {"setpoint_mode": "full_state", "loop_rate_hz": rate_hz}, "mocap": {"timeout_s": 0.25}}
    cfg.update(overrides or {})
    params = SwarmParams.from_dict(cfg, "test")
    return HandsSupervisor(params, HANDS, DRONE_HANDS, now_s=0.0, names=NAMES)


def step_plant(plant, out, t, dt):
    if out.setpoints is not None:
        assert np.all(np.isfinite(out.setpoints.position[out.commanded]))
        for i in np.flatnonzero(out.commanded):
            plant.stream(i, out.setpoints, i)
    plant.step(t)


def hand_states(sup):
    return {h: s.machine.state.value for h, s in sup.sessions.items()}


@pytest.fixture(scope="module")
def two_hand_session():
    """The two-hand script, both hands' clocks, 10 drones, 100 Hz. A hand's five drones sit in two staggered rows,
    each neighbour 0.3 m away (outside the approach field's repulsion), so each approach arrives by itself."""
    sup = make({})
    dt = 1.0 / sup.params.rate_hz
    plant = Plant(PADS)
    scripts = {h: build("two_hands", hand=h, hands=HANDS.names) for h in HANDS.names}
    clocks = {h: ScriptClock(s) for h, s in scripts.items()}
    t = 0.0
    log = {"t": [], "states": [], "pos": [], "min_dd": [], "hands": [], "actions": [], "sp": [], "commanded": [],
           "seq": {h: [S.IDLE] for h in HANDS.names}}
    while t < 150.0:
        t = round(t + dt, 6)
        states = hand_states(sup)
        for h, clock in clocks.items():
            prev = clock.t_s
            now = clock.advance(dt, states)
            for e in scripts[h].events_between(prev if prev > 0 else -1.0, now):
                if e.kind == "proximity":
                    sup.post(Event(EventKind.PROXIMITY_ENTER if e.value else EventKind.PROXIMITY_LEAVE), t, h)
            sup.set_hand(h, scripts[h].hand(now)[0], t)
        for i in range(sup.n):
            sup.set_drone(i, plant.dyn.position[i].copy(), t)
        out = sup.tick(t)
        carry_out(out.driver_actions, plant, t, log["actions"])
        step_plant(plant, out, t, dt)
        for h, r in out.hands:
            if r.state is not log["seq"][h][-1]:
                log["seq"][h].append(r.state)
        log["t"].append(t)
        log["states"].append({h: r.state for h, r in out.hands})
        log["pos"].append(plant.dyn.position.copy())
        log["hands"].append(np.array([sup.hand_pos[h] for h in HANDS.names]))
        log["sp"].append(None if out.setpoints is None else out.setpoints.position.copy())
        log["commanded"].append(out.commanded.copy())
        if all(c.done for c in clocks.values()) and all(st is S.IDLE for st in log["states"][-1].values()):
            break
    log["plant"], log["sup"], log["clocks"] = plant, sup, clocks
    return log


@pytest.mark.slow
def test_each_hand_flies_its_own_session_and_all_land(two_hand_session):
    log = two_hand_session
    for h in HANDS.names:
        assert log["seq"][h] == [S.IDLE, S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND, S.IDLE], h
    assert not any(c.timed_out for c in log["clocks"].values())
    plant = log["plant"]
    assert not plant.dyn.motors_on.any() and np.all(plant.dyn.position[:, 2] < 0.02)


@pytest.mark.slow
def test_takeoff_and_land_go_to_that_hand_s_drones_only(two_hand_session):
    acts = [a for _, a in two_hand_session["actions"]]
    assert {a.kind for a in acts} == {DriverKind.TAKEOFF_DRONE, DriverKind.LAND_DRONE}
    takeoffs = [a.drone for a in acts if a.kind == DriverKind.TAKEOFF_DRONE]
    lands = [a.drone for a in acts if a.kind == DriverKind.LAND_DRONE]
    assert takeoffs == list(RIGHT) + list(LEFT)          # the right hand came first
    assert lands == list(RIGHT) + list(LEFT)             # and left first
    assert all(a.reason.startswith("right: ") == (a.drone < 5) for a in acts)


@pytest.mark.slow
def test_one_hand_leaves_and_lands_while_the_other_keeps_following(two_hand_session):
    log = two_hand_session
    pos = np.array(log["pos"])
    both = [k for k, st in enumerate(log["states"]) if st["right"] is S.IDLE and st["left"] is S.FOLLOW
            and k > 0 and log["states"][k - 1]["right"] is S.LAND]
    assert both, "the right hand's drones never landed while the left hand's followed"
    k = both[0]
    assert np.all(pos[k, RIGHT, 2] < 0.05)               # right hand's drones down
    assert np.all(pos[k, LEFT, 2] > 0.6)                 # the left hand's still up over it
    # The left hand's drones were streamed all through the right hand's land.
    right_land = [j for j, st in enumerate(log["states"]) if st["right"] is S.LAND]
    assert all(log["commanded"][j][LEFT].all() for j in right_land)
    assert not any(log["commanded"][j][RIGHT].any() for j in right_land[-10:])


@pytest.mark.slow
def test_both_hands_follow_at_once_each_by_its_own_drones(two_hand_session):
    log = two_hand_session
    pos, hands = np.array(log["pos"]), np.array(log["hands"])
    both = [k for k, st in enumerate(log["states"]) if st["right"] is S.FOLLOW and st["left"] is S.FOLLOW]
    assert len(both) > 100
    from dandelion.core.formation import formation_offsets
    reach_m = np.linalg.norm(formation_offsets(len(RIGHT))[:, :2], axis=1).max() + 0.1
    for k in both[50:]:
        for h, idx in ((0, RIGHT), (1, LEFT)):
            # Each hand's drones hover over that hand (the formation's 0.3 m above; in xy within the formation's
            # reach plus 0.1 m of following lag).
            d = pos[k, idx, :2] - hands[k, h, :2]
            assert np.all(np.linalg.norm(d, axis=1) < reach_m)
            assert np.all(pos[k, idx, 2] > hands[k, h, 2] + 0.15)


@pytest.mark.slow
def test_separations_hold_across_hands_throughout(two_hand_session):
    log = two_hand_session
    sf = log["sup"].params.control.safety
    pos, hands = np.array(log["pos"]), np.array(log["hands"])
    flying = pos[:, :, 2] > 0.2
    worst_dd, worst_dh = math.inf, math.inf
    for k in range(len(pos)):
        p = pos[k][flying[k]]
        if len(p) > 1:
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            d[np.diag_indices(len(p))] = np.inf
            worst_dd = min(worst_dd, d.min())
        for h in range(2):
            if np.all(np.isfinite(hands[k, h])) and len(p):
                worst_dh = min(worst_dh, np.linalg.norm(p - hands[k, h], axis=1).min())
    # The fault campaign's bounds on true positions (docs/safety.md): the setpoint limits less a 5 cm tracking
    # allowance. Between drones the configured minimum itself holds (measured 0.166 m: a hand's five drones sit
    # 0.3 m apart in the formation).
    assert worst_dd > sf.min_drone_separation_m, worst_dd
    assert worst_dh > sf.min_hand_separation_m - 0.05
    # On the setpoints, the filter's own limits hold exactly: every streamed row off every hand.
    for sp, c, hp in zip(log["sp"], log["commanded"], log["hands"]):
        if sp is None or not c.any():
            continue
        for h in range(2):
            assert np.linalg.norm(sp[c] - hp[h], axis=1).min() >= sf.min_hand_separation_m - 1e-6


def _fly(sup, plant, hands_at, t_end, near=None, watch=None):
    """The hands still at hands_at {hand: (3,)}, proximity on for the hands in ``near`` (default: all), for
    t_end s; watch(out) after every tick. Returns (last result, time)."""
    t, out = 0.0, None
    for h in (near or hands_at):
        sup.post(Event(EventKind.PROXIMITY_ENTER), 0.0, h)
    while t < t_end:
        t = round(t + DT, 6)
        for h, p in hands_at.items():
            sup.set_hand(h, p, t)
        for i in range(sup.n):
            sup.set_drone(i, plant.dyn.position[i].copy(), t)
        out = sup.tick(t)
        carry_out(out.driver_actions, plant, t)
        step_plant(plant, out, t, DT)
        if watch is not None:
            watch(out)
    return out, t


def _both_following(right_y=-0.45, left_y=0.45, t_end=6.0):
    """Both hands still at x -0.5, z 0.7 (y given), proximity on for both, the approach cut to 1 s; returns
    (supervisor, plant, last result, time) once both follow."""
    sup = make({"machine": {"approach_timeout_s": 1.0}})
    plant = Plant(PADS)
    out, t = _fly(sup, plant, {"right": np.array([-0.5, right_y, 0.7]), "left": np.array([-0.5, left_y, 0.7])},
                  t_end)
    assert [r.state for _, r in out.hands] == [S.FOLLOW, S.FOLLOW]
    return sup, plant, out, t


def test_a_drone_whose_point_lies_in_the_other_hand_is_held_outside_it():
    sup = make({"machine": {"approach_timeout_s": 1.0}})
    plant = Plant(PADS)
    right = np.array([-0.5, -0.45, 0.7])
    # The left hand sits where the right hand's thumb drone should be (its offset (0.2, 0.3, 0.3), the front row's end).
    thumb_point = right + sup.sessions["right"].offsets[0]
    left = thumb_point + np.array([0.0, 0.0, -0.05])
    closest = [math.inf]

    def watch(out):
        if out.setpoints is not None and out.commanded[0]:
            closest[0] = min(closest[0], float(np.linalg.norm(out.setpoints.position[0] - left)))
    out, _ = _fly(sup, plant, {"right": right, "left": left}, 12.0, near=("right",), watch=watch)
    assert out.hands[0][1].state is S.FOLLOW and out.hands[1][1].state is S.IDLE
    r = sup.params.control.safety.min_hand_separation_m
    assert closest[0] >= r - 1e-6                           # never a setpoint inside the other hand
    assert np.linalg.norm(plant.dyn.position[0] - left) > r - 0.03
    assert any("hand 2" in v for v in out.violations)       # and it says so (held off it, or braked toward it)


def test_drones_of_both_hands_keep_apart_when_the_hands_come_close():
    # 0.2 m apart: each hand's formation (0.6 m wide) crosses the other's.
    sup, plant, out, _ = _both_following(-0.1, 0.1, 10.0)
    sp = out.setpoints.position[out.commanded]
    assert out.commanded.all()
    d = np.linalg.norm(sp[:, None] - sp[None], axis=2)
    d[np.diag_indices(len(sp))] = np.inf
    sf = sup.params.control.safety
    assert d.min() >= sf.min_drone_separation_m - 1e-6
    assert out.min_drone_separation_m > sf.min_drone_separation_m - 0.03


def test_emergency_stops_every_hand_at_once_and_reset_leaves_it_for_all():
    sup, plant, out, t = _both_following()
    res = sup.handle(Event(EventKind.EMERGENCY_REQUEST, detail="service"), t)
    assert hand_states(sup) == {"right": "EMERGENCY", "left": "EMERGENCY"}
    assert [a.kind for a in res.driver_actions] == [DriverKind.EMERGENCY_STOP]   # one stop for all
    assert len(res.transitions) == 2
    carry_out(res.driver_actions, plant, t)
    assert not plant.dyn.motors_on.any()
    out = sup.tick(t + DT)
    assert out.setpoints is None and out.state is S.EMERGENCY
    refused = sup.handle(Event(EventKind.TAKEOFF_REQUEST, detail="service"), t + 0.04)
    assert not refused.transitions and not refused.driver_actions
    sup.handle(Event(EventKind.RESET_REQUEST, detail="service"), t + 0.06)
    assert hand_states(sup) == {"right": "IDLE", "left": "IDLE"}


def test_a_drone_s_battery_lands_it_within_its_own_hand():
    sup, plant, out, t = _both_following()
    sup.post(Event(EventKind.BATTERY_CRITICAL, drone=7, detail="cf8: 3.0 V"), t)
    out = sup.tick(t + DT)
    assert sup.sessions["left"].machine.active == frozenset({0, 1, 3, 4})     # local index 2 = swarm index 7
    assert sup.sessions["right"].machine.active == frozenset(range(5))
    assert hand_states(sup) == {"right": "FOLLOW", "left": "FOLLOW"}
    # It moves clear of its hand first, then its land goes to that drone alone (swarm index 7).
    assert not out.driver_actions or all(a.drone == 7 for a in out.driver_actions)


@pytest.mark.slow
def test_one_hand_runs_exactly_as_a_plain_supervisor():
    """ONE_HAND: the same setpoints, states and driver actions as Supervisor, tick by tick (short script)."""
    params = SwarmParams.from_dict({"follow": {"setpoint_mode": "full_state"}}, "test")
    a = Supervisor(params, 3, now_s=0.0)
    b = HandsSupervisor(params, ONE_HAND, ["right"] * 3, now_s=0.0)
    pa, pb = Plant(START), Plant(START)
    session = build("short")
    clock = ScriptClock(session)
    t = 0.0
    dt = DT
    seen = set()
    while t < 40.0:
        t = round(t + dt, 6)
        prev = clock.t_s
        st = clock.advance(dt, a.machine.state.value)
        for e in session.events_between(prev, st):
            if e.kind == "proximity":
                ev = Event(EventKind.PROXIMITY_ENTER if e.value else EventKind.PROXIMITY_LEAVE)
                a.post(ev, t)
                b.post(ev, t, "")
        hp = session.hand(st)[0]
        a.set_hand(hp, t)
        b.set_hand("", hp, t)
        for i in range(3):
            a.set_drone(i, pa.dyn.position[i].copy(), t)
            b.set_drone(i, pb.dyn.position[i].copy(), t)
        ra, rb = a.tick(t), b.tick(t)
        assert ra.state is rb.state
        seen.add(ra.state)
        assert [x.kind for x in ra.driver_actions] == [x.kind for x in rb.driver_actions]
        assert (ra.setpoints is None) == (rb.setpoints is None)
        if ra.setpoints is not None:
            np.testing.assert_array_equal(ra.setpoints.position, rb.setpoints.position)
            np.testing.assert_array_equal(ra.commanded, rb.commanded)
        assert ra.min_hand_separation_m == rb.min_hand_separation_m or math.isnan(ra.min_hand_separation_m)
        carry_out(ra.driver_actions, pa, t)
        carry_out(rb.driver_actions, pb, t)
        step_plant(pa, ra, t, dt)
        step_plant(pb, rb, t, dt)
    assert {S.TAKEOFF, S.APPROACH, S.FOLLOW, S.LAND} <= seen


def test_the_left_hand_s_formation_is_mirrored_unless_configured():
    sup = make()
    r, l = sup.sessions["right"].offsets, sup.sessions["left"].offsets
    np.testing.assert_allclose(l[:, 1], -r[:, 1])
    np.testing.assert_allclose(l[:, [0, 2]], r[:, [0, 2]])
    assert r[0, 1] > 0 > l[0, 1]      # each thumb on its own hand's thumb side
    params = SwarmParams.from_dict({}, "test")
    own = {"formation": {"offsets_m": [[0.1, 0.3], [0.2, 0.15], [0.2, 0.0], [0.2, -0.15], [0.1, -0.3]]},
           "topology": "ring"}
    per, configured = parse_hand_sections(params, {"left": own}, HANDS, "swarm.yaml")
    sup = HandsSupervisor(params, HANDS, DRONE_HANDS, names=NAMES, hand_params=per, formation_configured=configured)
    np.testing.assert_allclose(sup.sessions["left"].offsets[:, 1], [0.3, 0.15, 0.0, -0.15, -0.3])
    assert sup.sessions["left"].topology == "ring" and sup.sessions["right"].topology == "star"


@pytest.mark.parametrize("raw, key", [
    ({"middle": {"topology": "ring"}}, "hands.middle"),
    ({"left": {"topology": ""}}, "hands.left.topology"),
    ({"left": {"speed": 1}}, "hands.left.speed"),
    ({"left": {"formation": {"height_m": "high"}}}, "hands.left.formation.height_m"),
    ([1], "hands"),
])
def test_per_hand_settings_errors_name_the_key(raw, key):
    params = SwarmParams.from_dict({}, "test")
    with pytest.raises(ConfigError) as exc:
        parse_hand_sections(params, raw, HANDS, "swarm.yaml")
    assert key in str(exc.value)


def test_the_filter_keeps_setpoints_off_every_hand():
    f = SafetyFilter(SafetyParams())
    hands = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])
    sp = Setpoints(np.array([[0.05, 0.0, 1.0], [0.45, 0.0, 1.05], [1.0, 1.0, 1.0]]))
    out, msgs = f.apply(sp, sp.position, hands, 0.01)
    d = np.linalg.norm(out.position[:, None] - hands[None], axis=2)
    assert d.min() >= 0.2 - 1e-9
    np.testing.assert_allclose(out.position[2], [1.0, 1.0, 1.0])
    assert any("from hand 1" in m for m in msgs) and any("from hand 2" in m for m in msgs)


def test_the_two_hand_script_meets_at_barriers_on_either_hand_s_state():
    right, left = (build("two_hands", hand=h, hands=HANDS.names) for h in HANDS.names)
    assert [(b.state, b.hand) for b in right.barriers] == [("FOLLOW", "right"), ("FOLLOW", "left")]
    assert [(b.state, b.hand) for b in left.barriers] == [("FOLLOW", "right"), ("FOLLOW", "left"), ("IDLE", "right")]
    assert right.start[1] < 0 < left.start[1]
    # Stepped clocks with the hands' states given by hand: the left hand comes only once the right follows.
    cr, cl = ScriptClock(right), ScriptClock(left)
    states = {"right": "APPROACH", "left": "IDLE"}
    for _ in range(500):
        cr.advance(0.01, states), cl.advance(0.01, states)
    assert cl.t_s == 0.0 and cr.waiting_for.hand == "right"
    states["right"] = "FOLLOW"
    for _ in range(1000):
        cr.advance(0.01, states), cl.advance(0.01, states)
    assert cr.waiting_for.hand == "left" and cl.waiting_for.hand == "left"
    on = [e for e in left.events if e.kind == "proximity"]
    assert on[0].value and on[0].t_s <= cl.t_s
    with pytest.raises(ValueError, match="hand must be"):
        build("two_hands", hand="middle")


def test_a_hand_formation_of_the_wrong_size_names_the_key():
    params = SwarmParams.from_dict({}, "swarm.yaml")
    per, configured = parse_hand_sections(params, {"left": {"formation": {"offsets_m": [[0.1, 0.3]]}}}, HANDS,
                                          "swarm.yaml")
    with pytest.raises(ConfigError, match=r"hands\.left\.formation.*5 drones"):
        HandsSupervisor(params, HANDS, DRONE_HANDS, names=NAMES, hand_params=per, formation_configured=configured)


def test_the_shared_filter_brakes_each_drone_on_its_closing_speed_on_each_hand():
    """Two hands in one filter, each with its own velocity: a drone trailing hand 1 at that hand's speed is
    left alone, a drone flying as fast at hand 2, which stands still, is braked; with the velocities swapped
    (hand 2 said to recede, hand 1 still) it is the other way round."""
    dt = 0.01
    hands = np.array([[0.0, 0.0, 1.0], [0.0, 1.5, 1.0]])
    v = np.array([0.64, 0.0, 0.0])
    behind = hands[0] + [-0.36, 0.0, 0.0]          # trails hand 1, which recedes along +x
    at_two = hands[1] + [-0.36, 0.0, 0.0]          # flies at hand 2 along +x

    def brakes(hand_vel):
        f = SafetyFilter(SafetyParams())
        moved = hands - hand_vel * dt
        start = np.array([behind, at_two]) - v * dt
        f.apply(Setpoints(start, np.array([v, v])), start, moved, dt, hand_vel=hand_vel)
        now = np.array([behind, at_two])
        out, msgs = f.apply(Setpoints(now, np.array([v, v])), now, hands, dt, hand_vel=hand_vel)
        return sorted({int(m.split(":")[0].split()[1]) for m in msgs if "toward hand" in m})

    assert brakes(np.array([v, [0.0, 0.0, 0.0]])) == [2]
    assert brakes(np.array([[0.0, 0.0, 0.0], v])) == [1]         # drone 1 closes on a still hand 1,
                                                                  # drone 2 trails a receding hand 2
    assert brakes(np.array([[np.nan] * 3, [np.nan] * 3])) == [1, 2]   # unknown velocities: both still


def test_drones_trailing_a_hand_that_moves_away_are_not_braked_with_two_hands():
    """Both hands following (feed-forward tracking, the swarm.yaml default); the right hand then moves off
    along −x at 0.8 m/s, away from its front-centre drone (offset (0.2, 0, 0.3): 0.36 m, a braking bound of
    about 0.35 m/s, its speed toward the hand 0.44 m/s). The shared filter measures it against the right
    hand's own velocity: following it is not closing on it, so nothing is braked."""
    sup = make({"machine": {"approach_timeout_s": 1.0},
                "follow": {"setpoint_mode": "full_state", "loop_rate_hz": 1.0 / DT, "tracking": "feedforward"}})
    plant = Plant(PADS)
    right, left = np.array([-0.5, -0.45, 0.7]), np.array([-0.5, 0.45, 0.7])
    out, t = _fly(sup, plant, {"right": right, "left": left}, 6.0)
    assert [r.state for _, r in out.hands] == [S.FOLLOW, S.FOLLOW]
    braked, t0, x = [], t, right.copy()
    while t < t0 + 1.5:
        t = round(t + DT, 6)
        s = t - t0
        speed = 0.8 * min(1.0, s / 0.5)                # up to 0.8 m/s in 0.5 s, then steady
        x = x - np.array([speed * DT, 0.0, 0.0])
        sup.set_hand("right", x, t)
        sup.set_hand("left", left, t)
        for i in range(sup.n):
            sup.set_drone(i, plant.dyn.position[i].copy(), t)
        out = sup.tick(t)
        carry_out(out.driver_actions, plant, t)
        step_plant(plant, out, t, DT)
        if s > 0.6:                                    # steady following
            braked += [v for v in out.violations if "toward hand" in v]
    assert [r.state for _, r in out.hands] == [S.FOLLOW, S.FOLLOW]
    sp_v = out.setpoints.velocity[RIGHT[1]]
    assert sp_v[0] < -0.7                              # the drone does follow at the hand's speed
    assert braked == []
