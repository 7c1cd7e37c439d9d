"""The tracking options side by side, headless, in one run (docs/control.md "Tracking that keeps up").

python bench/bench_tracking.py [--runs 3] [--controllers star,ring,tree] [--options 5,0] [--trims] [--json FILE]

Each option is a setpoint mode, a follow.tracking mode, K_v, a prediction horizon and a pipeline; for each
controller it prints the square's mean/max error (per axis and 3-D), lag, peak speed, the smallest
drone–hand distance and the safety filter's interventions (means over seeds 0..runs-1), then the jitter at
rest and the response to a 2 N step force and to a 0.1 m step of the reference (experiment.response,
seed 0). --trims also lists every intervention of the square's runs: the rule, the drone, the hand's
estimated speed and acceleration (the controller's feed-forward estimate), the raw setpoint's distance to
the hand and to its nearest neighbour, and what the filter took off (position mm, velocity and acceleration
feed-forward); then a count per rule, split at a hand acceleration of STEADY_M_S2 (steady following below it,
corners and the start above it; the first TRIM_ROWS listed). Figures, never pass/fail.
"""
import argparse
from collections import Counter
from dataclasses import replace
import json
import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import re

import numpy as np

from dandelion.experiment.metrics import run_metrics
from dandelion.experiment.response import response_metrics
from dandelion.experiment.stacks import PIPELINES, HeadlessStack, SquareConfig

# label, setpoint mode, tracking, K_v (N·s/m), predict_s (s), pipeline
OPTIONS = (
    ("paper, position setpoints", "position", "paper", 12.6, 0.0, "ideal"),
    ("paper, full state", "full_state", "paper", 12.6, 0.0, "ideal"),
    ("lower K_v = 3, full state", "full_state", "paper", 3.0, 0.0, "ideal"),
    ("steady-lag feed-forward, full state", "full_state", "steady", 12.6, 0.0, "ideal"),
    ("feedforward, position setpoints", "position", "feedforward", 12.6, 0.0, "ideal"),
    ("feedforward, full state", "full_state", "feedforward", 12.6, 0.0, "ideal"),
    ("paper, full state, lab pipeline", "full_state", "paper", 12.6, 0.0, "lab"),
    ("feedforward, full state, lab pipeline", "full_state", "feedforward", 12.6, 0.0, "lab"),
    ("feedforward + prediction 0.08 s, lab pipeline", "full_state", "feedforward", 12.6, 0.08, "lab"),
)


STEADY_M_S2 = 0.1   # hand acceleration estimate below which a tick counts as steady following (--trims)
TRIM_ROWS = 40      # --trims lists at most this many interventions per option and controller (all are counted)


def config_for(mode, tracking, kv, predict_s, pipeline) -> SquareConfig:
    base = SquareConfig()
    p = base.params
    p = replace(p, impedance=replace(p.impedance, velocity_gain_ns_m=kv),
                follow=replace(p.follow, predict_s=predict_s))
    lat_m, lat_sp = PIPELINES[pipeline]
    cfg = replace(base, params=p, mocap_latency_s=lat_m, setpoint_latency_s=lat_sp)
    return cfg.with_mode(mode).with_tracking(tracking)


