"""How late a sample arrived, when its source stamps it with a clock that is not ours.

A hand pose from Unity carries the Unity machine's time; the ROS machine's clock may differ by any amount,
so "now − stamp" says nothing by itself. But the difference changes only with the transport's delay:

    offset = receive time − source stamp = clock offset + delay

The smallest offset seen recently is that of a sample that came through fastest; a sample whose offset is
larger by more than ``max_late_s`` waited somewhere (a starved bridge, a stalled network, a queue that kept
every pose) and describes a hand that has moved on since. Relaying it as fresh would let the drones follow,
and be kept off, a hand that is no longer there.

The reference is the minimum over the last ``window_s`` of receive time. A step of the source's clock makes
every later sample look early (the minimum follows at once) or late (every sample is refused until the
window has forgotten the old minimum: ``window_s`` at most, with the swarm holding and landing meanwhile,
as for any lost hand stream). Pure: no ROS, times in seconds.
"""
from collections import deque
from typing import Deque, Tuple


class LateSamples:
    """Tells late samples from fresh ones; ``late_s`` for each sample, in the order received."""

    def __init__(self, max_late_s: float = 0.25, window_s: float = 30.0):
        if not max_late_s > 0 or not window_s > 0:
            raise ValueError(f"max_late_s and window_s must be > 0, got {max_late_s!r}, {window_s!r}")
        self.max_late_s = float(max_late_s)
        self.window_s = float(window_s)
        self._window: Deque[Tuple[float, float]] = deque()     # (receive_s, offset_s), offsets increasing
        self.refused = 0
        self.last_late_s = 0.0      # the lateness of the last sample judged

    def late_s(self, stamp_s: float, receive_s: float) -> float:
        """How much later than the fastest recent sample this one arrived (>= 0)."""
        offset = receive_s - stamp_s
        w = self._window
        while w and w[-1][1] >= offset:          # a smaller offset makes the larger ones irrelevant
            w.pop()
        w.append((receive_s, offset))
        while w[0][0] < receive_s - self.window_s:
            w.popleft()
        return offset - w[0][1]

    def is_late(self, stamp_s: float, receive_s: float) -> bool:
        """True when the sample arrived more than max_late_s after it would have come through fastest (its
        lateness is then ``last_late_s``)."""
        self.last_late_s = self.late_s(stamp_s, receive_s)
        late = self.last_late_s > self.max_late_s
        self.refused += late
        return late
