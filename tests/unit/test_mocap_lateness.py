"""Late hand samples (dandelion.mocap.lateness): a backlog that a starved bridge delivers in one burst is
refused, whatever the offset between the source's clock and ours; a steady stream with jitter is not."""
import pytest

from dandelion.mocap.lateness import LateSamples


CLOCK_OFFSET_S = -1234.5          # the Unity machine's clock runs this far from ours


def stream(t0, t1, rate_hz=100.0, delay_s=0.002):
    """(stamp, receive) of a 100 Hz stream stamped by the source and received delay_s later."""
    n = int(round((t1 - t0) * rate_hz))
    return [(t0 + k / rate_hz - CLOCK_OFFSET_S, t0 + k / rate_hz + delay_s) for k in range(n)]


def test_a_steady_stream_with_jitter_is_never_late():
    f = LateSamples(max_late_s=0.25)
    for k, (stamp, rx) in enumerate(stream(0.0, 20.0)):
        assert not f.is_late(stamp, rx + 0.02 * (k % 7) / 7)      # up to 20 ms of jitter
    assert f.refused == 0


def test_a_burst_after_a_stall_is_refused_until_the_stream_is_fresh_again():
    f = LateSamples(max_late_s=0.25)
    for stamp, rx in stream(0.0, 5.0):
        assert not f.is_late(stamp, rx)
    # The bridge starves for 5.6 s: the poses of that time arrive in one 50 ms burst.
    backlog = [(stamp, 10.6 + 0.05 * i / 560) for i, (stamp, _) in enumerate(stream(5.0, 10.6))]
    verdicts = [f.is_late(stamp, rx) for stamp, rx in backlog]
    late = [backlog[i][1] - (backlog[i][0] + CLOCK_OFFSET_S) for i in range(len(backlog))]
    assert verdicts == [x - 0.002 > 0.25 for x in late]           # exactly those more than 0.25 s late
    assert sum(verdicts) > 500 and not any(verdicts[-20:])        # the newest of the burst are fresh
    assert f.refused == sum(verdicts) and f.last_late_s == pytest.approx(late[-1] - 0.002)
    for stamp, rx in stream(11.1, 12.0):                          # fresh again
        assert not f.is_late(stamp, rx)


def test_a_backlog_longer_than_any_window_is_still_late():
    # The reference survives a silence: nothing is received during a stall, so nothing ages it out.
    f = LateSamples(max_late_s=0.25, window_s=30.0)
    for stamp, rx in stream(0.0, 2.0):
        f.is_late(stamp, rx)
    stamp, _ = stream(2.0, 2.01)[0]
    assert f.late_s(stamp, 27.0) == pytest.approx(25.0 - 0.002)


def test_a_clock_step_of_the_source_heals_within_the_window():
    f = LateSamples(max_late_s=0.25, window_s=5.0)
    for stamp, rx in stream(0.0, 3.0):
        f.is_late(stamp, rx)
    # The source's clock steps back by 2 s: every later sample looks 2 s late, until the window forgets.
    refused = [f.is_late(stamp - 2.0, rx) for stamp, rx in stream(3.0, 10.0)]
    assert all(refused[:450]) and not any(refused[-150:])     # 3-8 s refused, fresh from 8 s on
    # A step forward makes samples look early: the reference follows at once.
    assert not any(f.is_late(stamp + 5.0, rx) for stamp, rx in stream(10.0, 11.0))


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="max_late_s"):
        LateSamples(max_late_s=0)
