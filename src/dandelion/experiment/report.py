"""results.json, results.md (Tables I and II beside the paper's) and the figures (paper Figs. 6–7).

Pure functions of RunLogs and metric dicts: any stack's logs go through the same code."""
import json
import os

import numpy as np

from dandelion.experiment.metrics import METRIC_KEYS, planar_speed

# Paper Tables I–II (hardware; docs/control.md "Square experiment"). Keys as in results.json.
PAPER = {
    "ring": dict(mean_err_x=0.13, mean_err_y=0.14, max_err_x=0.35, max_err_y=0.36, max_speed=0.69, mean_speed=0.24),
    "tree": dict(mean_err_x=0.14, mean_err_y=0.16, max_err_x=0.35, max_err_y=0.37, max_speed=0.70, mean_speed=0.24),
    "star": dict(mean_err_x=0.10, mean_err_y=0.11, max_err_x=0.27, max_err_y=0.29, max_speed=0.69, mean_speed=0.22),
    "apf": dict(mean_err_x=0.22, mean_err_y=0.22, max_err_x=0.49, max_err_y=0.45, max_speed=0.47, mean_speed=0.20),
    "ground_truth": dict(max_speed=0.65, mean_speed=0.18),
}
PAPER_LAG_S = 1.3
LABELS = {"ring": "Impedance, ring", "tree": "Impedance, tree", "star": "Impedance, star",
          "apf": "Potential field", "rigid": "No impedance (rigid)"}


def result_key(controller: str, mode: str, first_mode: str, follow=None, first_follow=None) -> str:
    """results.json key: the controller name for the first setpoint mode and follow mode; otherwise
    'name@mode', 'name@follow' or 'name@mode+follow' naming what differs from the first."""
    parts = [] if mode == first_mode else [mode.replace("_", "-")]
    if follow is not None and follow != first_follow:
        parts.append(follow)
    return controller if not parts else f"{controller}@{'+'.join(parts)}"


def write_json(path, results: dict):
    with open(path, "w") as f:
        json.dump(results, f, indent=2, sort_keys=False)


def _fmt(v, nd=3):
    return "–" if v is None else f"{v:.{nd}f}"


def _base(key):
    return key.split("@")[0]


def markdown(results: dict) -> str:
    """Tables I and II (plus lag), each measured value beside the paper's and the difference."""
    rows = [k for k in results if k not in ("ground_truth", "parameters")]
    par = results.get("parameters", {})
    lines = ["# Square-following experiment (paper §IV.A, Tables I–II)", "",
             f"Stack: {par.get('stack', '?')}; runs per controller: {par.get('runs', '?')}; "
             f"seed: {par.get('seed', '?')}; setpoint modes: {', '.join(par.get('setpoint_modes', []))}.",
             "Measured values are means over runs (± std over runs); paper values are the hardware figures. "
             "Δ = measured − paper.", ""]

    def table(title, keys, headers, with_gt):
        out = [f"## {title}", "",
               "| controller | " + " | ".join(f"{h} (ours) | {h} (paper) | Δ" for h in headers) + " |",
               "|---|" + "---|---|---|" * len(headers)]
        for k in rows + (["ground_truth"] if with_gt else []):
            r = results[k]
            paper = PAPER.get(_base(k), {})
            label = LABELS.get(_base(k), _base(k)) if k != "ground_truth" else "Ground truth"
            if "@" in k:
                label += f" [{k.split('@')[1]}]"
            cells = []
            for key in keys:
                ours = r.get(key)
                std = r.get(key + "_std")
                pv = paper.get(key)
                o = _fmt(ours) + (f" ± {std:.3f}" if std else "")
                cells.append(f"{o} | {_fmt(pv, 2)} | {_fmt(None if pv is None or ours is None else ours - pv)}")
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        return out + [""]

    lines += table("Table I: tracking error (m)", ["mean_err_x", "mean_err_y", "max_err_x", "max_err_y"],
                   ["mean x", "mean y", "max x", "max y"], False)
    lines += table("Table II: planar speed (m/s)", ["max_speed", "mean_speed"], ["max", "mean"], True)
    lines += ["## Lag (s): delay maximizing the hand–drone position cross-correlation", "",
              "| controller | lag (ours) | paper (all impedance formations) |", "|---|---|---|"]
    for k in rows:
        lines.append(f"| {LABELS.get(_base(k), _base(k))}{' [' + k.split('@')[1] + ']' if '@' in k else ''} | "
                     f"{_fmt(results[k]['lag_s'], 2)} | {PAPER_LAG_S if _base(k) in ('ring', 'tree', 'star') else '–'} |")
    lines += tracking_table(results)
    lines += ["", "## Parameters", "", "```", json.dumps(par, indent=1), "```", ""]
    return "\n".join(lines)


