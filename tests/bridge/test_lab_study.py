"""Study mode from the browser lab page in headless Chromium: a participant's seeded run (demonstration, then
the 24 trials) answered by clicking the pattern buttons, through the study_web node (the same run_session
and logs as `python -m dandelion.study run`, here with its dry-run presenter: nothing vibrates), with a page
reload in the middle that resumes where the session was; `python -m dandelion.study analyze` reads the log."""
import json
import os
import subprocess
import sys

from bridge_support import ROOT, Proc, start_bridge
from dandelion.study.protocol import PATTERN_NAMES, trial_order
from test_lab_page import page  # noqa: F401  (the fixture)

PROMPT = "document.querySelector('[data-testid=study-prompt]').textContent"
LINES = "document.querySelector('[data-testid=study-lines]').textContent"


def test_a_participant_runs_the_study_from_the_page(roscore, page, tmp_path):  # noqa: F811
    out = tmp_path / "logs"
    bridge = start_bridge()
    node = Proc([sys.executable, os.path.join(ROOT, "nodes", "study_web"), f"_out:={out}", "_dry_run:=true"],
                "study_web", "study_web: ready", timeout_s=30)
    try:
        url = f"http://127.0.0.1:{bridge.port}/"
        page.do("goto", url=url)
        page.wait_text("connection", "connected")
        page.do("eval", js="(document.getElementById('study-participant').value = 'W1', "
                           "document.getElementById('study-seed').value = '5', 0)")
        page.do("wait", js="window.lab.study.status !== null", timeout_s=30)  # the latched status arrived
        page.do("click", testid="study-start")
        for i, p in enumerate(PATTERN_NAMES):
            page.do("wait", js=f"{LINES}.includes('demo {i + 1}/12: {p}') && window.lab.study.status.waiting",
                    timeout_s=20)
            page.do("click", testid="study-next")
        order = trial_order(5)
        answers = [p if i % 3 else PATTERN_NAMES[(PATTERN_NAMES.index(p) + 1) % 12] for i, p in enumerate(order)]
        for i, a in enumerate(answers):
            page.do("wait", js=f"{PROMPT}.includes('Trial {i + 1}/24') && window.lab.study.status.waiting",
                    timeout_s=20)
            if i == 10:  # a reload: the latched status brings the page back to trial 11
                page.do("goto", url=url)
                page.wait_text("connection", "connected")
                page.do("wait", js=f"!!window.lab.study.status && {PROMPT}.includes('Trial 11/24')", timeout_s=20)
            page.do("click", testid=f"study-answer-{a}")
        page.do("wait", js=f"{LINES}.includes('done, 24 trials')", timeout_s=20)
    finally:
        node.stop()
        bridge.stop()
    records = [json.loads(line) for line in open(out / "participant_W1.jsonl")]
    trials = [r for r in records if r["type"] == "trial"]
    assert [r["presented"] for r in trials] == order
    assert [r["answer"] for r in trials] == answers
    assert sum(r["type"] == "demo_done" for r in records) == 1
    res = subprocess.run([sys.executable, "-m", "dandelion.study", "analyze", str(out), "--out", str(tmp_path / "a")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "1 participants, 24 trials" in res.stdout, res.stdout
    correct = sum(a == p for a, p in zip(answers, order))
    assert f"recognition {100 * correct / 24:.1f} %" in res.stdout, res.stdout
