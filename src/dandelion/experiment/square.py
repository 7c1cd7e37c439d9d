"""The square-following experiment (docs/control.md "Square experiment"): run controllers × setpoint modes × runs on
a stack, average the metrics, write results.json, results.md and the figures."""
import os
import sys
import time

import numpy as np

from dandelion.experiment import report
from dandelion.experiment.metrics import average_runs, run_metrics
from dandelion.experiment.response import response_metrics
from dandelion.experiment.stacks import STACKS, SquareConfig


def run_experiment(controllers, modes, runs, config: SquareConfig, out_dir, seed=0, stack="headless",
                   plots=True, progress="stderr", follows=None, responses=True) -> dict:
    """Returns the results dict (also written to out_dir/results.json and results.md). progress: a text
    stream for one line per run, "stderr" (the default, resolved at call time) or None. follows: the
    follow.tracking modes to run (default: the config's); every mode × follow pair is a row. responses:
    add each row's jitter at rest and step responses (headless stack only, seed ``seed``;
    experiment.response)."""
    if progress == "stderr":
        progress = sys.stderr
    if stack not in STACKS:
        raise ValueError(f"unknown stack {stack!r} (available: {', '.join(STACKS)})")
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    st = STACKS[stack]()
    os.makedirs(out_dir, exist_ok=True)
    results, gt, first_logs = {}, [], {}
    follows = list(follows) if follows else [config.params.follow.tracking]
    variants = [(mode, fol) for mode in modes for fol in follows]
    total = len(controllers) * len(variants) * runs
    done = 0
    wall0 = time.perf_counter()
    sim_s = 0.0
    for mode, fol in variants:
        cfg = config.with_mode(mode).with_tracking(fol)
        for name in controllers:
            key = report.result_key(name, mode, modes[0], fol, follows[0])
            per_run = []
            for r in range(runs):
                t0 = time.perf_counter()
                log = st.fly(name, cfg, seed + r)
                wall = time.perf_counter() - t0
                m = run_metrics(log)
                per_run.append(m)
                gt.append(m["ground_truth"])
                sim_s += log.t[-1]
                done += 1
                if r == 0:
                    first_logs[key] = log
                if progress:
                    print(f"[{done}/{total}] {name} {mode} {fol} run {r + 1}/{runs} (seed {seed + r}): "
                          f"mean err x/y {m['mean_err_x']:.3f}/{m['mean_err_y']:.3f} m, lag {m['lag_s']:.2f} s, "
                          f"{log.t[-1]:.1f} s simulated in {wall:.2f} s ({log.t[-1] / wall:.0f}x real time)"
                          + (f", safety: {log.safety_counts}" if log.safety_counts else ""),
                          file=progress, flush=True)
            entry = average_runs(per_run)
            entry["setpoint_mode"] = mode
            entry["tracking"] = fol
            entry["safety_counts"] = first_logs[key].safety_counts
            if responses and stack == "headless":     # the push and rest runs are headless ones
                entry["response"] = response_metrics(name, cfg, seed)
            results[key] = entry
    results["ground_truth"] = {"max_speed": float(np.mean([g["max_speed"] for g in gt])),
                               "mean_speed": float(np.mean([g["mean_speed"] for g in gt]))}
    params = config.describe()
    params.update(stack=stack, runs=runs, seed=seed, controllers=list(controllers),
                  setpoint_modes=[m for m in modes], follows=follows, wall_s=round(time.perf_counter() - wall0, 2),
                  real_time_factor=round(sim_s / max(time.perf_counter() - wall0, 1e-9), 1))
    results["parameters"] = params
    report.write_json(os.path.join(out_dir, "results.json"), results)
    with open(os.path.join(out_dir, "results.md"), "w") as f:
        f.write(report.markdown(results))
    if plots:
        for mode, fol in variants:
            keys = [report.result_key(n, mode, modes[0], fol, follows[0]) for n in controllers]
            sub = {k: first_logs[k] for k in keys}
            suffix = mode.replace("_", "-") + ("" if len(follows) == 1 else f"-{fol}")
            report.plot_xy(os.path.join(out_dir, f"fig6_xy_{suffix}.png"), sub,
                           f"XY trajectories, {suffix} (paper Fig. 6)")
            report.plot_speed(os.path.join(out_dir, f"fig7_speed_{suffix}.png"), sub,
                              f"Planar speed, {suffix} (paper Fig. 7)")
    if progress:
        print(f"wrote {out_dir}/results.json, results.md and figures "
              f"({params['wall_s']} s wall, {params['real_time_factor']}x real time overall)", file=progress)
    return results
