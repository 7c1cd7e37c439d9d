"""The tracking options side by side, headless, in one run (docs/control.md "Tracking that keeps up").

python bench/bench_tracking.py [--runs 3] [--controllers star,ring,tree] [--json FILE]

Each option is a setpoint mode, a follow.tracking mode, K_v, a prediction horizon and a pipeline; for each
controller it prints the square's mean/max error (per axis and 3-D), lag, peak speed, the smallest
drone–hand distance and the safety filter's interventions (means over seeds 0..runs-1), then the jitter at
rest and the response to a 2 N step force and to a 0.1 m step of the reference (experiment.response,
seed 0). Figures, never pass/fail.
"""
import argparse
from dataclasses import replace
import json
import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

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


def config_for(mode, tracking, kv, predict_s, pipeline) -> SquareConfig:
    base = SquareConfig()
    p = base.params
    p = replace(p, impedance=replace(p.impedance, velocity_gain_ns_m=kv),
                follow=replace(p.follow, predict_s=predict_s))
    lat_m, lat_sp = PIPELINES[pipeline]
    cfg = replace(base, params=p, mocap_latency_s=lat_m, setpoint_latency_s=lat_sp)
    return cfg.with_mode(mode).with_tracking(tracking)


def measure(controller, cfg, runs) -> dict:
    per, safety = [], {}
    for seed in range(runs):
        log = HeadlessStack().fly(controller, cfg, seed)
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
    ap.add_argument("--json", default=None, help="also write the figures here")
    a = ap.parse_args(argv)
    res = {}
    print("option | controller | mean err x/y (m) | max err x (m) | mean 3-D (m) | lag (s) | max speed (m/s) | "
          "min hand sep (m) | safety | jitter sp/drone (mm) | push peak (m)/settle (s) | others (m) | "
          "step peak (m)/settle (s)")
    for label, mode, tracking, kv, pred, pipe in OPTIONS:
        cfg = config_for(mode, tracking, kv, pred, pipe)
        for c in a.controllers.split(","):
            m = measure(c, cfg, a.runs)
            res[f"{label} | {c}"] = m
            fmt = lambda v, nd=3: "–" if v is None else f"{v:.{nd}f}"
            print(f"{label} | {c} | {m['mean_err_x']:.3f}/{m['mean_err_y']:.3f} | {m['max_err_x']:.3f} | "
                  f"{m['mean_err_3d']:.3f} | {m['lag_s']:.2f} | {m['max_speed']:.2f} | {m['min_hand_sep_m']:.3f} | "
                  f"{sum(m['safety_counts'].values())} | {m['jitter_setpoint_m'] * 1e3:.2f}/{m['jitter_drone_m'] * 1e3:.2f} | "
                  f"{fmt(m['force_peak_drone_m'], 4)}/{fmt(m['force_settle_drone_s'], 2)} | "
                  f"{fmt(m['force_peak_others_m'], 4)} | "
                  f"{fmt(m['position_peak_setpoint_m'], 4)}/{fmt(m['position_settle_setpoint_s'], 2)}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
