"""Metrics of the square-following experiment from logged time series, whatever produced them
(docs/control.md "Square experiment").

A RunLog holds what any stack (the headless plant, or ROS with software Crazyflies) can record: sample times
t (T,) s, the hand's positions (T, 3) m and the drones' positions (T, N, 3) m as the mocap saw them, and the
formation offsets (N, 3) m. Everything here is a pure function of those arrays."""
from dataclasses import dataclass, field

import numpy as np

SPEED_WINDOW_S = 0.1      # planar speed by a central difference over this window
MAX_LAG_S = 5.0


@dataclass
class RunLog:
    t: np.ndarray
    hand: np.ndarray
    drones: np.ndarray
    offsets: np.ndarray
    controller: str = ""
    setpoint_mode: str = "position"
    seed: int = 0
    safety_counts: dict = field(default_factory=dict)
    setpoints: np.ndarray = None     # (T, N, 3) m, the filtered position setpoints, where a stack logs them

    def __post_init__(self):
        self.t = np.asarray(self.t, float).reshape(-1)
        self.hand = np.asarray(self.hand, float).reshape(-1, 3)
        self.drones = np.asarray(self.drones, float)
        self.offsets = np.asarray(self.offsets, float).reshape(-1, 3)
        T, N = len(self.t), self.offsets.shape[0]
        if self.hand.shape[0] != T or self.drones.shape != (T, N, 3):
            raise ValueError(f"run log: t {self.t.shape}, hand {self.hand.shape}, drones {self.drones.shape} "
                             f"and offsets {self.offsets.shape} do not agree")
        if T < 3 or np.any(np.diff(self.t) <= 0):
            raise ValueError("run log: need at least 3 samples with increasing times")


def planar_speed(t, pos, window_s=SPEED_WINDOW_S):
    """|v_xy| (T, ...) m/s by a central difference over ~window_s (one-sided at the ends)."""
    t = np.asarray(t, float)
    pos = np.asarray(pos, float)
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(window_s / dt / 2)))
    idx = np.arange(len(t))
    lo, hi = np.maximum(idx - k, 0), np.minimum(idx + k, len(t) - 1)
    shape = (-1,) + (1,) * (pos.ndim - 1)
    v = (pos[hi] - pos[lo]) / (t[hi] - t[lo]).reshape(shape)
    return np.linalg.norm(v[..., :2], axis=-1)


def lag_s(t, hand, drone_minus_offset, max_lag_s=MAX_LAG_S, min_lag_s=-1.0):
    """The delay (s) that maximizes the cross-correlation of the hand's and a drone's xy positions;
    positive when the drone lags. Normalized over the overlap at each candidate delay (Pearson, x and y
    pooled), so the shrinking overlap of a finite run does not bias the result toward zero."""
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    h = np.asarray(hand, float)[:, :2]
    d = np.asarray(drone_minus_offset, float)[:, :2]
    n = len(t)
    lo = max(int(round(min_lag_s / dt)), -(n // 2))
    hi = min(int(round(max_lag_s / dt)), n // 2)

    def corr(k):
        a, b = (h[:n - k], d[k:]) if k >= 0 else (h[-k:], d[:n + k])
        a = a - a.mean(axis=0)
        b = b - b.mean(axis=0)
        den = np.sqrt((a * a).sum() * (b * b).sum())
        return (a * b).sum() / den if den > 0 else -np.inf

    # Coarse then fine: the correlation of these smooth signals is unimodal near its peak.
    step = max(1, int(round(0.05 / dt)))
    coarse = max(range(lo, hi + 1, step), key=corr)
    best_k = max(range(max(lo, coarse - step), min(hi, coarse + step) + 1), key=corr)
    return float(best_k * dt)


def run_metrics(log: RunLog, max_lag_s: float = MAX_LAG_S) -> dict:
    """Table I/II metrics of one run: errors per axis (mean over drones and time; max per drone, averaged
    over drones), planar speeds (max per drone averaged, mean over drones and time), lag (averaged); also
    the 3-D error |drone − (hand + offset)| (mean, max per drone averaged, and the worst sample of any drone,
    ``peak_err_3d``), z as x and y, and the smallest drone–hand distance of the run.

    ``max_lag_s`` bounds the lag search: on a periodic path (a circle) keep it under half the period, or the
    correlation one period later ties with the true lag."""
    target = log.hand[:, None, :] + log.offsets[None]
    err = np.abs(log.drones - target)                      # (T, N, 3)
    err_3d = np.linalg.norm(log.drones - target, axis=-1)  # (T, N)
    sp = planar_speed(log.t, log.drones)                   # (T, N)
    hs = planar_speed(log.t, log.hand)
    lags = [lag_s(log.t, log.hand, log.drones[:, i] - log.offsets[i], max_lag_s=max_lag_s)
            for i in range(log.offsets.shape[0])]
    sep = np.linalg.norm(log.drones - log.hand[:, None, :], axis=-1)    # (T, N) drone–hand distance
    return {
        "mean_err_3d": float(err_3d.mean()),
        "max_err_3d": float(err_3d.max(axis=0).mean()), "peak_err_3d": float(err_3d.max()),
        "min_hand_sep_m": float(sep.min()),
        "mean_err_x": float(err[..., 0].mean()), "mean_err_y": float(err[..., 1].mean()),
        "mean_err_z": float(err[..., 2].mean()),
        "max_err_x": float(err[..., 0].max(axis=0).mean()), "max_err_y": float(err[..., 1].max(axis=0).mean()),
        "max_err_z": float(err[..., 2].max(axis=0).mean()),
        "max_speed": float(sp.max(axis=0).mean()), "mean_speed": float(sp.mean()),
        "lag_s": float(np.mean(lags)),
        "ground_truth": {"max_speed": float(hs.max()), "mean_speed": float(hs.mean())},
    }


METRIC_KEYS = ("mean_err_x", "mean_err_y", "max_err_x", "max_err_y", "max_speed", "mean_speed", "lag_s",
               "mean_err_3d", "min_hand_sep_m", "mean_err_z", "max_err_z", "max_err_3d", "peak_err_3d")


def average_runs(per_run: list) -> dict:
    """Mean of each metric over runs, plus the spread (std over runs) of each under '<key>_std'."""
    out = {}
    for k in METRIC_KEYS:
        vals = np.array([m[k] for m in per_run])
        out[k] = float(vals.mean())
        out[k + "_std"] = float(vals.std())
    out["runs"] = len(per_run)
    return out
