"""The ROS fault bench's checks (dandelion.faults.bag_checks) on synthetic sessions: a clean one passes, and
each invariant is shown to fail when its rule is broken."""
import numpy as np
import pytest

from dandelion.core.supervisor import SwarmParams
from dandelion.faults.bag_checks import EMERGENCY_S, SessionRecord, check_session, ros_bounds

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
    sp = {n: (st.copy(), np.column_stack([np.interp(st, *[truth[n][0], truth[n][1][:, k]]) for k in range(3)]
                                         + [np.zeros((len(st), 7))])) for n in names}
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
