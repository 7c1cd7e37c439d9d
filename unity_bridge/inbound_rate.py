"""A client's inbound message rate, bounded without dropping anything (``max_inbound_rate_hz``).

A token bucket: ``burst`` messages may arrive back to back, and on average no more than ``rate_hz`` a second.
The connection (transport.py) asks ``wait_s`` before it hands on a message: while it is above zero, that
message and every one read after it wait in order, reading stops, the kernel's buffers fill and TCP's flow
control slows the sender itself. So a client publishing as fast as it can is held to the rate, its messages
reach ROS evenly spaced instead of in bursts of a whole socket buffer, nothing is lost, and the CPU time it
would have taken (its own, the bridge's, its subscribers') stays free for the other clients.
Pure: the caller passes the clock's reading.
"""
import time


class InboundRate:
    def __init__(self, rate_hz, burst):
        if not rate_hz > 0 or burst < 1:
            raise ValueError(f"inbound rate: need rate_hz > 0 and burst >= 1, got {rate_hz!r}, {burst!r}")
        self.rate_hz = float(rate_hz)
        self.burst = float(burst)
        self._tokens = float(burst)
        self._t = None
        self.messages = 0   # messages taken

    def wait_s(self, now, n=1):
        """Seconds from ``now`` until ``n`` messages (at most the burst) may be taken; 0.0 if they may now."""
        if self._t is None:
            self._t = now
        elif now > self._t:  # a clock stepping back mints nothing
            self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_hz)
            self._t = now
        wait = (min(float(n), self.burst) - self._tokens) / self.rate_hz
        return wait if wait > 1e-6 else 0.0  # a microsecond, or a rounding error: no reason to wait

    def take(self):
        """One message handed on (after ``wait_s`` said 0.0)."""
        self._tokens -= 1.0
        self.messages += 1


class HeldLog:
    """The warning when a client is first held to the rate, then at most one every ``every_s``, with counts
    (``counts()`` -> (pauses, seconds paused) so far)."""

    def __init__(self, log, who, rate_hz, counts, every_s=10.0, clock=time.monotonic):
        self.log, self.who, self.rate_hz, self.counts = log, who, rate_hz, counts
        self.every_s, self.clock = every_s, clock
        self.last = None

    def __call__(self):
        now = self.clock()
        if self.last is not None and now - self.last < self.every_s:
            return
        self.last = now
        holds, held_s = self.counts()
        self.log.warning("%s publishes faster than max_inbound_rate_hz (%g messages/s): reading paused %d times "
                         "so far (%.1f s), TCP slows it down, nothing is dropped", self.who, self.rate_hz, holds,
                         held_s)
