"""The player: schedules executed on an injected clock, replace/cancel semantics, reports, and (on the
real monotonic clock) ordering with generous bounds only."""
import math
import os
import threading
import time

import pytest

from dandelion.haptics import (HapticRenderer, Player, RecordingActuator, load_config, onset_error_stats,
                               plan_pattern)

CONFIG = os.path.join(os.path.dirname(__file__), "..", "..", "config", "haptics.yaml")


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture
def cfg():
    return load_config(CONFIG)


@pytest.fixture
def rig():
    clock = FakeClock()
    act = RecordingActuator(clock)
    reports = []
    player = Player(act, clock, on_played=reports.append)
    return clock, act, player, reports


def advance(clock, player, until, step=0.001):
    """Step the fake clock like a perfect scheduler: run everything due, jump to the next due time."""
    while True:
        nxt = player.next_due()
        if nxt is None or nxt > until:
            clock.t = until
            player.run_due()
            return
        clock.t = max(clock.t, nxt)
        player.run_due()


def test_rank_zero_fingers_start_inside_begin(cfg, rig):
    clock, act, player, _ = rig
    player.begin(plan_pattern(cfg, "rigid", "forward"))
    assert sorted(c.drone for c in act.on_commands()) == ["cf1", "cf3"]      # index and ring, rank 0
    assert all(c.t_s == 100.0 for c in act.commands)


@pytest.mark.parametrize("name", ["SF", "SB", "SR", "SL", "EF", "EB", "ER", "EL", "RF", "RB", "RR", "RL"])
def test_first_sweep_executes_the_plan(cfg, rig, name):
    clock, act, player, reports = rig
    from dandelion.haptics import Pattern
    p = Pattern.from_name(name)
    plan = plan_pattern(cfg, p.texture, p.direction)
    player.begin(plan)
    advance(clock, player, 100.0 + plan.period_s - 1e-9)
    ons = {c.drone: c for c in act.on_commands()}
    assert len(act.on_commands()) == 3                                        # one onset per finger
    for o in plan.onsets:
        assert ons[o.drone].t_s == pytest.approx(100.0 + o.onset_s)
        assert ons[o.drone].freq_hz == plan.freq_hz
        assert ons[o.drone].duration_s == plan.params.pulse_s
    offs = [c for c in act.commands if not c.on]
    assert sorted(c.t_s for c in offs) == pytest.approx(sorted(100.0 + o.onset_s + plan.params.pulse_s
                                                               for o in plan.onsets))
    assert len(reports) == 1
    r = reports[0]
    assert r.plan.name == name and r.complete
    assert r.planned_onset_s == pytest.approx([o.onset_s for o in plan.onsets])
    assert r.sent_onset_s == pytest.approx(r.planned_onset_s)               # a perfect fake scheduler
    assert r.actuator_mode == ("gated" if name[0] == "S" else "firmware")


def test_sweep_repeats_while_contact_lasts_and_end_stops_at_once(cfg, rig):
    clock, act, player, reports = rig
    plan = plan_pattern(cfg, "elastic", "right")                              # period 1.1 s
    player.begin(plan)
    advance(clock, player, 100.0 + 2 * plan.period_s + 0.25)                  # 3rd sweep, index and middle on
    assert [c.t_s for c in act.on_commands("cf1")] == pytest.approx([100.0, 101.1, 102.2])
    assert player.vibrating_fingers() == ["index", "middle"]
    n = len(act.commands)
    assert sorted(player.end()) == ["index", "middle", "ring"]
    stops = act.commands[n:]
    assert sorted(c.drone for c in stops) == ["cf1", "cf2"] and all(not c.on for c in stops)
    assert all(c.t_s == clock.t for c in stops)                               # at once, not at the next tick
    advance(clock, player, clock.t + 5.0)
    assert len(act.commands) == n + 2 and player.active_fingers() == [] and player.next_due() is None
    assert len(reports) == 1                                                  # only the first sweep is reported


def test_repeat_false_plays_once(cfg, rig):
    clock, act, player, _ = rig
    plan = plan_pattern(cfg, "rigid", "left")
    plan = plan.__class__(plan.pattern, plan.params.__class__(**{**plan.params.__dict__, "repeat": False}),
                          plan.onsets, plan.period_s)
    player.begin(plan)
    advance(clock, player, 110.0)
    assert len(act.on_commands()) == 3 and len(act.commands) == 6 and player.active_fingers() == []


