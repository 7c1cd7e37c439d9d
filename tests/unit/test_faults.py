"""The headless fault campaign (dandelion.faults): the plant's firmware rules, the invariant checker, the
per-drone link-loss policies in whole sessions, replay, and a seeded 16-session campaign (every fault kind,
both link-loss policies) that must hold every invariant. The campaign at scale (the same seed's 200 sessions,
or 10,000) is bench/bench_faults.py: `python bench/bench_faults.py --sessions 200 --seed 21 --rate-hz 20`."""
import json
import math

import numpy as np
import pytest

from dandelion.core.setpoint import Setpoints
from dandelion.faults.__main__ import main
from dandelion.faults.campaign import campaign, held_hand, run_session, session_seed, swap_changes
from dandelion.faults.invariants import INVARIANTS, Bounds, Checker
from dandelion.faults.plant import HL, OFF, STREAM, Plant
from dandelion.faults.scenario import FAULT_KINDS, Fault, Scenario
from dandelion.core.supervisor import SwarmParams
from dandelion.sim.watchdog import StreamWatch, stream_watch


def plant(n=2):
    return Plant(np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])[:n], np.random.default_rng(0), substep_s=0.01)


def run(p, t0, t1, dt=0.04):
    t = t0
    while t < t1 - 1e-9:
        t = round(t + dt, 6)
        p.step(t, dt)
    return t


def test_watchdog_rule_matches_the_firmware_thresholds():
    assert stream_watch(0.4) is StreamWatch.TRACK
    assert stream_watch(0.6) is StreamWatch.LEVEL_OUT
    assert stream_watch(2.1) is StreamWatch.SHUTDOWN


def test_plant_streamed_drone_levels_out_then_locks_without_setpoints():
    p = plant(1)
    p.takeoff(0.0)
    t = run(p, 0.0, 3.0)
    assert p.mode[0] == HL and abs(p.dyn.position[0, 2] - 0.5) < 0.05
    assert p.stream(t, 0, np.array([0.3, 0.0, 0.6]), np.zeros(3), np.zeros(3))
    t = run(p, t, t + 1.0)                       # 1 s without a new setpoint: levelled out, still up
    assert p.mode[0] == STREAM and p.dyn.motors_on[0] and p.dyn.position[0, 2] > 0.4
    t = run(p, t, t + 1.2)                       # past 2 s: motors off, locked, falling
    assert p.mode[0] == OFF and not p.dyn.motors_on[0] and p.locked[0]
    p.takeoff(t)
    assert not p.dyn.motors_on[0]                # a locked drone does not take off


def test_plant_high_level_hover_has_no_watchdog_and_dead_links_carry_nothing():
    p = plant(2)
    p.takeoff(0.0)
    p.link[1] = "dead"
    t = run(p, 0.0, 10.0)
    assert p.dyn.motors_on.all() and p.mode == [HL, HL]          # hovering on the HL commander, both
    assert not p.stream(t, 1, np.zeros(3), np.zeros(3), np.zeros(3))
    p.land(t)
    p.emergency_stop(t)
    assert not p.dyn.motors_on[0] and p.dyn.motors_on[1]         # the dead link heard neither


def test_checker_flags_each_kind_once_per_episode():
    params = SwarmParams.from_dict({}, "test")
    b = Bounds.from_params(params, 0.04)
    assert b.drone_separation_m == pytest.approx(0.10) and b.hand_separation_m == pytest.approx(0.15)
    c = Checker(b, params.control.safety.geofence_min_m, params.control.safety.geofence_max_m)
    hand = np.array([0.0, 0.0, 0.7])
    close = np.array([[0.5, 0.0, 1.0], [0.5, 0.05, 1.0], [0.05, 0.0, 0.75]])
    for t in (1.0, 1.04):
        c.poses(t, close, np.ones(3, bool), hand, emergency=False)
    c.poses(1.08, close + [[0, 0, 0], [0, 1, 0], [1, 0, 0]], np.ones(3, bool), hand, emergency=False)
    c.poses(1.12, close, np.ones(3, bool), hand, emergency=False)           # a second episode
    c.poses(1.16, close, np.ones(3, bool), hand, emergency=True)            # not counted in EMERGENCY
    sp = Setpoints(np.array([[np.nan, 0, 1], [0, 0, 9.0], [0, 0, 1]]))
    c.setpoints(1.2, sp, np.array([True, True, False]))
    counts = c.summary_counts()
    assert counts["drone_separation"] == 2 and counts["hand_separation"] == 2
    assert counts["nonfinite_setpoint"] == 1 and counts["geofence"] == 1
    assert set(counts) == set(INVARIANTS)