class TrimLog:
    """on_trim for HeadlessStack.fly: one row per intervention (see the module docstring)."""

    def __init__(self):
        self.rows = []
        self.seed = 0

    def __call__(self, t_s, ctrl, raw, out, notes, drone_m, hand_m, hand_vel):
        hand = np.asarray(hand_m, float)
        acc = getattr(ctrl, "_hand_acc", None)
        a = float(np.linalg.norm(acc)) if acc is not None else float("nan")
        v = float(np.linalg.norm(hand_vel)) if hand_vel is not None else float("nan")
        for kind, msg in notes:
            m = re.search(r"drones? (\d+)", msg)
            i = int(m.group(1)) - 1 if m else None
            row = {"seed": self.seed, "t_s": t_s, "rule": kind, "drone": None if i is None else i + 1,
                   "hand_speed_m_s": v, "hand_accel_m_s2": a, "message": msg}
            if i is not None and i < raw.n:
                p = raw.position
                others = np.delete(p, i, axis=0)
                row.update(
                    hand_dist_m=float(np.linalg.norm(p[i] - hand)),
                    neighbour_dist_m=float(np.min(np.linalg.norm(others - p[i], axis=1))) if len(others) else None,
                    trim_pos_mm=float(np.linalg.norm(out.position[i] - p[i]) * 1e3),
                    trim_vel_m_s=float(np.linalg.norm(out.velocity[i] - raw.velocity[i])),
                    trim_acc_m_s2=float(np.linalg.norm(out.acceleration[i] - raw.acceleration[i])))
            self.rows.append(row)

    def summary(self) -> dict:
        steady = Counter(r["rule"] for r in self.rows if r["hand_accel_m_s2"] < STEADY_M_S2)
        other = Counter(r["rule"] for r in self.rows if not r["hand_accel_m_s2"] < STEADY_M_S2)
        return {"steady": dict(steady), "accelerating": dict(other)}

    def print(self, label):
        f = lambda v, nd=3: "–" if v is None else f"{v:.{nd}f}"
        print(f"  trims of {label}: seed | t (s) | rule | drone | hand speed (m/s) | hand accel (m/s²) | "
              f"to hand (m) | to neighbour (m) | trimmed pos (mm) / vel (m/s) / acc (m/s²)")
        for r in self.rows[:TRIM_ROWS]:
            print(f"  {r['seed']} | {r['t_s']:.2f} | {r['rule']} | {r['drone'] or '–'} | {r['hand_speed_m_s']:.3f} | "
                  f"{r['hand_accel_m_s2']:.3f} | {f(r.get('hand_dist_m'))} | {f(r.get('neighbour_dist_m'))} | "
                  f"{f(r.get('trim_pos_mm'), 2)} / {f(r.get('trim_vel_m_s'))} / {f(r.get('trim_acc_m_s2'))}")
        if len(self.rows) > TRIM_ROWS:
            print(f"  ... and {len(self.rows) - TRIM_ROWS} more")
        s = self.summary()
        print(f"  per rule, hand accel < {STEADY_M_S2} m/s²: {s['steady'] or 0}; above: {s['accelerating'] or 0}")


def measure(controller, cfg, runs, trims=None) -> dict:
    per, safety = [], {}
    for seed in range(runs):
        if trims is not None:
            trims.seed = seed
        log = HeadlessStack().fly(controller, cfg, seed, on_trim=trims)
        per.append(run_metrics(log))
        for k, v in log.safety_counts.items():
            safety[k] = safety.get(k, 0) + v
    out = {k: float(np.mean([m[k] for m in per])) for k in per[0] if k != "ground_truth"}
    out["safety_counts"] = safety
    out.update(response_metrics(controller, cfg, 0))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--controllers", default="star,ring,tree")
    ap.add_argument("--options", default=None, help="comma list of option numbers (0-based, the table's "
                    "order; default all)")
    ap.add_argument("--trims", action="store_true", help="list every intervention (module docstring)")
    ap.add_argument("--json", default=None, help="also write the figures here")
    a = ap.parse_args(argv)
    chosen = OPTIONS if a.options is None else [OPTIONS[int(i)] for i in a.options.split(",")]
    res = {}
    print("option | controller | mean err x/y (m) | max err x (m) | mean 3-D (m) | lag (s) | max speed (m/s) | "
          "min hand sep (m) | safety | jitter sp/drone (mm) | push peak (m)/settle (s) | others (m) | "
          "step peak (m)/settle (s)")
    for label, mode, tracking, kv, pred, pipe in chosen:
        cfg = config_for(mode, tracking, kv, pred, pipe)
        for c in a.controllers.split(","):
            trims = TrimLog() if a.trims else None
            m = measure(c, cfg, a.runs, trims)
            if trims is not None:
                m["trims"] = trims.summary()
            res[f"{label} | {c}"] = m
            fmt = lambda v, nd=3: "–" if v is None else f"{v:.{nd}f}"
            print(f"{label} | {c} | {m['mean_err_x']:.3f}/{m['mean_err_y']:.3f} | {m['max_err_x']:.3f} | "
                  f"{m['mean_err_3d']:.3f} | {m['lag_s']:.2f} | {m['max_speed']:.2f} | {m['min_hand_sep_m']:.3f} | "
                  f"{sum(m['safety_counts'].values())} | {m['jitter_setpoint_m'] * 1e3:.2f}/{m['jitter_drone_m'] * 1e3:.2f} | "
                  f"{fmt(m['force_peak_drone_m'], 4)}/{fmt(m['force_settle_drone_s'], 2)} | "
                  f"{fmt(m['force_peak_others_m'], 4)} | "
                  f"{fmt(m['position_peak_setpoint_m'], 4)}/{fmt(m['position_settle_setpoint_s'], 2)}", flush=True)
            if trims is not None:
                trims.print(f"{label} | {c}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
