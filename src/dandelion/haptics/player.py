"""The player: executes PatternPlans on a monotonic clock through an Actuator (docs/haptics.md "The player").

Deadline scheduling: every switch-on and switch-off is an event with an absolute due time (s, on the
injected clock) in one heap; one scheduler thread waits on a condition until the earliest due time and
runs everything due. Planned times are computed from the contact's start, never from when the previous
command went out, so lateness does not accumulate (no chained sleeps).

Each finger has at most one schedule (a job). A newer contact naming that finger replaces its job at
once (a motor that is on is stopped first); END cancels the named fingers' jobs and stops their motors
in the caller's thread, before returning. Stale heap entries are recognised by a per-job generation
number and skipped.

Without `start()` nothing runs by itself: tests drive `run_due(now)` with a fake clock.
The threaded mode waits with threading.Condition, i.e. in real seconds: the clock must then be
time.monotonic or run at the same rate.
"""
import heapq
import itertools
import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, List, Optional, Sequence

from dandelion.haptics.model import FingerOnset, PatternPlan
from dandelion.thread_priority import elevate_this_thread

log = logging.getLogger("dandelion.haptics")

Clock = Callable[[], float]


class Actuator(ABC):
    """One vibromotor per drone (named cf<id>). Implementations: the ROS actuator (VibrationCommand to
    the crazyflie node), RecordingActuator (in memory, for tests, dry runs and the bench)."""

    @abstractmethod
    def vibrate(self, drone: str, freq_hz: float, duration_s: float) -> None:
        """Switch the drone's motor on at freq_hz; it should switch itself off after duration_s
        (a safety net: the player also sends stop)."""

    @abstractmethod
    def stop(self, drone: str) -> None:
        """Switch the drone's motor off now."""

    def mode(self, freq_hz: float, drones: Sequence[str] = ()) -> str:
        """How the drones render freq_hz: 'modified' (the modified firmware's vibro.freq), 'firmware' (the
        stock deck's tone) or 'gated' (stock, the host switches it on and off); several modes, when the
        drones differ, comma-separated in sorted order."""
        return "firmware"


@dataclass(frozen=True)
class ActuatorCommand:
    t_s: float
    drone: str
    on: bool
    freq_hz: float
    duration_s: float


class RecordingActuator(Actuator):
    """Keeps every command with the clock time it arrived; frequencies below firmware_min_freq_hz are
    reported as 'gated' (docs/crtp.md "The buzzer deck": its prescaler bottoms out at about 5 Hz)."""

    def __init__(self, clock: Clock = time.monotonic, firmware_min_freq_hz: float = 5.0):
        self.clock = clock
        self.firmware_min_freq_hz = firmware_min_freq_hz
        self.commands: List[ActuatorCommand] = []

    def vibrate(self, drone, freq_hz, duration_s):
        self.commands.append(ActuatorCommand(self.clock(), drone, True, freq_hz, duration_s))

    def stop(self, drone):
        self.commands.append(ActuatorCommand(self.clock(), drone, False, 0.0, 0.0))

    def mode(self, freq_hz, drones=()):
        return "gated" if freq_hz < self.firmware_min_freq_hz else "firmware"

    def on_commands(self, drone: Optional[str] = None) -> List[ActuatorCommand]:
        return [c for c in self.commands if c.on and (drone is None or c.drone == drone)]


@dataclass(frozen=True)
class OnsetRecord:
    """One switch-on: planned vs sent (absolute clock seconds); error_s = sent - planned."""
    contact_id: int
    pattern: str
    finger: str
    drone: str
    cycle: int
    planned_s: float
    sent_s: float

    @property
    def error_s(self) -> float:
        return self.sent_s - self.planned_s


@dataclass
class PlayedReport:
    """What one contact played in its first sweep. Onsets are seconds after start_s (the contact's
    begin on the player clock); sent is NaN for a finger whose onset never went out because a newer
    contact or END took the finger first."""
    contact_id: int
    plan: PatternPlan
    start_s: float
    fingers: List[str]
    drones: List[str]
    planned_onset_s: List[float]
    sent_onset_s: List[float]
    actuator_mode: str
    tag: object = None              # whatever the caller passed to begin() (e.g. the receive stamp)

    @property
    def complete(self) -> bool:
        return all(math.isfinite(s) for s in self.sent_onset_s)


@dataclass
class _Job:
    gen: int
    contact_id: int
    plan: PatternPlan
    onset: FingerOnset
    start_s: float
    on: bool = False
    first_sent: bool = False


@dataclass
class _Pending:
    plan: PatternPlan
    start_s: float
    tag: object
    sent: Dict[str, Optional[float]] = field(default_factory=dict)
    remaining: set = field(default_factory=set)


_OFF, _ON = 0, 1      # at equal due times, switch off before switching on


