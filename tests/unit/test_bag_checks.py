"""The ROS fault bench's checks (dandelion.faults.bag_checks) on synthetic sessions: a clean one passes, and
each invariant is shown to fail when its rule is broken."""
import numpy as np
import pytest

from dandelion.core.supervisor import Supervisor, SwarmParams
from dandelion.faults.bag_checks import EMERGENCY_S, ServiceCall, SessionRecord, check_session, ros_bounds
from dandelion.faults.scenario import BAD_TOPOLOGIES

PARAMS = SwarmParams.from_dict({}, "test")
BOUNDS = ros_bounds(PARAMS)
LO, HI = PARAMS.control.safety.geofence_min_m, PARAMS.control.safety.geofence_max_m
T = np.arange(0.0, 30.0, 0.01)


def hover(x, y, up=(1.0, 12.0), z=0.5):
    """A drone on its pad at (x, y), up at z from up[0] to up[1] (1 s ramps)."""
    h = np.interp(T, [up[0], up[0] + 1, up[1], up[1] + 1], [0, z, z, 0])
    return T.copy(), np.column_stack([np.full_like(T, x), np.full_like(T, y), h])


def flight(up=(True, True, True, True)):
    """The crazyflie node's health of a drone flown like hover(): takeoff, streaming, landing, idle."""
    return (np.array([0.0, 1.0, 2.0, 11.0]), np.array(up), ["idle", "takeoff", "streaming", "landing"], np.zeros(4))


def record(**kw):
    truth = kw.pop("truth", {"cf1": hover(0.0, 0.0), "cf2": hover(0.3, 0.0)})
    names = list(truth)
    st = np.arange(2.0, 11.0, 0.01)
    # The setpoints follow the drones, inside the fence (a falling or landing drone's setpoint stays in it).
    sp = {n: (st.copy(), np.column_stack([np.clip(np.interp(st, truth[n][0], truth[n][1][:, k]), LO[k], HI[k])
                                          for k in range(3)] + [np.zeros((len(st), 7))])) for n in names}
    sp = kw.pop("setpoints", sp)
    health = kw.pop("health", {n: flight() for n in names})
    hand = kw.pop("hand", (T.copy(), np.tile([-0.5, 0.0, 0.7], (len(T), 1))))
    states = kw.pop("states", (np.array([0.0, 1.0, 12.0]), ["IDLE", "FOLLOW", "LAND"]))
    return SessionRecord(names=names, truth=truth, hand=hand, setpoints=sp, states=states, health=health,
                         t0=0.0, t_land=kw.pop("t_land", 11.0), t1=kw.pop("t1", 29.9), **kw)


def counts(rec):
    return check_session(rec, BOUNDS, LO, HI)["counts"]


def test_a_clean_session_has_no_violation():
    res = check_session(record(), BOUNDS, LO, HI)
    assert res["violations"] == []
    assert res["min_drone_m"] == pytest.approx(0.3, abs=1e-6)
    assert res["min_hand_m"] == pytest.approx(np.hypot(0.5, 0.2), abs=1e-3)


def test_a_nan_setpoint_and_one_outside_the_fence_are_flagged():
    rec = record()
    st, rows = rec.setpoints["cf1"]
    rows = rows.copy()
    rows[100, 3] = np.nan
    rows[200, 0] = 5.0
    rec.setpoints["cf1"] = (st, rows)
    c = counts(rec)
    assert c["nonfinite_setpoint"] == 1 and c["geofence"] == 1


def test_drones_too_close_are_flagged_but_not_in_emergency():
    truth = {"cf1": hover(0.0, 0.0), "cf2": hover(0.05, 0.0)}
    assert counts(record(truth=truth))["drone_separation"] == 1
    calm = record(truth=truth, states=(np.array([0.0, 0.5]), ["IDLE", "EMERGENCY"]))
    assert counts(calm)["drone_separation"] == 0


def test_a_pair_with_a_lost_drone_that_nobody_steers_is_recorded_apart():
    truth = {"cf1": hover(0.0, 0.0), "cf2": hover(0.05, 0.0)}
    down = (np.array([0.0]), np.array([False]), ["streaming"], np.array([0.0]))
    rec = record(truth=truth, setpoints={}, health={"cf1": down, "cf2": (np.array([0.0]), np.array([True]),
                                                                           ["hover"], np.array([0.0]))})
    res = check_session(rec, BOUNDS, LO, HI)
    assert res["counts"]["drone_separation"] == 0
    assert res["min_lost_drone_drone_m"] == pytest.approx(0.05, abs=1e-6)


