"""A study run killed with SIGKILL mid-trial (the real `python -m dandelion.study run` process, no chance
to clean up) resumes at the first unanswered trial: no trial lost, none recorded twice."""
import json
import os
import selectors
import signal
import subprocess
import sys
import time

from dandelion.study.analysis import load_trials
from dandelion.study.protocol import log_path, participant_seed, trial_order

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
PID = "KILL1"


class StudyProcess:
    """One `study run --dry-run --no-demo` process whose prompts are read as they come."""

    def __init__(self, out_dir):
        self.proc = subprocess.Popen([sys.executable, "-u", "-m", "dandelion.study", "run", "--participant", PID,
                                      "--out", out_dir, "--dry-run", "--no-demo"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     cwd=ROOT, bufsize=0)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.proc.stdout, selectors.EVENT_READ)
        self.text = ""

    def wait_for(self, needle, timeout_s=60.0):
        """Output up to and including `needle` (a liveness bound only: a hung process fails here)."""
        deadline = time.monotonic() + timeout_s
        while needle not in self.text:
            assert time.monotonic() < deadline, f"no {needle!r} in {self.text[-2000:]!r}"
            if self.sel.select(timeout=1.0):
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                assert chunk, f"process ended before {needle!r}: {self.text[-2000:]!r}"
                self.text += chunk.decode()
        head, _, tail = self.text.partition(needle)
        self.text = tail
        return head + needle

    def answer(self, line):
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        assert self.proc.wait(timeout=30) == -signal.SIGKILL
        self.close()

    def close(self):
        self.sel.close()
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass


def trial_records(out_dir):
    recs = []
    with open(log_path(out_dir, PID), encoding="utf-8") as f:
        for line in f:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            if r.get("type") == "trial":
                recs.append(r)
    return recs


def test_sigkill_mid_trial_resumes_without_losing_or_duplicating(tmp_path):
    out = str(tmp_path)
    order = trial_order(participant_seed(PID))
    answers = [order[i] if i % 3 else "SF" for i in range(len(order))]    # some wrong, as a participant
    # Each run answers trials start..stop-1, then is killed: at the prompt of the next trial (the pattern
    # has been presented, no answer yet), or right after an answer went to its stdin (the record may or
    # may not be on disk: either way it must end up there exactly once).
    plan = [(5, "at_prompt"), (9, "after_answer"), (14, "at_prompt"), (15, "after_answer"), (20, "at_prompt")]
    start, runs = 0, 0
    for stop, how in plan:
        p = StudyProcess(out)
        runs += 1
        seen = p.wait_for(f"Trial {start + 1}/24")
        if start:
            assert f"resuming at trial {start + 1}/24" in seen
        for i in range(start, stop):
            if i > start:
                p.wait_for(f"Trial {i + 1}/24")
            p.answer(answers[i])
        if how == "at_prompt":
            p.wait_for(f"Trial {stop + 1}/24")
        p.kill()
        done = [r["trial"] for r in trial_records(out)]
        # Every answer acknowledged by the next prompt is on disk, once; the one in flight at most once.
        assert done == list(range(len(done))), done
        assert len(done) in ((stop - 1, stop) if how == "after_answer" else (stop,)), (how, stop, done)
        start = len(done)
    p = StudyProcess(out)
    p.wait_for(f"resuming at trial {start + 1}/24")
    for i in range(start, len(order)):
        p.wait_for(f"Trial {i + 1}/24")
        p.answer(answers[i])
    p.wait_for("done, 24 trials")
    assert p.proc.wait(timeout=30) == 0
    p.close()
    recs = trial_records(out)
    assert sorted(r["trial"] for r in recs) == list(range(24)), [r["trial"] for r in recs]   # none lost, none twice
    for r in recs:
        assert r["presented"] == order[r["trial"]] and r["answer"] == answers[r["trial"]], r
    with open(log_path(out, PID), encoding="utf-8") as f:
        kinds = [json.loads(line)["type"] for line in f if line.strip()]
    assert kinds.count("session") == 1 and kinds.count("resume") == runs
    trials, notes = load_trials(out)
    assert len(trials) == 24 and notes == [], notes