def _scenario(seed, link_loss, faults):
    sc = Scenario.generate(seed, link_loss=link_loss, max_faults=0)
    barrier = sc.session.barriers[0].t_s             # the script's clock waits here for FOLLOW
    sc.faults = [Fault(k, barrier + dt, dur, subj, val) for k, dt, dur, subj, val in faults]
    return sc


@pytest.mark.parametrize("policy", ["land_swarm", "land_drone"])
def test_a_link_that_dies_in_follow_under_each_policy(policy):
    sc = _scenario(5, policy, [("link_die", 1.0, 0.0, 1, None), ("contact_storm", 1.2, 1.5, None, 120)])
    trace = []
    r = run_session(sc, trace)
    assert r["violations"] == []
    text = "\n".join(trace)
    if policy == "land_swarm":
        assert "FOLLOW -> LAND (link_lost[1]" in text
    else:
        assert "driver land_drone drone 1: link_lost[1]" in text and "the others go on" in text
        assert "driver land: proximity gone" in text                  # the session ended as scripted
    assert r["counts"]["contacts"] >= 120


def test_a_hung_link_that_comes_back_gets_its_drone_landed():
    sc = _scenario(9, "land_drone", [("link_hang", 1.0, 1.5, 0, None)])
    trace = []
    r = run_session(sc, trace)
    assert r["violations"] == []
    assert any("driver land_drone drone 0: link_up[0]" in l for l in trace)


def test_sessions_replay_exactly():
    sc1 = Scenario.generate(session_seed(4, 17))
    sc2 = Scenario.generate(session_seed(4, 17))
    assert [f.describe() for f in sc1.faults] == [f.describe() for f in sc2.faults]
    r1, r2 = run_session(sc1), run_session(sc2)
    assert r1["sim_s"] == r2["sim_s"] and r1["counts"] == r2["counts"]
    assert r1["min_drone_separation_m"] == r2["min_drone_separation_m"]


def test_replay_command_prints_the_session(capsys):
    assert main(["replay", "--seed", "2", "--index", "132"]) == 0
    out = capsys.readouterr().out
    assert "link_hang" in out and "0 violation(s)" in out


def test_seeded_campaign_holds_every_invariant(tmp_path):
    # The first 16 sessions of seed 21 try every fault kind under both link-loss policies (the bench runs on).
    s = campaign(16, seed=21, out_dir=str(tmp_path), rate_hz=20.0, jobs=1, progress=None)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sessions"] == 16 and set(summary["violations_per_invariant"]) == set(INVARIANTS)
    assert all(summary["faults_per_kind"][k] > 0 for k in FAULT_KINDS)          # every kind was tried
    assert summary["link_loss"].keys() == {"land_swarm", "land_drone"}
    assert summary["faults_injected"] > 30 and summary["totals"]["ticks"] > 5_000
    assert math.isfinite(summary["min_drone_separation_m"])
    assert s["violating_sessions"] == 0, "\n".join(s["replay"]) + "\n" + (tmp_path / "violations.jsonl").read_text()


@pytest.mark.parametrize("index", (1046, 3354))
def test_a_pair_held_apart_flies_no_feed_forward_into_each_other(index):
    """Seed 1, 10,000-session campaign: 1046 (no fault) crossed the two inner drones of four in the approach
    (their formation points swap sides); the safety filter held their setpoints 0.15 m apart, but each one's
    feed-forward still pointed at the other and the drones met at 0.098 m. 3354: the same in FOLLOW (0.099 m).
    A pushed pair now keeps no feed-forward into each other (SafetyFilter, docs/safety.md)."""
    r = run_session(Scenario.generate(session_seed(1, index)))
    assert r["violations"] == []


def test_no_takeoff_into_a_hand_over_the_pads():
    """Seed 1, 10,000-session campaign: 2047 ended a session with a reset while the hand moved over a landed
    drone; the next takeoff flew that drone straight up 0.130 m from the hand. The takeoff now waits for the
    hand to move off (Supervisor: the hand over a resting drone counts as that drone's mocap stale)."""
    r = run_session(Scenario.generate(session_seed(1, 2047)))
    assert r["violations"] == []