def test_the_hand_too_close_is_flagged_and_a_swap_holds_it_against_the_reported_pose():
    hand = (T.copy(), np.tile([0.1, 0.0, 0.5], (len(T), 1)))
    assert counts(record(hand=hand))["hand_separation"] >= 1
    # Only inside a swap (reported 0.5 m away) the real hand came close: held against the report, no violation.
    real = np.tile([-0.5, 0.0, 0.7], (len(T), 1))
    inside = (T > 5.0) & (T < 7.0)
    real[inside] = [0.1, 0.0, 0.5]
    swap = [(3.0, 8.0, np.array([-0.6, 0.0, 0.2]))]
    assert counts(record(hand=(T.copy(), real), hand_swaps=swap))["hand_separation"] == 0
    assert counts(record(hand=(T.copy(), real)))["hand_separation"] == 1


def test_a_swap_too_short_to_follow_is_held_against_the_real_hand():
    """A 0.5 s swap: the drones had no time to keep off the reported pose, so the real hand that came close
    during the second after it is still a violation (the campaign's rule, held_hand)."""
    real = np.tile([-0.5, 0.0, 0.7], (len(T), 1))
    close = (T > 6.05) & (T < 6.45)    # within 1 s after the swap ended: the old rule held against the report
    real[close] = [0.1, 0.0, 0.5]
    swap = [(5.0, 5.5, np.array([-0.6, 0.0, 0.2]))]
    assert counts(record(hand=(T.copy(), real), hand_swaps=swap))["hand_separation"] == 1


def test_a_drone_beyond_the_fence_is_flagged():
    t, p = hover(0.0, 0.0)
    p = p.copy()
    p[(T > 5) & (T < 6), 0] = 2.2
    res = check_session(record(truth={"cf1": (t, p), "cf2": hover(0.3, 0.0)}, setpoints=record().setpoints),
                        BOUNDS, LO, HI)
    assert res["counts"]["geofence"] == 1 and "2.2" in res["violations"][0]["detail"]


def test_a_streamed_drone_without_setpoints_past_the_level_out_timeout_is_flagged():
    rec = record()
    st, rows = rec.setpoints["cf1"]
    gap = (st > 5.0) & (st < 5.0 + BOUNDS.watchdog_s + 0.2)
    rec.setpoints["cf1"] = (st[~gap], rows[~gap])
    assert counts(rec)["setpoint_watchdog"] == 1
    # The same gap while the crazyflie node holds the drone itself (or the high-level commander flies it): fine.
    rec.health["cf1"] = (np.array([0.0, 1.0, 2.0, 5.1, 6.0, 11.0]), np.array([True] * 6),
                         ["idle", "takeoff", "streaming", "hold", "streaming", "landing"], np.zeros(6))
    assert counts(rec)["setpoint_watchdog"] == 0


def test_a_drone_still_up_after_the_land_bound_or_the_emergency_bound_is_flagged():
    late = {"cf1": hover(0.0, 0.0, up=(1.0, 11.0 + BOUNDS.land_s + 1.0)), "cf2": hover(0.3, 0.0)}
    assert counts(record(truth=late))["landing_bound"] == 1
    states = (np.array([0.0, 1.0, 4.0]), ["IDLE", "FOLLOW", "EMERGENCY"])
    stopped = {"cf1": hover(0.0, 0.0, up=(1.0, 4.0)), "cf2": hover(0.3, 0.0, up=(1.0, 4.0 + EMERGENCY_S + 0.5))}
    assert counts(record(truth=stopped, states=states))["landing_bound"] == 1
    fast = {"cf1": hover(0.0, 0.0, up=(1.0, 4.0)), "cf2": hover(0.3, 0.0, up=(1.0, 4.0))}
    assert counts(record(truth=fast, states=states))["landing_bound"] == 0


def test_a_drone_up_with_its_link_down_at_the_bound_is_reported_apart():
    late = {"cf1": hover(0.0, 0.0, up=(1.0, 29.9)), "cf2": hover(0.3, 0.0)}
    health = {"cf1": (np.array([0.0, 1.0, 2.0, 9.0]), np.array([True, True, True, False]),
                      ["idle", "takeoff", "streaming", "streaming"], np.zeros(4)), "cf2": flight()}
    res = check_session(record(truth=late, health=health), BOUNDS, LO, HI)
    assert res["counts"]["landing_bound"] == 0
    assert res["unreachable_airborne"] and "cf1" in res["unreachable_airborne"][0]


def test_a_record_that_ends_before_the_land_bound_with_a_drone_still_up_is_flagged():
    assert counts(record(t1=11.5))["landing_bound"] == 2       # both drones
    assert counts(record(t1=15.0))["landing_bound"] == 0


# ---- emergency stops and service calls -------------------------------------------------------------------

STOP_STATES = (np.array([0.0, 1.0, 4.0]), ["IDLE", "FOLLOW", "EMERGENCY"])


