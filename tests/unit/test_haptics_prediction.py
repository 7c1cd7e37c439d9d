"""Predicted contacts (dandelion.haptics.prediction + the renderer's correction rules), in stepped time: the
commands go out so that command + the drone's felt latency lands on contact + aim + the pattern's onsets."""
import math
import os

import pytest

from dandelion.haptics import load_config
from dandelion.haptics.player import Player, RecordingActuator
from dandelion.haptics.prediction import LatencyModel
from dandelion.haptics.renderer import HapticRenderer

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CFG = load_config(os.path.join(ROOT, "config", "haptics.yaml"))
DRONE = {f.name: f.drone for f in CFG.fingers}


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def rig(latency=None, aim_s=0.01):
    clock = Clock()
    act = RecordingActuator(clock)
    player = Player(act, clock)
    lat = latency or LatencyModel(prior_s=0.04)
    return clock, act, player, HapticRenderer(CFG, player, latency=lat, aim_s=aim_s)


def run_until(clock, player, t_end):
    """Step the clock to every due time up to t_end (exact: each event runs at its due time)."""
    while True:
        nxt = player.next_due()
        if nxt is None or nxt > t_end:
            clock.t = t_end
            return
        clock.t = max(clock.t, nxt)
        player.run_due(clock.t)


def first_on(act):
    out = {}
    for c in act.commands:
        if c.on and c.drone not in out:
            out[c.drone] = c.t_s
    return out


def test_latency_model_prior_update_and_outliers():
    m = LatencyModel(prior_s=0.04, window=3, max_sample_s=0.5)
    assert m.latency("cf1") == 0.04
    m.command_sent("cf1", 1.0)
    m.command_sent("cf1", 1.2)             # the motor is already on: the open sample keeps its send time
    assert m.felt_onset("cf1", 1.06) == pytest.approx(0.06)
    assert m.latency("cf1") == pytest.approx(0.06)
    m.command_sent("cf1", 1.5)
    m.felt_onset("cf1", 1.54)
    assert m.latency("cf1") == pytest.approx(0.05)         # median of 60, 40 ms
    assert m.felt_onset("cf1", 2.0) is None            # no command open
    m.command_sent("cf1", 3.0)
    assert m.felt_onset("cf1", 4.0) is None and m.latency("cf1") == pytest.approx(0.05)   # 1 s: not this one
    for t0, lag in ((5.0, 0.04), (6.0, 0.30), (7.0, 0.05), (8.0, 0.045)):   # one stall among them
        m.command_sent("cf1", t0)
        m.felt_onset("cf1", t0 + lag)
    assert m.latency("cf1") == pytest.approx(0.05)         # median of the last 3: 300, 50, 45 ms
    m.command_sent("cf1", 9.0, 100.0)
    m.felt_onset("cf1", 9.2)
    assert m.latency("cf1", 100.0) == pytest.approx(0.2) and m.latency("cf1") == pytest.approx(0.05)
    m.command_sent("cf2", 5.0)
    m.felt_offset("cf2")                   # cut before it was felt: the sample is dropped
    assert m.felt_onset("cf2", 5.05) is None and m.latency("cf2") == 0.04
    with pytest.raises(ValueError):
        LatencyModel(window=0)


def test_prediction_puts_each_felt_onset_on_contact_plus_the_pattern_onset():
    clock, act, player, r = rig()
    out = r.begin("rigid", "right", time_to_contact_s=0.2)
    assert not out.refused
    run_until(clock, player, 0.8)
    sent = first_on(act)
    onset = {"index": 0.0, "middle": 0.15, "ring": 0.30}            # rigid right: ranks 0, 1, 2 x 0.15 s
    for f, o in onset.items():
        assert sent[DRONE[f]] == pytest.approx(0.2 + 0.01 + o - 0.04)
        assert sent[DRONE[f]] + 0.04 == pytest.approx(0.2 + 0.01 + o)   # felt = contact + aim + onset
    # pulses keep their length: every switch-off 0.3 s after its switch-on
    for d in sent:
        offs = [c.t_s for c in act.commands if not c.on and c.drone == d]
        assert offs[0] == pytest.approx(sent[d] + 0.3)


def test_per_drone_latency_moves_each_command_by_its_own_latency():
    lat = LatencyModel(prior_s=0.04, window=1)
    for d, L in (("cf1", 0.03), ("cf2", 0.09)):
        lat.command_sent(d, 0.0, 100.0)
        lat.felt_onset(d, L)
    lat.command_sent("cf3", 0.0, 8.0)          # another texture's latency does not count for rigid
    lat.felt_onset("cf3", 0.2)
    clock, act, player, r = rig(lat)
    r.begin("rigid", "right", time_to_contact_s=0.3)
    run_until(clock, player, 1.0)
    sent = first_on(act)
    felt = {d: sent[d] + lat.latency(d, 100.0) for d in sent}
    assert lat.latency("cf3", 100.0) == 0.04 and lat.latency("cf3", 8.0) == pytest.approx(0.2)
    assert felt["cf1"] == pytest.approx(0.31) and felt["cf2"] == pytest.approx(0.46) and felt["cf3"] == pytest.approx(0.61)


