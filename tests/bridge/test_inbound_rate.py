"""The per-client inbound rate (unity_bridge/inbound_rate.py), in stepped time: burst, average, waits."""
import pytest

from unity_bridge.inbound_rate import HeldLog, InboundRate


def drain(r, t, n):
    """Hand on ``n`` messages from time ``t`` as the connection does; returns the times each went."""
    out = []
    while len(out) < n:
        w = r.wait_s(t)
        if w:
            t += w
            continue
        r.take()
        out.append(t)
    return out


def test_a_burst_passes_then_messages_go_at_the_rate():
    r = InboundRate(100.0, 10)
    times = drain(r, 0.0, 30)
    assert times[:10] == [0.0] * 10                                 # the burst, back to back
    gaps = [b - a for a, b in zip(times[10:], times[11:])]
    assert gaps == pytest.approx([0.01] * 19)                       # then evenly, one period apart
    assert r.messages == 30


def test_within_the_rate_never_waits():
    r = InboundRate(100.0, 5)
    for k in range(2000):                                           # 91 Hz against 100 Hz
        assert r.wait_s(k * 0.011) == 0.0
        r.take()


def test_waiting_for_a_batch():
    r = InboundRate(1000.0, 50)
    drain(r, 0.0, 50)                                               # bucket empty at t = 0
    assert r.wait_s(0.0, 16) == pytest.approx(0.016)                # 16 tokens: 16 ms
    assert r.wait_s(0.0, 500) == pytest.approx(0.050)               # never more than the burst


def test_a_flood_averages_the_rate():
    r = InboundRate(1000.0, 200)
    times = drain(r, 0.0, 20200)
    assert times[-1] == pytest.approx(20.0)                         # 200 at once, then 20,000 at 1000/s


def test_a_clock_that_steps_back_mints_nothing():
    r = InboundRate(10.0, 1)
    assert r.wait_s(5.0) == 0.0
    r.take()
    assert r.wait_s(4.0) == pytest.approx(0.1)                     # as at 5.0: no refill from the step
    assert r.wait_s(5.05) == pytest.approx(0.05)


@pytest.mark.parametrize("rate, burst", [(0.0, 10), (-1.0, 10), (10.0, 0)])
def test_bad_bounds_name_the_problem(rate, burst):
    with pytest.raises(ValueError, match="inbound rate"):
        InboundRate(rate, burst)


def test_the_held_client_warning_comes_once_then_at_most_every_10_s():
    class Log:
        lines = []

        def warning(self, fmt, *args):
            self.lines.append(fmt % args)
    clock, counts = [0.0], [(1, 0.01)]
    held = HeldLog(Log(), "client 3 (127.0.0.1:5000)", 2000.0, lambda: counts[0], clock=lambda: clock[0])
    for t in (0.0, 3.0, 9.9):
        clock[0] = t
        held()
    assert len(Log.lines) == 1 and "client 3 (127.0.0.1:5000) publishes faster than max_inbound_rate_hz (2000 " \
        "messages/s): reading paused 1 times" in Log.lines[0]
    clock[0], counts[0] = 10.0, (7, 1.5)
    held()
    assert len(Log.lines) == 2 and "reading paused 7 times so far (1.5 s)" in Log.lines[1]