class Player:
    """Plays PatternPlans; see the module docstring for the scheduling and replacement rules.

    actuator: where commands go. clock: monotonic seconds. on_played: called (outside the lock, from
    the thread that sent the last first-sweep onset) with a PlayedReport once every finger's first
    onset has gone out or been cancelled. max_contact_s: a contact that never ends stops repeating
    after this long (Unity may die mid-contact). elevate: give the scheduler thread (only it) a
    real-time priority (SCHED_FIFO 10) or, if not permitted, nice -10, so other load on the machine
    delays its wake-ups less; `priority` says what was obtained.
    """

    def __init__(self, actuator: Actuator, clock: Clock = time.monotonic,
                 on_played: Optional[Callable[[PlayedReport], None]] = None,
                 max_contact_s: float = 10.0, log_size: int = 100_000, elevate: bool = False):
        self._actuator = actuator
        self._clock = clock
        self._on_played = on_played
        self._max_contact_s = max_contact_s
        self._cv = threading.Condition()
        self._heap: list = []
        self._seq = itertools.count()
        self._gen = itertools.count(1)
        self._ids = itertools.count(1)
        self._jobs: Dict[str, _Job] = {}
        self._pending: Dict[int, _Pending] = {}
        self._thread: Optional[threading.Thread] = None
        self._running = False
        self._elevate = elevate
        self.priority = "normal"
        self._started = threading.Event()
        self.onset_log: deque = deque(maxlen=log_size)

    # -- public API ------------------------------------------------------------------------------

    def begin(self, plan: PatternPlan, now: Optional[float] = None, tag=None) -> int:
        """Start a contact's schedule (replacing the named fingers' jobs); returns the contact id.
        Onsets due at once (rank 0) are sent before this returns (by the elevated scheduler thread
        right after, when there is one); `tag` comes back in the report."""
        with self._cv:
            now = self._clock() if now is None else now
            cid = next(self._ids)
            reports: list = []
            pend = _Pending(plan, now, tag, {o.finger: None for o in plan.onsets}, {o.finger for o in plan.onsets})
            self._pending[cid] = pend
            for o in plan.onsets:
                self._cancel_locked(o.finger, reports)
                gen = next(self._gen)
                self._jobs[o.finger] = _Job(gen, cid, plan, o, now)
                self._push(now + o.onset_s, _ON, o.finger, gen, 0)
            if not pend.remaining:
                self._finish_locked(cid, reports)
            # Rank-0 onsets: sent here, unless an elevated scheduler thread is running; it wakes at once
            # and, unlike the caller's thread, is not pre-empted by the rest of the machine.
            if not (self._thread is not None and self.priority != "normal"):
                reports += self._run_due_locked(now)
            self._cv.notify_all()
        self._dispatch(reports)
        return cid

    def end(self, fingers: Optional[Sequence[str]] = None) -> List[str]:
        """Cancel the named fingers' schedules (None/empty: all) and stop their motors now.
        Returns the fingers whose jobs were cancelled."""
        with self._cv:
            names = list(fingers) if fingers else list(self._jobs)
            reports: list = []
            done = [f for f in names if self._cancel_locked(f, reports)]
            self._cv.notify_all()
        self._dispatch(reports)
        return done

    def run_due(self, now: Optional[float] = None) -> Optional[float]:
        """Run every event due at or before `now` (default: the clock); returns the next due time."""
        with self._cv:
            reports = self._run_due_locked(self._clock() if now is None else now)
            nxt = self._heap[0][0] if self._heap else None
        self._dispatch(reports)
        return nxt

    def now(self) -> float:
        return self._clock()

    def retime(self, finger: str, onset_s: float, contact_id: Optional[int] = None) -> bool:
        """Move a finger's first onset (and so its repetitions) to onset_s after its contact's start, if it has
        not gone out yet (and the job belongs to contact_id, when given); returns whether it was moved."""
        with self._cv:
            job = self._jobs.get(finger)
            if job is None or job.first_sent or (contact_id is not None and job.contact_id != contact_id):
                return False
            job.gen = next(self._gen)
            job.onset = replace(job.onset, onset_s=max(0.0, float(onset_s)))
            self._push(job.start_s + job.onset.onset_s, _ON, finger, job.gen, 0)
            self._cv.notify_all()
        return True

    def first_onset_sent(self, finger: str) -> bool:
        with self._cv:
            job = self._jobs.get(finger)
            return job is not None and job.first_sent

    def contact_start(self, finger: str) -> Optional[float]:
        """The start time of the contact the finger's job belongs to (None: no job)."""
        with self._cv:
            job = self._jobs.get(finger)
            return None if job is None else job.start_s

    def next_due(self) -> Optional[float]:
        with self._cv:
            return self._heap[0][0] if self._heap else None

    def active_fingers(self) -> List[str]:
        with self._cv:
            return sorted(self._jobs)

    def vibrating_fingers(self) -> List[str]:
        with self._cv:
            return sorted(f for f, j in self._jobs.items() if j.on)

    def start(self) -> "Player":
        """Start the scheduler thread (daemon)."""
        with self._cv:
            if self._thread is not None:
                return self
            self._running = True
            self._thread = threading.Thread(target=self._loop, name="haptics-player", daemon=True)
            self._thread.start()
        self._started.wait(5.0)
        return self

    def close(self) -> None:
        """Stop every motor and the scheduler thread."""
        self.end()
        with self._cv:
            self._running = False
            self._cv.notify_all()
            t, self._thread = self._thread, None
        if t is not None:
            t.join(timeout=5.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # -- internals (the lock is held) ------------------------------------------------------------

    def _raise_priority(self):
        """Called in the scheduler thread (dandelion.thread_priority: this thread only)."""
        got = elevate_this_thread()
        if got.startswith("normal"):
            log.info("haptics: scheduler thread keeps %s priority", got)
        else:
            self.priority = got

    def _loop(self):
        if self._elevate:
            self._raise_priority()
        self._started.set()
        while True:
            with self._cv:
                if not self._running:
                    return
                reports = self._run_due_locked(self._clock())
                if not reports:
                    nxt = self._heap[0][0] if self._heap else None
                    timeout = None if nxt is None else nxt - self._clock()
                    if timeout is None or timeout > 0:
                        self._cv.wait(timeout)
                    continue
            self._dispatch(reports)

    def _push(self, due_s, kind, finger, gen, cycle):
        heapq.heappush(self._heap, (due_s, kind, next(self._seq), finger, gen, cycle))

    def _run_due_locked(self, now) -> list:
        reports: list = []
        while self._heap and self._heap[0][0] <= now:
            due, kind, _, finger, gen, cycle = heapq.heappop(self._heap)
            job = self._jobs.get(finger)
            if job is None or job.gen != gen:
                continue                     # replaced or cancelled since it was scheduled
            p = job.plan.params
            if kind == _ON:
                self._send(self._actuator.vibrate, job.onset.drone, p.freq_hz, p.pulse_s)
                sent = self._clock()
                job.on = True
                job.first_sent = True
                self.onset_log.append(OnsetRecord(job.contact_id, job.plan.name, finger, job.onset.drone,
                                                  cycle, due, sent))
                if cycle == 0:
                    self._resolve_locked(job.contact_id, finger, sent, reports)
                self._push(due + p.pulse_s, _OFF, finger, gen, cycle)
            else:
                self._send(self._actuator.stop, job.onset.drone)
                job.on = False
                nxt = job.start_s + job.onset.onset_s + (cycle + 1) * job.plan.period_s
                if p.repeat and nxt < job.start_s + self._max_contact_s:
                    self._push(nxt, _ON, finger, gen, cycle + 1)
                else:
                    del self._jobs[finger]
        return reports

    def _send(self, fn, *args):
        try:
            fn(*args)
        except Exception as exc:                # a dead link must not kill the scheduler
            log.warning("haptics: actuator %s%r failed: %s", fn.__name__, args, exc)

    def _cancel_locked(self, finger, reports) -> bool:
        job = self._jobs.pop(finger, None)
        if job is None:
            return False
        if job.on:
            self._send(self._actuator.stop, job.onset.drone)
        self._resolve_locked(job.contact_id, finger, None, reports)
        return True

    def _resolve_locked(self, cid, finger, sent, reports):
        pend = self._pending.get(cid)
        if pend is None or finger not in pend.remaining:
            return
        pend.remaining.discard(finger)
        pend.sent[finger] = sent
        if not pend.remaining:
            self._finish_locked(cid, reports)

    def _finish_locked(self, cid, reports):
        pend = self._pending.pop(cid)
        plan = pend.plan
        sent = [pend.sent[o.finger] for o in plan.onsets]
        reports.append(PlayedReport(
            cid, plan, pend.start_s, [o.finger for o in plan.onsets], [o.drone for o in plan.onsets],
            [o.onset_s for o in plan.onsets],
            [math.nan if s is None else s - pend.start_s for s in sent],
            self._actuator.mode(plan.freq_hz, [o.drone for o in plan.onsets]), pend.tag))

    def _dispatch(self, reports):
        if self._on_played is None:
            return
        for r in reports:
            try:
                self._on_played(r)
            except Exception as exc:
                log.warning("haptics: on_played callback failed: %s", exc)


def onset_error_stats(records: Sequence[OnsetRecord]) -> dict:
    """Median, p99 and max of sent - planned (s) over onset records; NaNs if there are none."""
    errs = sorted(r.error_s for r in records)
    if not errs:
        return {"n": 0, "median_s": math.nan, "p99_s": math.nan, "max_s": math.nan}

    def q(p):
        k = (len(errs) - 1) * p
        lo, hi = math.floor(k), math.ceil(k)
        return errs[lo] + (errs[hi] - errs[lo]) * (k - lo)
    return {"n": len(errs), "median_s": q(0.5), "p99_s": q(0.99), "max_s": errs[-1]}
