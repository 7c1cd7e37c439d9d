"""A monotonic-clock scheduler (one thread for all drones) and the host-side vibration gate plan.

Jobs run at absolute times, never after chained sleeps, so periodic work and gate edges do not drift
(docs/haptics.md "The player"). The heap logic (Scheduler) is pure and takes `now`; SchedulerThread runs it.
"""
import heapq
import itertools
import logging
import math
import threading
import time
from typing import Callable, Iterator, List, Optional, Tuple

log = logging.getLogger(__name__)


class Job:
    __slots__ = ("t_s", "fn", "args", "cancelled")

    def __init__(self, t_s, fn, args):
        self.t_s, self.fn, self.args, self.cancelled = t_s, fn, args, False

    def cancel(self):
        self.cancelled = True


class Scheduler:
    """A heap of (time, job); pop_due(now) returns the due jobs in time order."""

    def __init__(self):
        self._heap: List[Tuple[float, int, Job]] = []
        self._seq = itertools.count()

    def call_at(self, t_s: float, fn: Callable, *args) -> Job:
        job = Job(float(t_s), fn, args)
        heapq.heappush(self._heap, (job.t_s, next(self._seq), job))
        return job

    def next_time(self) -> Optional[float]:
        while self._heap and self._heap[0][2].cancelled:
            heapq.heappop(self._heap)
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_s: float) -> List[Job]:
        due = []
        while self._heap and self._heap[0][0] <= now_s:
            job = heapq.heappop(self._heap)[2]
            if not job.cancelled:
                due.append(job)
        return due

    def __len__(self):
        return sum(1 for _, _, j in self._heap if not j.cancelled)


class SchedulerThread:
    """Runs a Scheduler on a daemon thread; jobs run on that thread, one at a time, exceptions logged."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, name: str = "dandelion-driver-scheduler"):
        self.clock = clock
        self._sched = Scheduler()
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        self.late_s: List[float] = []  # lateness of recent jobs (for bench/diagnostics), bounded

    def call_at(self, t_s: float, fn: Callable, *args) -> Job:
        with self._cv:
            job = self._sched.call_at(t_s, fn, *args)
            self._cv.notify()
        return job

    def call_later(self, delay_s: float, fn: Callable, *args) -> Job:
        return self.call_at(self.clock() + delay_s, fn, *args)

    def every(self, period_s: float, fn: Callable, *args) -> "Periodic":
        """fn(*args) at t0 + k·period_s; a missed tick is skipped, not run twice."""
        p = Periodic(self, period_s, fn, args)
        p.start()
        return p

    def stop(self, timeout_s: float = 2.0):
        with self._cv:
            self._stop = True
            self._cv.notify()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def _run(self):
        while True:
            with self._cv:
                while not self._stop:
                    nxt = self._sched.next_time()
                    now = self.clock()
                    if nxt is not None and nxt <= now:
                        break
                    self._cv.wait(None if nxt is None else nxt - now)
                if self._stop:
                    return
                now = self.clock()
                jobs = self._sched.pop_due(now)
            for job in jobs:
                if job.cancelled:
                    continue
                late = now - job.t_s
                if len(self.late_s) < 10000:
                    self.late_s.append(late)
                try:
                    job.fn(*job.args)
                except Exception:  # a failing job must not kill the thread that serves every drone
                    log.exception("driver scheduler: job %r failed", job.fn)


class Periodic:
    def __init__(self, thread: SchedulerThread, period_s: float, fn, args):
        self.thread, self.period_s, self.fn, self.args = thread, float(period_s), fn, args
        self._job = None
        self._cancelled = False
        self._t0 = None
        self._k = 0

    def start(self):
        self._t0 = self.thread.clock()
        self._k = 0
        self._job = self.thread.call_at(self._t0, self._tick)

    def _tick(self):
        if self._cancelled:
            return
        try:
            self.fn(*self.args)
        finally:
            now = self.thread.clock()
            self._k = max(self._k + 1, int(math.floor((now - self._t0) / self.period_s)) + 1)
            if not self._cancelled:
                self._job = self.thread.call_at(self._t0 + self._k * self.period_s, self._tick)

    def cancel(self):
        self._cancelled = True
        if self._job:
            self._job.cancel()


class GatePlan:
    """Host-side gating of the vibromotor for frequencies the firmware cannot render (docs/crtp.md "The buzzer deck"):
    a 50 % duty square wave, edge k at t0 + k / (2 f): even k switch on, odd k switch off. With duration_s > 0
    the last edge is an off at t0 + duration_s (times in s, monotonic clock)."""

    def __init__(self, t0_s: float, freq_hz: float, duration_s: float = 0.0):
        if not (math.isfinite(freq_hz) and freq_hz > 0):
            raise ValueError(f"gate frequency must be a positive number, got {freq_hz!r}")
        self.t0_s, self.freq_hz, self.duration_s = float(t0_s), float(freq_hz), float(duration_s)
        self.half_period_s = 0.5 / self.freq_hz

    @property
    def end_s(self) -> Optional[float]:
        return self.t0_s + self.duration_s if self.duration_s > 0 else None

    def edge(self, k: int) -> Optional[Tuple[float, bool]]:
        """(time, on) of edge k, or None after the end; the final edge is always an off."""
        t = self.t0_s + k * self.half_period_s
        end = self.end_s
        if end is not None:
            if t >= end - 1e-9:
                last_on = (k - 1) % 2 == 0
                # only one closing edge: at the end, if the previous edge switched on
                prev_t = self.t0_s + (k - 1) * self.half_period_s
                return (end, False) if (last_on and prev_t < end - 1e-9) else None
        return t, k % 2 == 0

    def edges(self, limit: int = 10 ** 6) -> Iterator[Tuple[float, bool]]:
        for k in range(limit):
            e = self.edge(k)
            if e is None:
                return
            yield e
