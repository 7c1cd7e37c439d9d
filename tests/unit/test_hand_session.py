"""Scripted hand trajectories and sessions: shapes, continuity, the square's figures
(docs/control.md "Square experiment"), the Unity events on the script clock and the barrier that waits for the swarm."""
import numpy as np
import pytest

from dandelion.sim import hand, session
from dandelion.sim.session import BEGIN, END, ScriptClock, build


def finite_diff_speed(traj, t, h=1e-4):
    return (traj.position(t + h) - traj.position(t - h)) / (2 * h)


def test_rest_to_rest_trapezoid_and_triangle():
    from dandelion.core.motion_profile import along, rest_to_rest
    dur, vp = rest_to_rest(0.4, 1.2, 0.61)
    assert vp == 0.61 and dur == pytest.approx(0.4 / 0.61 + 0.61 / 1.2)
    dur, vp = rest_to_rest(0.1, 1.2, 0.61)          # too short for the plateau
    assert vp == pytest.approx(np.sqrt(0.12)) and dur == pytest.approx(2 * np.sqrt(0.1 / 1.2))
    assert along(dur, 0.1, 1.2, vp, dur) == (pytest.approx(0.1), pytest.approx(0.0))
    s, v = along(np.array([0.0, dur / 2, 2 * dur]), 0.1, 1.2, vp, dur)   # arrays in, arrays out; clamped
    assert np.allclose(s, [0.0, 0.05, 0.1]) and np.allclose(v, [0.0, vp, 0.0])


def test_the_sessions_square_is_the_experiments_leader():
    from dandelion.experiment.trajectory import SquareTrajectory
    from dandelion.sim.session import experiment_square
    start = (-0.5, 0.1, 0.7)
    ours, theirs = experiment_square(start), SquareTrajectory(start_m=start, lead_in_s=0.0)
    assert ours.duration_s == pytest.approx(theirs.duration_s)
    t = np.arange(0.0, theirs.duration_s + 1.0, 0.037)
    p, v = theirs.sample(t)
    assert np.allclose([ours.sample(x)[0] for x in t], p, atol=1e-9)
    assert np.allclose([ours.sample(x)[1] for x in t], v, atol=1e-9)


def test_square_matches_the_spec_figures():
    sq = hand.square(center=(0, 0, 1.0), start_pause_s=0.0)
    t = np.arange(0, sq.duration_s, 0.01)
    p = np.array([sq.position(x) for x in t])
    v = np.array([sq.sample(x)[1] for x in t])
    speed = np.linalg.norm(v[:, :2], axis=1)
    assert p[:, 0].max() == pytest.approx(0.2) and p[:, 1].min() == pytest.approx(-0.2)
    assert np.allclose(p[:, 2], 1.0)
    assert speed.max() == pytest.approx(0.61, abs=1e-9)
    # docs/control.md "Square experiment": ground-truth mean speed about 0.18 m/s over the run
    # (rest-to-rest with 1.17 s pauses).
    assert 0.15 < speed.mean() < 0.21
    assert sq.duration_s == pytest.approx(12 * (0.4 / 0.61 + 0.61 / 1.2 + 1.17))
    # The analytic velocity is the derivative of the position, and position is continuous.
    for x in (0.3, 1.0, 5.55, 20.0):
        assert np.allclose(sq.sample(x)[1], finite_diff_speed(sq, x), atol=1e-3)
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 0.61 * 0.01 + 1e-9
    assert np.allclose(p[-1], sq.position(sq.duration_s + 5))


def test_circle_speed_and_continuity():
    c = hand.Circle(center=(0, 0, 1), radius_m=0.2, speed_m_s=0.3, laps=2, ramp_s=1.0)
    assert np.allclose(c.position(0), [0, 0, 1])
    mid = c.duration_s / 2
    assert np.linalg.norm(c.sample(mid)[1]) == pytest.approx(0.3)
    assert np.linalg.norm(c.sample(0)[1]) == pytest.approx(0) and np.linalg.norm(c.sample(c.duration_s)[1]) < 1e-9
    for x in (0.5, 1.5, mid):
        assert np.allclose(c.sample(x)[1], finite_diff_speed(c, x), atol=1e-3)
    t = np.linspace(0, c.duration_s, 3000)
    r = [np.linalg.norm(c.position(x)[:2] - [-0.2, 0]) for x in t]
    assert np.allclose(r, 0.2)


def test_bad_trajectories_are_refused():
    with pytest.raises(ValueError, match="finite"):
        hand.Path([[0, 0, float("nan")]])
    with pytest.raises(ValueError):
        hand.Circle(radius_m=0)
    with pytest.raises(ValueError, match="unknown session script 'nope'"):
        build("nope")


