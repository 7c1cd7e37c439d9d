"""Full-stack vs headless square experiment (docs/control.md "Square experiment"; the two should
agree on mean errors within 2 cm).

Runs `python -m dandelion.experiment square` twice with the same options, --stack headless and --stack ros
(software Crazyflies, cflib, the crazyflie and swarm nodes, in real time), and prints per controller the
mean errors of both and their difference against the 2 cm target. Prints figures; never fails on them.

    python bench/bench_swarm_square_ros.py [--controllers star,ring,tree,apf,rigid] [--laps 3] [--runs 1]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

TARGET_M = 0.02


def run(stack, args, out):
    cmd = [sys.executable, "-m", "dandelion.experiment", "square", "--stack", stack, "--controllers",
           args.controllers, "--runs", str(args.runs), "--laps", str(args.laps), "--setpoint", args.setpoint,
           "--out", out, "--no-plots"]
    t0 = time.monotonic()
    subprocess.run(cmd, check=True)
    return json.load(open(os.path.join(out, "results.json"))), time.monotonic() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--controllers", default="star,ring,tree,apf,rigid")
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--setpoint", default="position")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="bench-square-ros-")
    hl, t_hl = run("headless", a, os.path.join(out, "headless"))
    ros, t_ros = run("ros", a, os.path.join(out, "ros"))
    print(f"\nsquare, {a.laps} laps, {a.runs} run(s), {a.setpoint} setpoints; headless {t_hl:.0f} s, ros {t_ros:.0f} s wall")
    print("| controller | mean err x/y headless (m) | mean err x/y ros (m) | |Δ| x/y (m) | max |Δ| / 2 cm | lag hl/ros (s) |")
    print("|---|---|---|---|---|---|")
    for c in a.controllers.split(","):
        h, r = hl[c], ros[c]
        dx, dy = abs(h["mean_err_x"] - r["mean_err_x"]), abs(h["mean_err_y"] - r["mean_err_y"])
        print(f"| {c} | {h['mean_err_x']:.3f} / {h['mean_err_y']:.3f} | {r['mean_err_x']:.3f} / {r['mean_err_y']:.3f} "
              f"| {dx:.3f} / {dy:.3f} | {max(dx, dy) / TARGET_M:.2f} | {h['lag_s']:.2f} / {r['lag_s']:.2f} |")
    print(f"results in {out}/headless and {out}/ros")


if __name__ == "__main__":
    main()