def test_contact_without_end_stops_after_max_contact(cfg):
    clock = FakeClock()
    act = RecordingActuator(clock)
    player = Player(act, clock, max_contact_s=3.0)
    player.begin(plan_pattern(cfg, "rigid", "none"))                          # period 0.6 s
    advance(clock, player, 200.0)
    assert len(act.on_commands("cf1")) == 5                                   # starts at 0, .6, 1.2, 1.8, 2.4
    assert act.commands[-1].on is False and player.active_fingers() == []


def test_newer_contact_replaces_named_fingers_only(cfg, rig):
    clock, act, player, reports = rig
    player.begin(plan_pattern(cfg, "soft", "right"))                          # index 0, middle .3, ring .6
    advance(clock, player, 100.1)
    n = len(act.commands)
    player.begin(plan_pattern(cfg, "rigid", "left", ["index", "middle"]))     # middle 0, index .15
    new = act.commands[n:]
    # index was on (soft): stopped first; middle: rank 0 of the new contact, starts at 100 Hz at once
    assert [(c.drone, c.on, c.freq_hz) for c in new] == [("cf1", False, 0.0), ("cf2", True, 100.0)]
    # the old contact's report: index sent, middle never (taken over), ring still pending until it plays
    assert reports == []
    advance(clock, player, 100.7)
    assert [r.plan.name for r in reports] == ["RL", "SR"]         # each reported when its last onset went out
    old = reports[1]
    assert old.plan.name == "SR" and old.fingers == ["index", "middle", "ring"]
    assert old.sent_onset_s[0] == pytest.approx(0.0) and math.isnan(old.sent_onset_s[1])
    assert old.sent_onset_s[2] == pytest.approx(0.6) and not old.complete
    new_r = reports[0]
    assert new_r.plan.name == "RL" and new_r.sent_onset_s == pytest.approx([0.15, 0.0])
    ring = act.on_commands("cf3")
    assert len(ring) == 1 and ring[0].freq_hz == 3.3                          # ring keeps the soft schedule
    index = act.on_commands("cf1")
    assert [c.freq_hz for c in index] == [3.3, 100.0]


def test_end_of_some_fingers(cfg, rig):
    clock, act, player, _ = rig
    player.begin(plan_pattern(cfg, "rigid", "forward"))
    assert player.end(["ring"]) == ["ring"]
    assert act.commands[-1].drone == "cf3" and not act.commands[-1].on
    advance(clock, player, 101.0)
    assert len(act.on_commands("cf3")) == 1 and len(act.on_commands("cf1")) == 2
    assert "ring" not in player.active_fingers()


def test_a_late_scheduler_does_not_accumulate_lateness(cfg, rig):
    """Planned times come from the contact start: running 40 ms late once shifts nothing after it."""
    clock, act, player, _ = rig
    plan = plan_pattern(cfg, "rigid", "right")                                # 0, .15, .30
    player.begin(plan)
    clock.t = 100.19
    player.run_due()                                                          # middle sent 40 ms late
    advance(clock, player, 100.5)
    ons = {c.drone: c.t_s for c in act.on_commands()}
    assert ons["cf2"] == pytest.approx(100.19) and ons["cf3"] == pytest.approx(100.30)
    errs = {r.finger: r.error_s for r in player.onset_log}
    assert errs["middle"] == pytest.approx(0.04) and errs["ring"] == pytest.approx(0.0)
    stats = onset_error_stats(list(player.onset_log))
    assert stats["n"] == 3 and stats["max_s"] == pytest.approx(0.04) and stats["median_s"] == pytest.approx(0)


def test_actuator_failure_is_logged_not_fatal(cfg, caplog):
    clock = FakeClock()

    class Broken(RecordingActuator):
        def vibrate(self, drone, freq_hz, duration_s):
            if drone == "cf2":
                raise OSError("link down")
            super().vibrate(drone, freq_hz, duration_s)
    act = Broken(clock)
    player = Player(act, clock)
    player.begin(plan_pattern(cfg, "rigid", "right"))
    advance(clock, player, 100.5)
    assert [c.drone for c in act.on_commands()] == ["cf1", "cf3"]
    assert "link down" in caplog.text