def _label(k):
    return LABELS.get(_base(k), _base(k)) + (f" [{k.split('@')[1]}]" if "@" in k else "")


def tracking_table(results: dict) -> list:
    """Markdown lines: per row the tracking figures and what following must not cost (jitter at rest, the
    response to a push; experiment.response), when they were measured."""
    rows = [k for k in results if k not in ("ground_truth", "parameters")]
    out = ["", "## Tracking and compliance", "",
           "Mean 3-D error |drone − (hand + offset)|; min hand sep.: the smallest drone–hand distance; safety: "
           "the safety filter's interventions in the first run. Jitter at rest: RMS of the setpoints and of the "
           "drones' mocap positions, hand still. Push: a 2 N step force on the drone most others hang from, "
           "the hand on a 0.15 m circle at 0.25 m/s: the drone's peak displacement, its settling time (within "
           "10 % of the peak), the other drones' largest displacement; step: its reference moved by 0.1 m.", "",
           "| controller | mean 3-D err (m) | lag (s) | max speed (m/s) | min hand sep. (m) | safety | "
           "jitter setpoint / drone (mm) | push: peak (m) / settle (s) | others (m) | step: peak (m) / settle (s) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for k in rows:
        r = results[k]
        rs = r.get("response") or {}
        j = (f"{rs['jitter_setpoint_m'] * 1e3:.2f} / {rs['jitter_drone_m'] * 1e3:.2f}"
             if rs.get("jitter_setpoint_m") is not None else "–")
        push = (f"{rs['force_peak_drone_m']:.4f} / {rs['force_settle_drone_s']:.2f}"
                if rs.get("force_peak_drone_m") is not None else "–")
        others = _fmt(rs.get("force_peak_others_m"), 4)
        step = (f"{rs['position_peak_setpoint_m']:.4f} / {rs['position_settle_setpoint_s']:.2f}"
                if rs.get("position_peak_setpoint_m") is not None else "–")
        safety = ", ".join(f"{a} {b}" for a, b in sorted((r.get("safety_counts") or {}).items())) or "none"
        out.append(f"| {_label(k)} | {_fmt(r.get('mean_err_3d'))} | {_fmt(r.get('lag_s'), 2)} | "
                   f"{_fmt(r.get('max_speed'), 2)} | {_fmt(r.get('min_hand_sep_m'))} | {safety} | {j} | {push} | "
                   f"{others} | {step} |")
    return out


def plot_xy(path, logs: dict, title="XY trajectories (paper Fig. 6)"):
    """One panel per controller: the leader's path and each drone's path minus its offset."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(logs)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        log = logs[name]
        ax.plot(log.hand[:, 0], log.hand[:, 1], "k-", lw=2, label="leader")
        for i in range(log.offsets.shape[0]):
            d = log.drones[:, i] - log.offsets[i]
            ax.plot(d[:, 0], d[:, 1], lw=1, label=f"D{i + 1} − offset")
        ax.set_title(LABELS.get(_base(name), name) + (f"\n[{name.split('@')[1]}]" if "@" in name else ""), fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_speed(path, logs: dict, title="Planar speed (paper Fig. 7)"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(logs)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.9 * len(names)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        log = logs[name]
        ax.plot(log.t, planar_speed(log.t, log.hand), "k-", lw=1.5, label="leader")
        sp = planar_speed(log.t, log.drones)
        for i in range(sp.shape[1]):
            ax.plot(log.t, sp[:, i], lw=0.8, label=f"D{i + 1}")
        ax.set_ylabel("m/s")
        ax.set_title(LABELS.get(_base(name), name) + (f" [{name.split('@')[1]}]" if "@" in name else ""), fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
