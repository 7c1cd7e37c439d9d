"""The pattern-recognition study protocol (paper §V; docs/study.md).

A session: the experimenter demonstrates the 12 patterns, then the participant receives every pattern
twice, blindly, in a seeded random order (24 trials), and names each one. Every event is appended to
OUT/participant_<ID>.jsonl, one JSON object a line, fsync'ed; the file is never truncated or rewritten.
Re-running with the same participant reads the file and resumes at the first unanswered trial (the
trial order is in the file's first record, so a resumed session cannot drift from the original).

Records:
  {"type": "session", "participant", "seed", "order": [24 names], "patterns": [12 names], "repeats",
   "created_unix", "simulated"}
  {"type": "demo_done", "t_unix"}
  {"type": "trial", "trial": i (0-based), "presented", "answer", "correct", "t_unix", "played": {...}}
  {"type": "resume", "t_unix", "next_trial"}
I/O is injected (presenter, ask, say) so the protocol runs the same on a terminal, in tests and in
`--dry-run`, and plays patterns through ROS only when given the ROS presenter.
"""
import hashlib
import json
import os
import random
import re
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

from dandelion.haptics.model import PATTERN_NAMES

REPEATS = 2
_PID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class StudyError(RuntimeError):
    """A problem with the study's input or files; the message names it."""


def check_participant(pid: str) -> str:
    if not isinstance(pid, str) or not _PID_RE.match(pid):
        raise StudyError(f"participant id {pid!r} must be 1-64 letters, digits, '_' or '-'")
    return pid


def participant_seed(pid: str) -> int:
    """The default seed of a participant: stable across runs and machines (not Python's hash())."""
    return int.from_bytes(hashlib.sha256(check_participant(pid).encode()).digest()[:4], "big")


def trial_order(seed: int, patterns=PATTERN_NAMES, repeats: int = REPEATS) -> List[str]:
    """Every pattern `repeats` times, shuffled by a seeded RNG: the same seed gives the same order."""
    order = [p for p in patterns for _ in range(repeats)]
    random.Random(seed).shuffle(order)
    return order


def log_path(out_dir: str, pid: str) -> str:
    return os.path.join(out_dir, f"participant_{check_participant(pid)}.jsonl")