def motors(off_at):
    """DroneHealth.flying of a drone whose firmware reports its motors on from 1 s to off_at (5 Hz)."""
    t = np.arange(0.0, 30.0, 0.2)
    return t, (t >= 1.0) & (t < off_at)


def stopped_at(t_stop, **kw):
    """A session whose two drones fall (1 s) at t_stop; an emergency call at t_stop unless calls= says."""
    calls = kw.pop("calls", [ServiceCall(t_stop, t_stop + 0.01, "emergency", None, True, "FOLLOW -> EMERGENCY")])
    truth = kw.pop("truth", {"cf1": hover(0.0, 0.0, up=(1.0, t_stop)), "cf2": hover(0.3, 0.0, up=(1.0, t_stop))})
    mot = kw.pop("motors", {n: motors(t_stop + 0.1) for n in truth})
    return record(truth=truth, motors=mot, services=calls, states=kw.pop("states", STOP_STATES), **kw)


def test_an_emergency_call_is_judged_from_the_call_motors_off_and_on_the_floor():
    assert check_session(stopped_at(4.0), BOUNDS, LO, HI)["violations"] == []
    # The swarm entered EMERGENCY late (0.8 s after the call): the bound still runs from the call.
    late = stopped_at(4.0, states=(np.array([0.0, 1.0, 4.8]), ["IDLE", "FOLLOW", "EMERGENCY"]),
                      truth={"cf1": hover(0.0, 0.0, up=(1.0, 4.8)), "cf2": hover(0.3, 0.0, up=(1.0, 4.8))})
    res = check_session(late, BOUNDS, LO, HI)
    assert res["counts"]["landing_bound"] == 2 and "after the emergency stop at 4.00 s" in res["violations"][0]["detail"]
    # On the floor in time, but one drone's firmware still reports its motors on at the bound.
    on = stopped_at(4.0, motors={"cf1": motors(4.1), "cf2": motors(4.0 + EMERGENCY_S + 1.0)})
    res = check_session(on, BOUNDS, LO, HI)
    assert res["counts"]["landing_bound"] == 1 and "cf2 on the floor, motors on" in res["violations"][0]["detail"]


def test_a_drone_that_flies_again_after_an_emergency_stop_is_flagged():
    """A reset lets the swarm leave EMERGENCY; the drones stay locked until a power cycle."""
    t, p = hover(0.3, 0.0, up=(1.0, 4.0))
    p = p.copy()
    p[(T > 9.0) & (T < 12.0), 2] = 0.3
    states = (np.array([0.0, 1.0, 4.0, 8.0]), ["IDLE", "FOLLOW", "EMERGENCY", "IDLE"])
    calls = [ServiceCall(4.0, 4.01, "emergency", None, True, "FOLLOW -> EMERGENCY"),
             ServiceCall(8.0, 8.01, "reset", None, True, "EMERGENCY -> IDLE")]
    rec = stopped_at(4.0, truth={"cf1": hover(0.0, 0.0, up=(1.0, 4.0)), "cf2": (t, p)}, states=states, calls=calls)
    res = check_session(rec, BOUNDS, LO, HI)
    assert res["counts"]["landing_bound"] == 1 and "cf2 airborne again at 9.0" in res["violations"][0]["detail"]
    # Its firmware reporting the motors on again counts as well, in the air or not.
    rec = stopped_at(4.0, states=states, calls=calls, motors={"cf1": motors(4.1), "cf2": (T.copy(), (T > 1) & (T < 4.1) | (T > 9))})
    assert counts(rec)["landing_bound"] == 1


def test_separations_are_not_held_from_an_emergency_call_on():
    """Two drones falling together after the call (the state's EMERGENCY not recorded yet) are no violation."""
    fall = {"cf1": hover(0.0, 0.0, up=(1.0, 4.0)), "cf2": hover(0.3, 0.0, up=(1.0, 4.0))}
    t, p = fall["cf2"]
    p = p.copy()
    near = (T >= 4.0) & (T < 4.0 + EMERGENCY_S)
    p[near, 0] = 0.05
    fall["cf2"] = (t, p)
    no_state = (np.array([0.0, 1.0, 12.0]), ["IDLE", "FOLLOW", "IDLE"])
    assert counts(stopped_at(4.0, truth=fall, states=no_state))["drone_separation"] == 0
    assert counts(stopped_at(4.0, truth=fall, states=no_state, calls=[]))["drone_separation"] == 1


def test_an_emergency_call_the_swarm_did_not_act_on_is_a_service_outcome_violation():
    states = (np.array([0.0, 1.0, 12.0]), ["IDLE", "FOLLOW", "LAND"])
    res = check_session(stopped_at(4.0, states=states), BOUNDS, LO, HI)
    assert res["counts"]["service_outcome"] == 1 and "did not enter EMERGENCY" in res["violations"][0]["detail"]
    # Already stopped: the call is refused ("already stopped"), the swarm is in EMERGENCY: fine.
    calls = [ServiceCall(5.0, 5.01, "emergency", None, False, "already stopped")]
    assert counts(stopped_at(4.0, calls=calls, states=STOP_STATES))["service_outcome"] == 0


