"""Dropping a client whose socket stopped draining (it stopped reading, or vanished while data was going to
it): the event loop's transport pauses writing once its buffer passes the high-water mark and resumes
it when the buffer drains; a connection paused without a break for ``timeout_s`` is aborted.

Why not only websocket pings: websockets sends its keep-alive ping through the same flow control, so while
writing is paused the ping waits for the buffer to drain, is never sent and never times out. A client that
stops reading while a stream goes to it would then stay connected (and registered) forever. A quiet client
(nothing being sent to it) never pauses the writer; the pings catch that one.
"""
import asyncio
import logging

log = logging.getLogger("unity_bridge")


class StallClock:
    """When writing paused and whether it has stayed paused too long. Pure; times in s (monotonic)."""

    def __init__(self, timeout_s):
        self.timeout_s = timeout_s
        self.paused_since_s = None
        self.pauses = 0

    def paused(self, now_s):
        if self.paused_since_s is None:
            self.paused_since_s = now_s
            self.pauses += 1

    def resumed(self, now_s):
        self.paused_since_s = None

    def stalled_for(self, now_s):
        return 0.0 if self.paused_since_s is None else now_s - self.paused_since_s

    def expired(self, now_s):
        return self.timeout_s > 0 and self.stalled_for(now_s) >= self.timeout_s


async def watch(clock, now, abort, what, check_s=None):
    """Until cancelled: every ``check_s`` (default a quarter of the timeout, at most 0.5 s) check ``clock``;
    when it expired, log a warning naming ``what`` and call ``abort()`` (closes the TCP connection without
    the close handshake, which could not get through a full buffer either)."""
    period = check_s or min(0.5, clock.timeout_s / 4)
    while True:
        await asyncio.sleep(period)
        t = now()
        if clock.expired(t):
            log.warning("%s stopped reading: its socket has not drained for %.1f s (stalled_client_timeout_s "
                        "%g); dropping it", what, clock.stalled_for(t), clock.timeout_s)
            abort()
            return