def test_prediction_shorter_than_the_latency_keeps_the_direction_delays():
    clock, act, player, r = rig()
    r.begin("rigid", "right", time_to_contact_s=0.01)           # 10 ms ahead, 40 ms latency, 10 ms aim
    run_until(clock, player, 0.6)
    sent = first_on(act)
    assert sent["cf1"] == 0.0                                   # at once: felt 20 ms late
    assert sent["cf2"] - sent["cf1"] == pytest.approx(0.15) and sent["cf3"] - sent["cf1"] == pytest.approx(0.30)


def test_a_real_begin_before_anything_went_out_moves_every_finger_to_the_real_time():
    clock, act, player, r = rig()
    pred = r.begin("elastic", "left", time_to_contact_s=0.5)
    run_until(clock, player, 0.1)
    assert act.commands == []
    real = r.begin("elastic", "left")
    assert real.contact_id == pred.contact_id and set(real.corrected) == {"index", "middle", "ring"}
    run_until(clock, player, 1.0)
    sent = first_on(act)
    # felt at 0.1 + aim + onset: ring (rank 0) at once, 20 ms late; middle and index led by the 40 ms latency
    assert sent["cf3"] == pytest.approx(0.1)
    assert sent["cf2"] == pytest.approx(0.1 + 0.01 + 0.2 - 0.04) and sent["cf1"] == pytest.approx(0.1 + 0.01 + 0.4 - 0.04)
    assert len([c for c in act.commands if c.on]) == 3           # once each, no copies from the prediction


def test_a_real_begin_after_the_first_finger_started_keeps_it_and_moves_the_rest():
    clock, act, player, r = rig()
    r.begin("rigid", "right", time_to_contact_s=0.2)          # index at 0.17, middle 0.32, ring 0.47
    run_until(clock, player, 0.25)
    assert list(first_on(act)) == ["cf1"]
    real = r.begin("rigid", "right")                           # the hand arrived later than predicted
    assert set(real.corrected) == {"middle", "ring"}
    run_until(clock, player, 1.0)
    sent = first_on(act)
    assert sent["cf1"] == pytest.approx(0.17)
    assert sent["cf2"] == pytest.approx(0.25 + 0.01 + 0.15 - 0.04) and sent["cf3"] == pytest.approx(0.25 + 0.01 + 0.30 - 0.04)
    assert len([c for c in act.commands if c.on and c.drone == "cf1" and c.t_s < 0.6]) == 1   # not restarted


def test_a_real_begin_that_confirms_the_prediction_changes_nothing():
    clock, act, player, r = rig()
    r.begin("rigid", "right", time_to_contact_s=0.2)
    run_until(clock, player, 0.2)
    r.begin("rigid", "right")                                  # the hand arrived when predicted
    run_until(clock, player, 1.0)
    sent = first_on(act)
    assert (sent["cf1"], sent["cf2"], sent["cf3"]) == pytest.approx((0.17, 0.32, 0.47))


def test_end_cancels_a_prediction_and_a_later_begin_plays_normally():
    clock, act, player, r = rig()
    r.begin("soft", "forward", time_to_contact_s=0.3)
    run_until(clock, player, 0.1)
    r.end()
    run_until(clock, player, 1.0)
    assert act.commands == []
    out = r.begin("soft", "forward")
    assert out.corrected == ()
    run_until(clock, player, 1.01)
    assert {c.drone for c in act.commands if c.on} == {"cf1", "cf3"}   # rank 0 of forward at once


def test_a_real_begin_of_another_pattern_replaces_the_prediction():
    clock, act, player, r = rig()
    r.begin("rigid", "right", time_to_contact_s=0.3)
    run_until(clock, player, 0.05)
    out = r.begin("soft", "left")
    assert out.corrected == () and out.plan.name == "SL"
    run_until(clock, player, 0.06)
    assert [c.freq_hz for c in act.commands if c.on] == [3.3]       # ring first, soft


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_bad_time_to_contact_is_refused_and_nothing_plays(bad):
    clock, act, player, r = rig()
    out = r.begin("rigid", "right", time_to_contact_s=bad)
    assert out.plan is None and "time_to_contact_s" in out.refused
    run_until(clock, player, 1.0)
    assert act.commands == []


def test_without_prediction_the_schedule_is_the_plan():
    clock, act, player, r = rig()
    r.begin("rigid", "right")
    run_until(clock, player, 0.6)
    sent = first_on(act)
    assert (sent["cf1"], sent["cf2"], sent["cf3"]) == pytest.approx((0.0, 0.15, 0.30))