class ParticipantLog:
    """Append-only JSONL file of one participant."""

    def __init__(self, path: str):
        self.path = path
        self.warnings: List[str] = []

    def exists(self) -> bool:
        return os.path.exists(self.path)

    def read(self) -> List[dict]:
        """All well-formed records; a torn or corrupt line (a crash mid-write) is skipped with a warning."""
        self.warnings = []
        if not self.exists():
            return []
        out = []
        with open(self.path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    self.warnings.append(f"{self.path}:{n}: not valid JSON, skipped")
                    continue
                if not isinstance(rec, dict) or "type" not in rec:
                    self.warnings.append(f"{self.path}:{n}: not a record, skipped")
                    continue
                out.append(rec)
        return out

    def append(self, *records: dict) -> None:
        """Append records and fsync. A torn last line (no trailing newline) is closed first, so it
        stays one bad line instead of corrupting the new record."""
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        with open(self.path, "a+b") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() > 0:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    f.write(b"\n")
            for r in records:
                f.write((json.dumps(r, sort_keys=True) + "\n").encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())


@dataclass
class SessionState:
    participant: str
    seed: int
    order: List[str]
    demo_done: bool = False
    answers: Dict[int, dict] = field(default_factory=dict)     # trial index -> trial record

    @property
    def next_trial(self) -> Optional[int]:
        for i in range(len(self.order)):
            if i not in self.answers:
                return i
        return None

    @property
    def complete(self) -> bool:
        return self.next_trial is None


def state_from_records(records: List[dict], source: str) -> Optional[SessionState]:
    """The session a log describes (None if it has no session record); the first answer of a trial
    counts, later duplicates are ignored."""
    header = next((r for r in records if r.get("type") == "session"), None)
    if header is None:
        if records:
            raise StudyError(f"{source}: has records but no session record")
        return None
    order = header.get("order")
    if not isinstance(order, list) or sorted(order) != sorted(p for p in PATTERN_NAMES for _ in range(REPEATS)):
        raise StudyError(f"{source}: session record's order is not the 12 patterns x {REPEATS}")
    st = SessionState(str(header.get("participant")), int(header.get("seed")), list(order))
    for r in records:
        if r.get("type") == "demo_done":
            st.demo_done = True
        elif r.get("type") == "trial":
            i = r.get("trial")
            if isinstance(i, int) and 0 <= i < len(order) and i not in st.answers \
                    and r.get("presented") == order[i] and r.get("answer") in PATTERN_NAMES:
                st.answers[i] = r
    return st


def open_session(out_dir: str, pid: str, seed: Optional[int] = None, simulated: bool = False):
    """Read or create a participant's log; returns (log, state). A seed that contradicts the one in
    an existing file is an error (the file is left alone)."""
    log = ParticipantLog(log_path(out_dir, pid))
    st = state_from_records(log.read(), log.path)
    if st is not None:
        if st.participant != pid:
            raise StudyError(f"{log.path}: belongs to participant {st.participant!r}, not {pid!r}")
        if seed is not None and seed != st.seed:
            raise StudyError(f"{log.path}: was started with seed {st.seed}, not {seed}; "
                             f"resume without --seed or use another participant id")
        return log, st
    seed = participant_seed(pid) if seed is None else int(seed)
    order = trial_order(seed)
    log.append({"type": "session", "participant": pid, "seed": seed, "order": order,
                "patterns": list(PATTERN_NAMES), "repeats": REPEATS, "created_unix": time.time(),
                "simulated": simulated})
    return log, SessionState(pid, seed, order)


class Presenter:
    """Plays one pattern to the participant; returns what was played (recorded with the trial)."""

    def play(self, pattern: str) -> dict:
        raise NotImplementedError


class DryRunPresenter(Presenter):
    """--dry-run: no ROS, nothing vibrates; says what would be played (only in demonstrations:
    the caller must not reveal trial patterns)."""

    def __init__(self, say: Callable[[str], None] = print):
        self.say = say
        self.played: List[str] = []

    def play(self, pattern):
        self.played.append(pattern)
        return {"dry_run": True}


ANSWER_HELP = " ".join(PATTERN_NAMES)


def run_session(out_dir: str, pid: str, presenter: Presenter, ask: Callable[[str], Optional[str]],
                say: Callable[[str], None] = print, seed: Optional[int] = None,
                demo: bool = True) -> SessionState:
    """Run (or resume) one participant's session. `ask` returns the typed line or None at end of
    input; 'q' quits (resumable), 'r' replays the current pattern. Returns the state reached."""
    log, st = open_session(out_dir, pid, seed)
    for w in log.warnings:
        say(f"warning: {w}")
    if st.complete:
        say(f"participant {pid}: all {len(st.order)} trials already answered ({log.path})")
        return st
    if st.answers or st.demo_done:
        say(f"participant {pid}: resuming at trial {st.next_trial + 1}/{len(st.order)}")
        log.append({"type": "resume", "t_unix": time.time(), "next_trial": st.next_trial})
    if demo and not st.demo_done:
        say(f"Demonstration: the {len(PATTERN_NAMES)} patterns, each named as it plays.")
        i = 0
        while i < len(PATTERN_NAMES):
            p = PATTERN_NAMES[i]
            say(f"  demo {i + 1}/{len(PATTERN_NAMES)}: {p}")
            presenter.play(p)
            line = ask("  Enter = next, r = replay, q = quit: ")
            if line is None or line.strip().lower() == "q":
                say("stopped during the demonstration; run again to restart it")
                return st
            if line.strip().lower() != "r":
                i += 1
        log.append({"type": "demo_done", "t_unix": time.time()})
        st.demo_done = True
    while not st.complete:
        i = st.next_trial
        presented = st.order[i]
        played = presenter.play(presented)
        while True:
            line = ask(f"Trial {i + 1}/{len(st.order)}: which pattern? ({ANSWER_HELP}; r = replay, q = quit) ")
            if line is None or line.strip().lower() == "q":
                say(f"stopped; {len(st.answers)}/{len(st.order)} answered; run again to resume")
                return st
            answer = line.strip().upper()
            if answer == "R":
                played = presenter.play(presented)
                continue
            if answer in PATTERN_NAMES:
                break
            say(f"  {line.strip()!r} is not a pattern name ({ANSWER_HELP})")
        rec = {"type": "trial", "participant": pid, "trial": i, "presented": presented, "answer": answer,
               "correct": answer == presented, "t_unix": time.time(), "played": played}
        log.append(rec)
        st.answers[i] = rec
    say(f"participant {pid}: done, {len(st.order)} trials in {log.path}")
    return st
