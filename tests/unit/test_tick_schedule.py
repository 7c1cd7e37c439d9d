"""The swarm loop's tick schedule (dandelion.core.tick_schedule) in stepped time: when a tick is due on the
clock and on the hands' samples, and the bounds that keep the hand trigger a control loop."""
import pytest

from dandelion.config import ConfigError
from dandelion.core.params import FollowParams
from dandelion.core.tick_schedule import TickSchedule, parse_trigger

P = 0.01   # 100 Hz


def run(schedule, samples, until_s, dt=1e-4):
    """Step a loop that ticks whenever the schedule says so; samples: {hand: [arrival times]}. The tick times."""
    pending = sorted((t, h) for h, ts in samples.items() for t in ts)
    ticks, last, t = [], -1.0, 0.0
    while t < until_s:
        while pending and pending[0][0] <= t:
            schedule.sample(pending.pop(0)[1], t)
        if t >= schedule.due(last, t):
            schedule.started(last, t)
            ticks.append(t)
            last = t
        t = round(t + dt, 6)
    return ticks


def test_timer_ticks_every_period_whatever_the_hand_does():
    s = TickSchedule(100.0, "timer")
    ticks = run(s, {"hand": [0.0034 + k * P for k in range(20)]}, 0.2)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert gaps == pytest.approx([P] * len(gaps), abs=2e-4)
    assert s.hand_ticks == 0


def test_hand_ticks_at_each_sample_so_no_sample_waits_for_the_loop_phase():
    s = TickSchedule(100.0, "hand")
    arrivals = [0.0034 + k * P for k in range(30)]
    ticks = run(s, {"hand": arrivals}, 0.3)
    # after a few ticks of pull-in (each at least 0.8 periods after the last) every tick starts on the
    # sample it answers, within one step
    later = [t for t in ticks if t > 0.05]
    waits = [min(t - a for a in arrivals if a <= t + 1e-9) for t in later]
    assert max(waits) < 2e-4
    assert s.hand_ticks >= 28 and s.clock_ticks == 1


def test_a_timer_tick_would_leave_the_same_samples_waiting_up_to_a_period():
    timer = run(TickSchedule(100.0, "timer"), {}, 0.3)
    arrivals = [0.0034 + k * P for k in range(29)]
    waits = [min(t for t in timer if t >= a) - a for a in arrivals]
    assert min(waits) > 0.006        # 3.4 ms of phase: every sample waited 6.6 ms for its tick


def test_a_stream_faster_than_the_loop_does_not_speed_it_up():
    s = TickSchedule(100.0, "hand")
    ticks = run(s, {"hand": [k * 0.001 for k in range(300)]}, 0.3)    # 1 kHz
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert min(gaps) >= 0.8 * P - 1e-6
    assert len(ticks) <= 0.3 / (0.8 * P) + 2


def test_a_dropped_sample_costs_at_most_a_quarter_period_more():
    s = TickSchedule(100.0, "hand")
    arrivals = [0.002 + k * P for k in range(30) if k not in (10, 11, 17)]
    ticks = run(s, {"hand": arrivals}, 0.3)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert max(gaps) <= 1.25 * P + 2e-4
    assert s.clock_ticks >= 3


def test_a_lost_hand_leaves_the_loop_on_the_clock():
    s = TickSchedule(100.0, "hand")
    ticks = run(s, {"hand": [0.002 + k * P for k in range(5)]}, 0.3)
    late = [t for t in ticks if t > 0.1]
    gaps = [b - a for a, b in zip(late, late[1:])]
    assert gaps and gaps == pytest.approx([P] * len(gaps), abs=2e-4)


def test_two_hands_tick_once_both_samples_of_a_frame_are_in():
    s = TickSchedule(100.0, "hand")
    left = [0.003 + k * P for k in range(30)]
    right = [t + 0.0015 for t in left]
    ticks = run(s, {"left": left, "right": right}, 0.3)
    later = [t for t in ticks if t > 0.05]
    assert all(min(abs(t - r) for r in right) < 2e-4 for t in later)    # on the second sample, not the first
    assert len(later) == pytest.approx(len([r for r in right if r > 0.05]), abs=1)


def test_the_trigger_is_validated_in_config():
    assert parse_trigger(" Hand ") == "hand"
    assert FollowParams.from_dict({}).loop_trigger == "timer"
    assert FollowParams.from_dict({"loop_trigger": "hand"}).loop_trigger == "hand"
    with pytest.raises(ConfigError, match="follow.loop_trigger.*'tick'"):
        FollowParams.from_dict({"loop_trigger": "tick"})
    with pytest.raises(ValueError):
        TickSchedule(100.0, "hand", min_gap_frac=1.5)