def swarm_answer(name):
    """What the swarm core answers a set_topology with this name (the swarm node trims blanks first)."""
    sup = Supervisor(PARAMS, 2, now_s=0.0)
    return sup.set_topology(name.strip(), 0.0)


def topology_record(calls, shown):
    """A clean session with these set_topology calls; /dandelion/state's topology: shown [(t, name)]."""
    return record(services=calls, topology=(np.array([t for t, _ in shown]), [nm for _, nm in shown]))


@pytest.mark.parametrize("name", BAD_TOPOLOGIES)
def test_a_bad_set_topology_refused_by_the_swarm_with_its_name_and_the_topology_kept_passes(name):
    ok, msg = swarm_answer(name)
    assert not ok
    rec = topology_record([ServiceCall(5.0, 5.01, "set_topology", name, ok, msg)], [(0.0, "star"), (8.0, "star")])
    assert check_session(rec, BOUNDS, LO, HI)["violations"] == []


def test_a_bad_set_topology_accepted_unnamed_or_that_changes_the_topology_is_flagged():
    name = "pentagram"
    _, msg = swarm_answer(name)
    keep = [(0.0, "star"), (8.0, "star")]

    def outcome(call, shown=keep):
        return check_session(topology_record([call], shown), BOUNDS, LO, HI)

    res = outcome(ServiceCall(5.0, 5.01, "set_topology", name, True, "follow controller is now pentagram"))
    assert res["counts"]["service_outcome"] == 1 and "accepted a topology" in res["violations"][0]["detail"]
    res = outcome(ServiceCall(5.0, 5.01, "set_topology", name, False, "no"))
    assert res["counts"]["service_outcome"] == 1 and "does not name it" in res["violations"][0]["detail"]
    res = outcome(ServiceCall(5.0, 5.01, "set_topology", name, False, msg), [(0.0, "star"), (5.02, "ring")])
    assert res["counts"]["service_outcome"] == 1 and "from 'star' to 'ring'" in res["violations"][0]["detail"]
    # The topology changes later, after an accepted good set_topology: not the bad call's doing.
    calls = [ServiceCall(5.0, 5.01, "set_topology", name, False, msg),
             ServiceCall(7.0, 7.01, "set_topology", "ring", True, "follow controller is now ring")]
    rec = topology_record(calls, [(0.0, "star"), (7.02, "ring")])
    assert check_session(rec, BOUNDS, LO, HI)["violations"] == []


def test_a_good_set_topology_must_be_accepted_and_shown_on_the_state():
    ok, msg = swarm_answer("ring")
    assert ok
    call = ServiceCall(5.0, 5.01, "set_topology", "ring", ok, msg)
    assert counts(topology_record([call], [(0.0, "star"), (5.02, "ring")]))["service_outcome"] == 0
    assert counts(topology_record([call], [(0.0, "star"), (6.0, "ring")]))["service_outcome"] == 1
    # Shown for a moment and then the old one again: not in effect.
    assert counts(topology_record([call], [(0.0, "star"), (5.02, "ring"), (5.1, "star")]))["service_outcome"] == 1
    refused = ServiceCall(5.0, 5.01, "set_topology", "ring", False, "unknown")
    assert counts(topology_record([refused], [(0.0, "star")]))["service_outcome"] == 1


def test_a_call_without_an_answer_is_flagged():
    call = ServiceCall(5.0, 10.0, "reset", None, None, "timeout exceeded while waiting for service")
    res = check_session(record(services=[call]), BOUNDS, LO, HI)
    assert res["counts"]["service_outcome"] == 1 and "no answer" in res["violations"][0]["detail"]


def test_an_accepted_land_call_has_the_land_s_bound_unless_a_takeoff_follows():
    call = ServiceCall(3.0, 3.01, "land", None, True, "FOLLOW -> LAND")
    late = {"cf1": hover(0.0, 0.0, up=(1.0, 3.0 + BOUNDS.land_s + 1.0)), "cf2": hover(0.3, 0.0, up=(1.0, 4.0))}
    res = check_session(record(truth=late, services=[call], t_land=29.0), BOUNDS, LO, HI)
    assert res["counts"]["landing_bound"] == 1 and "land request at 3.00 s" in res["violations"][0]["detail"]
    again = (np.array([0.0, 1.0, 3.0, 6.0]), ["IDLE", "FOLLOW", "LAND", "TAKEOFF"])
    assert counts(record(truth=late, services=[call], t_land=29.0, states=again))["landing_bound"] == 0
