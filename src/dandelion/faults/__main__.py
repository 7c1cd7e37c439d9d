"""python -m dandelion.faults campaign --sessions N --seed S --out DIR [--rate-hz R] [--link-loss P] [--jobs J]
python -m dandelion.faults replay --seed S --index K [--rate-hz R] [--link-loss P]

campaign: N random sessions with random faults, the invariants checked every tick; writes DIR/summary.json
and DIR/violations.jsonl (one line per violating session, with the command that replays it); progress on
stderr; exit status 1 when a session violated an invariant. replay: one session of that campaign, printed
as it runs (faults, transitions, driver actions, violations)."""
import argparse
import json
import sys

from dandelion.core.state_machine import LINK_LOSS_POLICIES
from dandelion.faults.campaign import campaign, run_session, session_seed
from dandelion.faults.scenario import Scenario


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dandelion.faults", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("campaign", "replay"):
        p = sub.add_parser(name)
        p.add_argument("--seed", type=int, required=True)
        p.add_argument("--rate-hz", type=float, default=25.0, help="the swarm loop's rate (default 25)")
        p.add_argument("--link-loss", choices=LINK_LOSS_POLICIES, default=None,
                       help="the link-loss policy of every session (default: drawn per session)")
        if name == "campaign":
            p.add_argument("--sessions", type=int, required=True)
            p.add_argument("--out", required=True)
            p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
        else:
            p.add_argument("--index", type=int, required=True)
    a = ap.parse_args(argv)
    if not (a.rate_hz >= 10.0):
        ap.error(f"--rate-hz must be at least 10, got {a.rate_hz}")
    if a.cmd == "campaign":
        if a.sessions < 1 or a.jobs < 1:
            ap.error("--sessions and --jobs must be at least 1")
        s = campaign(a.sessions, a.seed, a.out, a.rate_hz, a.link_loss, a.jobs)
        print(json.dumps({k: s[k] for k in ("sessions", "violating_sessions", "violations",
                                              "violations_per_invariant", "faults_injected", "wall_s")}))
        for cmd in s["replay"]:
            print(cmd)
        return 1 if s["violating_sessions"] else 0
    sc = Scenario.generate(session_seed(a.seed, a.index), rate_hz=a.rate_hz, link_loss=a.link_loss)
    for line in sc.describe():
        print(line)
    trace = []
    r = run_session(sc, trace)
    for line in trace:
        print(line)
    print(f"{len(r['violations'])} violation(s); {r['sim_s']:.1f} s simulated, {r['counts']['ticks']} ticks")
    return 1 if r["violations"] else 0


if __name__ == "__main__":
    sys.exit(main())
