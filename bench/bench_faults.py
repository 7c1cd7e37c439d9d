"""The headless fault campaign at scale (dandelion.faults): 10,000 seeded sessions by default. Prints the
campaign's figures (sessions, faults injected, violations per invariant, minimum separations) and its cost
(wall time, sessions/s, simulated seconds per wall second); never fails on time, but exits 1 when a session
broke an invariant (the replay commands it prints say which). The test suite runs the first 16 sessions of seed 21
at 20 Hz (tests/unit/test_faults.py); `--sessions 200 --seed 21 --rate-hz 20` is the same campaign, longer.

    python bench/bench_faults.py [--sessions 10000] [--seed 1] [--jobs 2] [--rate-hz 25] [--out DIR]
"""
import argparse
import json
import os
import tempfile
import time

from dandelion.faults.campaign import campaign


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--rate-hz", type=float, default=25.0)
    ap.add_argument("--out", default=None, help="where summary.json goes (default: a temporary directory)")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="bench_faults_")
    t0, c0 = time.perf_counter(), time.process_time()
    s = campaign(a.sessions, a.seed, out, a.rate_hz, None, a.jobs)
    wall = time.perf_counter() - t0
    tot = s["totals"]
    print(f"fault campaign: {s['sessions']} sessions (seed {a.seed}, {a.rate_hz:g} Hz, {a.jobs} jobs), "
          f"{s['faults_injected']} faults, link_loss {s['link_loss']}")
    print(f"  violating sessions {s['violating_sessions']}, violations {s['violations']}: "
          + json.dumps({k: v for k, v in s["violations_per_invariant"].items() if v}))
    print(f"  faults per kind: {json.dumps(s['faults_per_kind'])}")
    print(f"  simulated {tot['sim_s']:.0f} s in {tot['ticks']} ticks; {tot['contacts']} contacts, "
          f"{tot['services']} service calls, {tot['stalls']} clock stalls, {tot['lost_setpoints']} setpoints lost, "
          f"{tot['held_back_setpoints']} held back (too soon after a land to take the drone back)")
    print(f"  min drone-drone {s['min_drone_separation_m']:.3f} m, drone-hand {s['min_hand_separation_m']:.3f} m; "
          f"lost drones: to the hand {s['min_lost_drone_hand_m']} m, to a landing drone {s['min_lost_drone_drone_m']} m; "
          f"left hovering without a link {tot['unreachable_hover']}")
    print(f"  wall {wall:.1f} s ({a.sessions / wall:.1f} sessions/s, {tot['sim_s'] / wall:.0f}x real time), "
          f"this process's CPU {time.process_time() - c0:.1f} s; summary: {os.path.join(out, 'summary.json')}")
    for cmd in s["replay"][:20]:
        print("  replay: " + cmd)
    return 1 if s["violating_sessions"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
