"""The stall watchdog's clock (unity_bridge/stall.py) and the outbox's queued/peak counters, in stepped time."""
import asyncio

from unity_bridge.protocol.outbox import Outbox
from unity_bridge.stall import StallClock, watch


def test_only_an_unbroken_pause_expires():
    c = StallClock(2.0)
    assert not c.expired(100.0) and c.stalled_for(100.0) == 0.0
    c.paused(10.0)
    c.paused(11.0)                       # a second pause notice does not restart the clock
    assert c.stalled_for(11.5) == 1.5 and not c.expired(11.9)
    c.resumed(11.9)                      # it drained: a slow reader, not a stalled one
    assert not c.expired(20.0)
    c.paused(20.0)
    assert c.expired(22.0) and c.pauses == 2
    off = StallClock(0.0)
    off.paused(0.0)
    assert not off.expired(1e9)          # 0 = off


def test_watch_aborts_once_expired():
    t = [0.0]
    aborted = []
    c = StallClock(1.0)

    async def main():
        task = asyncio.create_task(watch(c, lambda: t[0], lambda: aborted.append(t[0]), "client 1", check_s=0.001))
        await asyncio.sleep(0.01)
        c.paused(0.0)
        t[0] = 0.9
        await asyncio.sleep(0.01)
        assert not aborted
        t[0] = 1.0
        await asyncio.wait_for(task, 1.0)
    asyncio.run(main())
    assert aborted == [1.0]


def test_outbox_counts_what_waits_and_its_peak():
    o = Outbox(lambda: 0.0, control_limit=3, default_queue_length=2)
    o.configure_lane("a", 2, 0.0)
    for i in range(5):
        o.push("a", f"a{i}")            # keeps the newest 2
    for i in range(4):
        o.push_control(f"c{i}")         # keeps the newest 3
    assert (o.queued, o.peak, o.dropped) == (5, 5, 4) and o.pending() == 5
    while o.pop()[0]:
        pass
    assert (o.queued, o.peak) == (0, 5)
    o.push("a", "x")
    o.remove_lane("a")
    assert o.queued == 0 == o.pending()