def test_a_drone_lost_in_flight_is_landed_when_its_link_is_back_after_the_session():
    """Seed 1, 10,000-session campaign: 4131 lost its only flying drone's link in the takeoff; the session
    counted as landed on that drone's frozen pose, and when its link came back (IDLE) nothing landed it: it
    hovered on the high-level commander to the end (landing bound). It is landed now."""
    r = run_session(Scenario.generate(session_seed(1, 4131)))
    assert r["violations"] == []


def test_the_follow_formation_does_not_hang_from_a_drone_sitting_out():
    """Seed 1, 10,000-session campaign: 1321 (tree, four drones) had its hub sit the session out on the
    ground (a hung link); the follow references of the others started from it and dragged them low and
    sideways, one 0.143 m from the hand. A drone out of the swarm now starts at its formation point."""
    r = run_session(Scenario.generate(session_seed(1, 1321)))
    assert r["violations"] == []


@pytest.mark.parametrize("index", (2958, 7570, 9170))
def test_a_critical_battery_in_the_proximity_tick_keeps_its_drone_down(index):
    """Seed 1, 10,000-session campaign: in each, a critical battery arrived in the same tick as proximity and
    the takeoff went out for every drone before the drop was applied (dropped_relaunched), as in 1851; the
    Supervisor now fires a tick's drone-health events first."""
    r = run_session(Scenario.generate(session_seed(1, index)))
    assert r["violations"] == []


@pytest.mark.parametrize("seed,index", [(1, i) for i in (22, 52, 95, 117, 118, 303, 349, 404, 434, 552, 733, 779, 826,
                                                          7454)]
                         + [(2, i) for i in (116, 202, 246, 258, 318, 385, 487)])
def test_sessions_the_campaign_found_violating_now_hold(seed, index):
    """Seed 1 of the campaign: 303 cleared the drones of a swapped hand's pose and landed one straight down by
    the real hand (0.132 m); 404 took off a drone whose pose had jumped on the ground (0.066 m from its
    neighbour); 552 approached a frozen hand pose through the real hand (0.023 m); 117 and 118 flew on along
    the velocity feed-forward of a setpoint held off the hand (0.144, 0.147 m). 22, 52 and 95 broke with
    earlier versions of these fixes. Seed 1: 434 and seed 2: 116, 202 landed a drone blind (its own mocap
    stale) straight down over the fingers; seed 1: 349 and seed 2: 258, 318 had the hand come under a drone
    the high-level commander was landing (the hand moved on, or showed up there after being unseen or
    swapped); seed 1: 733 landed two drones 0.12 m apart horizontally, which met on the floor (0.097 m);
    seed 1: 826 and seed 2: 487 (no fault) approached the hand's keep-out at ~0.4 m/s and overshot into it
    on momentum (0.149, 0.150 m); seed 1: 779 and seed 2: 246, 385 followed a hand pose a marker swap moved
    0.3–0.45 m in one sample (or back), through the real hand or into a swapped pose among the drones.
    Seed 1: 7454 was the plant's: a drone's marker swap bent its onboard estimate although its link was hung.
    docs/safety.md has the mechanisms."""
    r = run_session(Scenario.generate(session_seed(seed, index)))
    assert r["violations"] == []


def test_a_stream_takes_a_landing_drone_back_only_after_the_drivers_margin():
    p = plant(1)
    p.takeoff(0.0)
    t = run(p, 0.0, 3.0)
    p.land(t)
    up = np.array([0.2, 0.0, 0.5])
    assert p.stream(t + 0.05, 0, up, np.zeros(3), np.zeros(3))     # acknowledged, but the driver holds it back
    assert p.mode[0] == HL and p.held_back == 1
    assert p.stream(t + 0.15, 0, up, np.zeros(3), np.zeros(3))
    assert p.mode[0] == STREAM and np.allclose(p.ref[0], up)


def test_a_marker_swap_reaches_the_onboard_estimate_only_over_a_live_link():
    p = plant(1)
    p.takeoff(0.0)
    t = run(p, 0.0, 3.0)
    p.link[0] = "hung"
    p.extpos_offset[0] = [0.3, 0.0, 0.0]
    t = run(p, t, t + 0.5)
    assert np.allclose(p.estimate_offset[0], 0.0)         # no extpos over a hung link: the estimate is unbent
    p.link[0] = "ok"
    run(p, t, t + 0.1)
    assert np.allclose(p.estimate_offset[0], [0.3, 0.0, 0.0])


