"""A client's bounded send queue (docs/rosbridge-protocol.md "Queues": every queue bounded,
queue_length keeps the newest N, a slow client never slows another). No I/O: producers (the protocol core
on the event loop, rospy callback threads) push frames; the transport pops them and writes them to the socket.

Layout: one *control* lane (status, service requests/responses; FIFO, bounded, drop oldest) served first,
and one *lane* per subscription (deque of the newest ``queue_length`` messages, optional throttle). Lanes
are served round-robin, so a busy topic cannot starve a quiet one. Every frame dropped is counted.
"""
import collections
import heapq
import itertools
import threading


class Lane:
    __slots__ = ("key", "items", "throttle_s", "next_due_s", "scheduled", "alive")

    def __init__(self, key, queue_length, throttle_s):
        self.key = key
        self.items = collections.deque(maxlen=queue_length)
        self.throttle_s = throttle_s
        self.next_due_s = 0.0
        self.scheduled = False  # in the ready FIFO or in the timer heap
        self.alive = True


class Outbox:
    """Thread-safe. ``clock()`` -> seconds (monotonic); ``wake()`` is called (from any thread) when the
    outbox goes from idle to having something to send, so the transport can resume its writer.

    ``send_now(text) -> bool``, when given, is the transport's fast path: a frame pushed while the outbox is
    idle (nothing queued, the writer waiting) and not held back by its lane's throttle is offered to it
    first, under the outbox's lock (so frames keep their order); it returns False when the frame must be
    queued after all (e.g. the socket's buffer is not empty). Fragment lists always queue."""

    def __init__(self, clock, wake=lambda: None, control_limit=1000, default_queue_length=100, send_now=None):
        self._clock = clock
        self._wake = wake
        self._send_now = send_now
        self.default_queue_length = default_queue_length
        self._control = collections.deque()
        self._control_limit = control_limit
        self._lanes = {}
        self._ready = collections.deque()
        self._timers = []
        self._seq = itertools.count()
        self._lock = threading.Lock()
        self._idle = True
        self.closed = False
        self.close_code = None
        self.dropped = 0     # frames dropped because a queue was full (newest wins)
        self.sent = 0
        self.queued = 0      # frames waiting now (control + every lane)
        self.peak = 0        # the most frames ever waiting at once

    # ---------------------------------------------------------------- producers
    def push_control(self, frame):
        with self._lock:
            if self.closed:
                return
            if self._idle and self.close_code is None and self._offer(frame):
                return
            if len(self._control) >= self._control_limit:
                self._control.popleft()
                self.dropped += 1
            else:
                self._count(1)
            self._control.append(frame)
            self._kick()

    def configure_lane(self, key, queue_length, throttle_s):
        """Create or change a subscription lane. ``queue_length`` <= 0 means the default bound."""
        n = queue_length if queue_length and queue_length > 0 else self.default_queue_length
        with self._lock:
            lane = self._lanes.get(key)
            if lane is None:
                self._lanes[key] = Lane(key, n, throttle_s)
                return
            lane.throttle_s = throttle_s
            if lane.items.maxlen != n:
                before = len(lane.items)
                lane.items = collections.deque(lane.items, maxlen=n)
                self.dropped += before - len(lane.items)
                self._count(len(lane.items) - before)

    def remove_lane(self, key):
        with self._lock:
            lane = self._lanes.pop(key, None)
            if lane is not None:
                lane.alive = False
                self._count(-len(lane.items))
                lane.items.clear()

    def push(self, key, frame):
        """A message for subscription lane ``key`` (a text, or a list of fragment texts sent together).
        Returns False when the lane does not exist (the subscription went away meanwhile)."""
        with self._lock:
            lane = self._lanes.get(key)
            if lane is None or self.closed:
                return False
            if self._idle and self.close_code is None and not lane.scheduled:
                now = self._clock()
                if (lane.throttle_s <= 0 or now >= lane.next_due_s) and self._offer(frame):
                    if lane.throttle_s > 0:
                        lane.next_due_s = now + lane.throttle_s
                    return True
            if len(lane.items) == lane.items.maxlen:
                self.dropped += 1
            else:
                self._count(1)
            lane.items.append(frame)
            if not lane.scheduled:
                lane.scheduled = True
                now = self._clock()
                if lane.throttle_s <= 0 or now >= lane.next_due_s:
                    self._ready.append(lane)
                else:
                    heapq.heappush(self._timers, (lane.next_due_s, next(self._seq), lane))
            self._kick()
            return True

    def close(self, code=1000, reason=""):
        """Ask the writer to send what is queued for control and then close the connection."""
        with self._lock:
            if self.close_code is None:
                self.close_code = (code, reason)
            self._kick()

    def _offer(self, frame):  # the lock is held
        if self._send_now is None or not isinstance(frame, str) or not self._send_now(frame):
            return False
        self.sent += 1
        return True

    def _count(self, n):  # the lock is held
        self.queued += n
        if self.queued > self.peak:
            self.peak = self.queued

    def _kick(self):
        if self._idle:
            self._idle = False
            self._wake()

    # ---------------------------------------------------------------- consumer (the transport's writer)
    def pop(self):
        """-> (frames, wait_s). ``frames`` is a list of texts to send now (empty if none); when empty,
        ``wait_s`` is how long until a throttled lane is due (None: nothing pending, wait for wake())."""
        with self._lock:
            if self._control:
                self.sent += 1
                self.queued -= 1
                return [self._control.popleft()], None
            now = self._clock()
            while self._timers and self._timers[0][0] <= now:
                _, _, lane = heapq.heappop(self._timers)
                if lane.alive:
                    self._ready.append(lane)
            while self._ready:
                lane = self._ready.popleft()
                if not lane.alive or not lane.items:
                    lane.scheduled = False
                    continue
                item = lane.items.popleft()
                self.queued -= 1
                if lane.throttle_s > 0:
                    lane.next_due_s = now + lane.throttle_s
                if lane.items:
                    if lane.throttle_s > 0:
                        heapq.heappush(self._timers, (lane.next_due_s, next(self._seq), lane))
                    else:
                        self._ready.append(lane)
                else:
                    lane.scheduled = False
                self.sent += 1
                return (item if isinstance(item, list) else [item]), None
            self._idle = True
            if self._timers:
                return [], max(0.0, self._timers[0][0] - now)
            return [], None

    def pending(self):
        with self._lock:
            return len(self._control) + sum(len(lane.items) for lane in self._lanes.values())

    def shutdown(self):
        """The connection is gone: drop everything, accept nothing more."""
        with self._lock:
            self.closed = True
            self.queued = 0
            self._control.clear()
            for lane in self._lanes.values():
                lane.alive = False
                lane.items.clear()
            self._lanes.clear()
            self._ready.clear()
            self._timers.clear()