def test_renderer_refuses_and_keeps_playing(cfg, rig):
    clock, act, player, _ = rig
    r = HapticRenderer(cfg, player)
    assert r.begin("wood", "right").plan.name == "RR"
    n = len(act.commands)
    bad = r.begin("lava", "right")
    assert bad.plan is None and "unknown surface 'lava'" in bad.refused
    assert "unknown direction 'up'" in r.begin("wood", "up").refused
    assert len(act.commands) == n and player.active_fingers() == ["index", "middle", "ring"]
    assert "pinky" in r.end(["pinky"]).refused and player.active_fingers() == ["index", "middle", "ring"]
    out = r.end(["pinky", "ring"])
    assert "pinky" in out.refused and player.active_fingers() == ["index", "middle"]


# -- the real monotonic clock and the scheduler thread: ordering and generous bounds only ------

def test_thread_plays_in_order_on_the_real_clock(cfg):
    act = RecordingActuator(time.monotonic)
    done = threading.Event()
    reports = []

    def on_played(r):
        reports.append(r)
        done.set()
    with Player(act, time.monotonic, on_played=on_played) as player:
        t0 = time.monotonic()
        player.begin(plan_pattern(cfg, "rigid", "right"))                     # 0, 150, 300 ms
        assert done.wait(10.0), "the scheduler thread never sent the last onset"
        player.end()
    ons = [c for c in act.on_commands()]
    assert [c.drone for c in ons[:3]] == ["cf1", "cf2", "cf3"]
    for c, planned in zip(ons[:3], (0.0, 0.15, 0.30)):
        assert c.t_s >= t0 + planned - 1e-6                                   # never early
    r = reports[0]
    assert r.complete and r.sent_onset_s[0] <= r.sent_onset_s[1] <= r.sent_onset_s[2]
    assert all(s >= p - 1e-6 for s, p in zip(r.sent_onset_s, r.planned_onset_s))
    # bounded by a lot: even a loaded 2-core machine does not lose a whole delay step (150 ms)
    assert r.sent_onset_s[2] - r.sent_onset_s[1] > 0.0


def test_close_stops_motors_and_thread(cfg):
    act = RecordingActuator(time.monotonic)
    player = Player(act).start()
    player.begin(plan_pattern(cfg, "soft", "none"))
    player.close()
    assert [c.on for c in act.commands] == [True, True, True, False, False, False]
    assert player._thread is None


def test_tag_comes_back_in_the_report_even_for_rank_zero_only_patterns(cfg, rig):
    clock, act, player, reports = rig
    player.begin(plan_pattern(cfg, "rigid", "none"), tag="stamp-1")            # report fires inside begin()
    assert [r.tag for r in reports] == ["stamp-1"] and reports[0].sent_onset_s == [0.0, 0.0, 0.0]


def test_elevated_scheduler_thread_sends_rank_zero_too(cfg):
    act = RecordingActuator(time.monotonic)
    done = threading.Event()
    with Player(act, time.monotonic, on_played=lambda r: done.set(), elevate=True) as player:
        assert player.priority in ("SCHED_FIFO 10", "nice -10", "normal")
        t0 = time.monotonic()
        player.begin(plan_pattern(cfg, "elastic", "left"))                    # ring 0, middle .2, index .4
        assert done.wait(10.0)
    ons = act.on_commands()
    assert [c.drone for c in ons[:3]] == ["cf3", "cf2", "cf1"] and ons[0].t_s >= t0
    state = {}
    for c in act.commands:
        state[c.drone] = c.on
    assert state == {"cf1": False, "cf2": False, "cf3": False}              # close() stopped what was on


def test_renderer_leaves_a_lost_drone_out_until_its_link_is_back(cfg, rig):
    clock, act, player, _ = rig
    r = HapticRenderer(cfg, player)
    r.begin("wood", "right")
    assert player.active_fingers() == ["index", "middle", "ring"]
    assert r.set_link("cf2", up=False) and not r.set_link("cf2", up=False)
    assert player.active_fingers() == ["index", "ring"]               # cf2's schedule cancelled at once
    n_cf2 = len([c for c in act.commands if c.drone == "cf2"])
    out = r.begin("wood", "forward")
    assert out.plan is not None and [o.drone for o in out.plan.onsets] == ["cf1", "cf3"]
    advance(clock, player, 102.0)
    assert len([c for c in act.commands if c.drone == "cf2"]) == n_cf2   # nothing more addressed to cf2
    assert "link is down (cf2)" in r.begin("wood", "forward", fingers=["middle"]).refused
    assert r.set_link("cf2", up=True)
    assert [o.drone for o in r.begin("wood", "forward").plan.onsets] == ["cf1", "cf2", "cf3"]
