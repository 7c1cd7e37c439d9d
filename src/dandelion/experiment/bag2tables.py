"""A session's rosbag -> the experiment's tables and plots, plus the session summary.

    python -m dandelion.experiment.bag2tables BAG --out DIR

Reads the swarm state (what the swarm node saw every tick: state, hand and drone mocap, errors, separations),
the contacts, the haptic patterns played and every drone's health from the bag (dandelion.ros.bag_reader,
the contract's topics; the rest of this module is pure). The FOLLOW part becomes a
RunLog and goes through the square experiment's metrics and report (dandelion.experiment.metrics/report):
results.json and results.md hold Tables I–II for it, fig6_xy.png and fig7_speed.png its trajectories and
speeds; session.json the state transitions, time per state, minimum separations, contacts and haptic
patterns; session.png a timeline (state, tracking error, separations).
"""
import argparse
import json
import os
import sys

import numpy as np

from dandelion.core.state_machine import FLYING_AFTER_TAKEOFF, SwarmState
from dandelion.experiment import report
from dandelion.experiment.metrics import RunLog, run_metrics

from dandelion.ros import contract


_AFTER_TAKEOFF_NAMES = frozenset(st.value for st in FLYING_AFTER_TAKEOFF)


def summarize(states, contacts, played, health) -> dict:
    if not states:
        raise ValueError(f"the bag has no {contract.STATE} messages")
    t0 = states[0][0]
    t = np.array([s for s, _ in states]) - t0
    names = [m.state for _, m in states]
    transitions = [{"t_s": 0.0, "state": names[0], "event": states[0][1].last_event}]
    for k in range(1, len(names)):
        if names[k] != names[k - 1]:
            transitions.append({"t_s": round(float(t[k]), 3), "state": names[k], "event": states[k][1].last_event})
    time_in = {}
    for k in range(1, len(t)):
        time_in[names[k - 1]] = time_in.get(names[k - 1], 0.0) + float(t[k] - t[k - 1])
    flying = np.array([n in _AFTER_TAKEOFF_NAMES for n in names])
    dd = np.array([m.min_drone_separation_m for _, m in states])
    dh = np.array([m.min_hand_separation_m for _, m in states])
    follow = np.array([n == "FOLLOW" for n in names])
    err = np.array([[np.linalg.norm([d.error.x, d.error.y, d.error.z]) for d in m.drones] for _, m in states])
    following = follow_mask(states)
    out = {
        "duration_s": round(float(t[-1]), 2),
        "transitions": transitions,
        "state_sequence": [x["state"] for x in transitions],
        "time_in_state_s": {k: round(v, 2) for k, v in time_in.items()},
        "min_drone_separation_m": _min_valid(dd[flying]),
        "min_hand_separation_m": _min_valid(dh[flying]),
        "follow_error_m": ({"mean": float(err[following].mean()), "max": float(err[following].max()),
                            "per_drone_max": np.where(following, err, 0.0).max(axis=0).round(4).tolist()}
                           if following.any() else None),
        "contacts": [{"t_s": round(ts - t0, 3), "event": "BEGIN" if m.event == 0 else "END", "surface": m.surface,
                      "direction": m.direction} for ts, m in contacts],
        "haptics_played": [{"t_s": round(ts - t0, 3), "pattern": m.pattern, "surface": m.surface,
                            "freq_hz": round(float(m.freq_hz), 2), "fingers": list(m.fingers),
                            "planned_onset_s": [round(x, 3) for x in m.planned_onset_s],
                            "sent_onset_s": [round(x, 3) for x in m.sent_onset_s]} for ts, m in played],
        "final_state": names[-1],
        "drones_final": {n: {"flying": bool(h.flying), "flight_mode": h.flight_mode, "health": h.health}
                         for n, h in sorted(health.items())},
        "topology": states[-1][1].topology,
    }
    return out


def _min_valid(a):
    a = a[np.isfinite(a) & (a >= 0)]
    return float(a.min()) if a.size else None


def follow_mask(states):
    """(ticks, drones) bool: the drone's own hand was in FOLLOW. With one hand that is the swarm's state; with
    several, each drone's hand's (SwarmState.hands), so a drone on the floor or taking off for the other hand
    is not counted as a tracking error of the one that follows."""
    rows = []
    for _, m in states:
        by_hand = {h.name: h.state for h in m.hands} if len(m.hands) > 1 else {}
        rows.append([by_hand.get(d.hand, m.state) == "FOLLOW" for d in m.drones])
    return np.array(rows, dtype=bool).reshape(len(states), -1)