@pytest.mark.parametrize("name", session.SCRIPTS)
def test_every_script_is_a_whole_session(name):
    s = build(name, start=(0.1, 0.2, 0.9))
    kinds = [(e.kind, e.value) for e in s.events if e.kind == "proximity"]
    assert kinds[0] == ("proximity", True) and kinds[-1] == ("proximity", False)
    assert [b.state for b in s.barriers] == ["FOLLOW"]
    # The hand starts 0.3 m behind the object, is at it when proximity comes, and withdraws at the end.
    on = next(e for e in s.events if e.kind == "proximity" and e.value)
    assert np.allclose(s.hand(on.t_s)[0], [0.1, 0.2, 0.9])
    assert np.allclose(s.hand(0.0)[0], [-0.2, 0.2, 0.9])
    off = next(e for e in s.events if e.kind == "proximity" and not e.value)
    assert np.allclose(s.hand(s.duration_s)[0], s.hand(off.t_s)[0] - [0.3, 0, 0])
    if name in ("short", "demo", "patterns"):   # the four directions bring the hand back where it started
        assert np.allclose(s.hand(off.t_s)[0], [0.1, 0.2, 0.9])
    t = np.arange(0, s.duration_s, 0.01)
    p = np.array([s.hand(x)[0] for x in t])
    assert np.all(np.isfinite(p)) and np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 0.01
    # Contacts come in begin/end pairs.
    contacts = [e for e in s.events if e.kind == "contact"]
    assert [e.event for e in contacts] == [BEGIN, END] * (len(contacts) // 2)


def test_short_session_touches_in_the_four_directions_moving_that_way():
    s = build("short")
    begins = [e for e in s.events if e.kind == "contact" and e.event == BEGIN]
    assert [e.direction for e in begins] == ["forward", "backward", "right", "left"]
    assert {e.surface for e in begins} == {"soft", "rigid", "elastic"}
    for e in begins:
        _, v = s.hand(e.t_s + 0.3)
        assert np.dot(v, session.DIRECTIONS[e.direction]) > 0.05, (e.direction, v)


def test_patterns_session_plays_every_surface_in_every_direction():
    s = build("patterns")
    begins = [e for e in s.events if e.kind == "contact" and e.event == BEGIN]
    assert sorted((e.surface, e.direction) for e in begins) == sorted(
        (t, d) for t in ("soft", "elastic", "rigid") for d in ("forward", "backward", "right", "left"))
    for e in begins:     # the hand moves that way while it touches (a contact's velocity gives the direction)
        _, v = s.hand(e.t_s + 0.2)
        assert np.dot(v, session.DIRECTIONS[e.direction]) > 0.1, (e.direction, v)


def test_events_between_is_half_open():
    s = build("short")
    on = next(e for e in s.events if e.kind == "proximity")
    assert on in s.events_between(on.t_s - 0.01, on.t_s)
    assert on not in s.events_between(on.t_s, on.t_s + 1)
    allev = s.events_between(-1, s.duration_s)
    assert allev == s.events


def test_hand_dropout_script_hides_the_hand_for_a_while():
    s = build("hand_dropout")
    drop = next(e for e in s.events if e.kind == "hand_dropout")
    back = next(e for e in s.events if e.kind == "hand_back")
    assert back.t_s - drop.t_s == pytest.approx(6.0)
    assert s.hand_visible(drop.t_s - 0.01) and not s.hand_visible(drop.t_s + 3) and s.hand_visible(back.t_s)


def test_script_clock_waits_at_the_barrier():
    s = build("short", follow_timeout_s=10.0)
    bar = s.barriers[0]
    c = ScriptClock(s)
    for _ in range(1000):
        c.advance(0.01, "TAKEOFF")
    assert c.t_s == pytest.approx(bar.t_s) and c.waiting_for == bar
    c.advance(0.5, "FOLLOW")
    assert c.t_s == pytest.approx(bar.t_s + 0.5) and c.waiting_for is None and not c.timed_out
    # A barrier that is never met times out after its timeout (in the caller's time) and the clock goes on.
    c2 = ScriptClock(s)
    c2.advance(bar.t_s, "IDLE")
    c2.advance(9.9, "IDLE")
    assert c2.t_s == pytest.approx(bar.t_s)
    c2.advance(0.3, "IDLE")
    assert c2.timed_out == [bar] and c2.t_s == pytest.approx(bar.t_s + 0.2)
    while not c2.done:
        c2.advance(0.5, "IDLE")
    assert c2.t_s >= s.duration_s
