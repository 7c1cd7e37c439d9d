"""The browser lab's whole demo: `tests/ros/browser_lab.test` with all three objects (`demo_objects:=3`: the 12
patterns, 3 textures x 4 directions), where `make test` runs the one-object version. Prints the session's
timeline, the patterns the page's haptics log shows against the 12 expected, the time from the launch to the
end, and the same for the one-object run beside it (the ratio is what the short version saves).

Usage: python bench/bench_browser_demo.py [--objects 3] [--no-short]
Exit 1 when the whole demo's rostest fails (a pattern missing, a state sequence broken); never on time.
"""
import argparse
import ast
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH = os.path.join(ROOT, "tests", "ros", "browser_lab.test")


def run(objects: int) -> dict:
    """One rostest run with ``objects`` objects: its outcome, wall time and what the test logged."""
    home = tempfile.mkdtemp(prefix="bench_browser_demo-")
    env = dict(os.environ, ROS_HOME=home, ROS_LOG_DIR=os.path.join(home, "log"))
    env.pop("ROS_MASTER_URI", None)
    print(f"browser demo: rostest browser_lab.test demo_objects:={objects} ...", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    p = subprocess.run(["rostest", "--text", LAUNCH, f"demo_objects:={objects}"], env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall_s = time.monotonic() - t0
    out = re.sub(r"\x1b\[[0-9;]*m", "", p.stdout)
    ok = p.returncode == 0 and "RESULT: SUCCESS" in out
    if ok:
        shutil.rmtree(home, ignore_errors=True)
    else:
        out += f"\n(the nodes' logs are kept in {home}/log)"
    timeline = re.search(r"browser lab: timeline (\[.*\])", out)
    played = re.search(r"browser lab: haptics log (\[.*\])", out)
    return {"objects": objects, "ok": ok, "wall_s": wall_s,
            "timeline": timeline.group(1) if timeline else "(not logged)",
            "played": ast.literal_eval(played.group(1)) if played else [], "tail": out[-3000:]}


def report(r: dict) -> None:
    expected = {t + d for t in "SER"[:r["objects"]] for d in "FBRL"}
    got = set(r["played"])
    print(f"demo_objects={r['objects']}: {'passed' if r['ok'] else 'FAILED'} in {r['wall_s']:.1f} s (launch to end)")
    print(f"  timeline  {r['timeline']}")
    print(f"  patterns  {len(got & expected)} of {len(expected)} expected"
          + (f"; missing {sorted(expected - got)}" if expected - got else "")
          + (f"; unexpected {sorted(got - expected)}" if got - expected else ""))
    if not r["ok"]:
        print(r["tail"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", type=int, default=3, help="objects the whole demo visits (1-3)")
    ap.add_argument("--no-short", action="store_true", help="skip the one-object run beside it")
    args = ap.parse_args(argv)
    whole = run(args.objects)
    report(whole)
    if not args.no_short:
        short = run(1)
        report(short)
        print(f"whole / one-object wall time: {whole['wall_s'] / max(short['wall_s'], 1e-9):.2f}")
    try:
        load = os.getloadavg()[0]
        print(f"machine load average at the end: {load:.1f}")
    except OSError:
        pass
    return 0 if whole["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