def follow_runlog(states):
    """The longest FOLLOW stretch of the default hand as a RunLog of that hand's drones (offsets recovered from
    the published errors: error = drone − (hand + offset))."""
    names = [m.state for _, m in states]
    best, cur = (0, 0), None
    for k, n in enumerate(names + ["END"]):
        if n == "FOLLOW" and cur is None:
            cur = k
        elif n != "FOLLOW" and cur is not None:
            if k - cur > best[1] - best[0]:
                best = (cur, k)
            cur = None
    a, b = best
    if b - a < 10:
        return None
    seg = states[a:b]
    t = np.array([s for s, _ in seg])
    keep = np.concatenate([[True], np.diff(t) > 0])
    seg = [x for x, k in zip(seg, keep) if k]
    t = np.array([s for s, _ in seg])
    hand = np.array([[m.hand.position.x, m.hand.position.y, m.hand.position.z] for _, m in seg])
    first = seg[0][1]
    default = first.hands[0].name if len(first.hands) > 1 else None
    mine = [j for j, d in enumerate(first.drones) if default is None or d.hand == default]
    drones = np.array([[[m.drones[j].position.x, m.drones[j].position.y, m.drones[j].position.z] for j in mine]
                       for _, m in seg])
    err = np.array([[[m.drones[j].error.x, m.drones[j].error.y, m.drones[j].error.z] for j in mine] for _, m in seg])
    offsets = np.median(drones - hand[:, None, :] - err, axis=0)
    return RunLog(t - t[0], hand, drones, offsets, controller=seg[0][1].topology)


def plot_session(path, states):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t0 = states[0][0]
    t = np.array([s for s, _ in states]) - t0
    order = [s.value for s in SwarmState]
    lvl = [order.index(m.state) if m.state in order else -1 for _, m in states]
    err = np.array([[np.linalg.norm([d.error.x, d.error.y, d.error.z]) for d in m.drones] for _, m in states])
    z = np.array([[d.position.z for d in m.drones] for _, m in states])
    dd = np.array([m.min_drone_separation_m for _, m in states])
    dh = np.array([m.min_hand_separation_m for _, m in states])
    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    ax[0].step(t, lvl, where="post")
    ax[0].set_yticks(range(len(order)))
    ax[0].set_yticklabels(order, fontsize=7)
    ax[0].set_title("swarm state")
    ax[1].plot(t, z)
    ax[1].set_ylabel("drone z (m)")
    e = np.where(follow_mask(states), err, np.nan)
    ax[2].plot(t, e)
    ax[2].set_ylabel("|error| in FOLLOW (m)")
    ax[3].plot(t, np.where(dd >= 0, dd, np.nan), label="min drone–drone")
    ax[3].plot(t, np.where(dh >= 0, dh, np.nan), label="min drone–hand")
    ax[3].set_ylabel("m")
    ax[3].set_xlabel("t (s)")
    ax[3].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def bag_to_tables(bag_path, out_dir, plots=True) -> dict:
    """Write session.json, results.json, results.md and the figures into out_dir; returns the summary."""
    from dandelion.ros.bag_reader import read_bag   # rosbag only there
    states, contacts, played, health = read_bag(bag_path)
    summary = summarize(states, contacts, played, health)
    os.makedirs(out_dir, exist_ok=True)
    log = follow_runlog(states)
    files = ["session.json"]
    if log is not None:
        m = run_metrics(log)
        name = log.controller or "follow"
        results = {name: {k: v for k, v in m.items() if k != "ground_truth"},
                   "ground_truth": m["ground_truth"],
                   "parameters": {"stack": "ros (from a session bag)", "runs": 1, "seed": "-",
                                  "setpoint_modes": [], "bag": os.path.abspath(bag_path),
                                  "follow_duration_s": round(float(log.t[-1]), 2)}}
        summary["tables"] = results[name]
        report.write_json(os.path.join(out_dir, "results.json"), results)
        with open(os.path.join(out_dir, "results.md"), "w") as f:
            f.write(report.markdown(results))
        files += ["results.json", "results.md"]
        if plots:
            report.plot_xy(os.path.join(out_dir, "fig6_xy.png"), {name: log}, "XY in FOLLOW (hand and drones − offsets)")
            report.plot_speed(os.path.join(out_dir, "fig7_speed.png"), {name: log}, "Planar speed in FOLLOW")
            files += ["fig6_xy.png", "fig7_speed.png"]
    if plots:
        plot_session(os.path.join(out_dir, "session.png"), states)
        files.append("session.png")
    summary["files"] = [os.path.join(out_dir, f) for f in files]
    with open(os.path.join(out_dir, "session.json"), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m dandelion.experiment.bag2tables", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--out", required=True)
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args(argv)
    if not os.path.exists(a.bag):
        print(f"error: {a.bag}: no such file", file=sys.stderr)
        return 2
    try:
        s = bag_to_tables(a.bag, a.out, plots=not a.no_plots)
    except Exception as exc:   # a truncated or foreign bag: say so, no traceback for the user
        print(f"error: {a.bag}: {exc}", file=sys.stderr)
        return 2
    print(f"states: {' -> '.join(s['state_sequence'])}; follow error "
          f"{'n/a' if not s['follow_error_m'] else '%.3f m mean, %.3f m max' % (s['follow_error_m']['mean'], s['follow_error_m']['max'])}; "
          f"wrote {', '.join(s['files'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