@pytest.mark.parametrize("index", [7496, 2241])
def test_hand_swaps_the_drones_could_not_follow_are_held_against_the_hand_they_kept_off(index):
    """The checker's bookkeeping, seed 1: 7496's hand swap lasted 0.15 s, which the hand gate rightly never
    took, and 1 s after it began the checker held the drones against the swapped pose (a violation of 0.13 m
    against a pose nobody followed); 2241's two hand swaps overlapped and the second replaced the first in the
    checker, so the pose it held against jumped by the first's offset. Every change of the reported offset now
    counts, and a pose is held only once it has lasted SWAP_SETTLE_S."""
    r = run_session(Scenario.generate(session_seed(1, index)))
    assert r["violations"] == []


def test_an_ended_hand_swap_is_held_where_it_was_last_reported():
    """The checker's pose to hold the drones off around a hand marker swap (held_hand): the true hand until
    the swap has lasted SWAP_SETTLE_S, then the reported pose (moving with the hand); after the swap ends, for
    SWAP_SETTLE_S, the swapped pose where the stream last reported it, then the true hand. Seed 1: 8000 held
    the drones for that second against the true hand plus the offset, a pose moving on with the hand that no
    stream reported (the core kept the last swapped pose and the real one): 0.147 m from nothing."""
    off = np.array([0.2, 0.3, 0.25])

    def hand(t):
        return np.array([0.2 * t, 0.0, 0.7])
    changes = swap_changes([(1.0, 3.0, off)], hand_at=hand)
    assert np.allclose(held_hand(changes, 1.5, hand(1.5)), hand(1.5))            # not settled: the real hand
    assert np.allclose(held_hand(changes, 2.5, hand(2.5)), hand(2.5) + off)      # the reported pose
    assert np.allclose(held_hand(changes, 3.5, hand(3.5)), hand(3.0) + off)      # ended: where it stopped
    assert np.allclose(held_hand(changes, 4.5, hand(4.5)), hand(4.5))            # settled back
    short = swap_changes([(1.0, 1.5, off)], hand_at=hand)                         # too short to follow
    assert all(np.allclose(held_hand(short, t, hand(t)), hand(t)) for t in (1.2, 1.7, 2.6))
    r = run_session(Scenario.generate(session_seed(1, 8000)))
    assert r["violations"] == []


def test_a_drone_the_watchdog_stopped_counts_as_lost_though_its_link_is_back():
    """Seed 1: 5578. A 2.00 s link hang: the firmware's watchdog stopped the drone's motors as the link came
    back, and it fell past the hand (0.071 m). Nothing can steer a drone the watchdog locked, so the checker
    records its distance as a lost drone's (min_lost_drone_hand_m), not as a separation the core broke."""
    r = run_session(Scenario.generate(session_seed(1, 5578)))
    assert r["violations"] == []
    assert r["min_lost_drone_hand_m"] < 0.15


def test_a_blind_drone_re_aimed_clear_of_the_hand_moves_on_from_where_it_flew():
    """Seed 1: 4117. A drone blind for 3.9 s had moved clear of the hand on its estimate when the hand moved
    on toward it; its new target was chosen from where it was last seen (back in the hand's column), across a
    neighbour, and the two met at 0.100 m. It is chosen from where its setpoint took it now (0.19 m)."""
    r = run_session(Scenario.generate(session_seed(1, 4117)))
    assert r["violations"] == []
    assert r["min_drone_separation_m"] > 0.15


@pytest.mark.parametrize("index", (4624, 8715, 9822))
def test_hand_swaps_ending_or_starting_with_the_hand_coming_at_a_drone_hold(index):
    """Seed 1: around a hand marker swap (4624 as it began, 8715 and 9822 after it ended) the hand's stream was
    held back, the safety filter kept a drone's setpoint on the keep-out sphere of the held-back pose, and that
    pose came at the drone at 0.12–0.2 m/s: the drone, lagging the setpoint the sphere pushed, ended
    0.137–0.143 m from it. The keep-out's lead (safety.hand_lead_s) pushes such a setpoint ahead."""
    r = run_session(Scenario.generate(session_seed(1, index)))
    assert r["violations"] == []
    assert r["min_hand_separation_m"] > 0.17
