"""Velocity from mocap poses (docs/control.md "Square experiment": the hand velocity over a ~0.1 s window).

A least-squares slope over the samples of the last window_s seconds. Robust to what mocap streams do: a
repeated stamp replaces the previous sample, an out-of-order (older) stamp is ignored, a non-finite position
is ignored. Until the samples span half a window the estimate is zero (a slope over two noisy samples
taken 10 ms apart is mostly noise: 1 mm of mocap noise would read as 0.14 m/s)."""
import math

import numpy as np


def _all_finite(p) -> bool:
    """np.all(np.isfinite(p)); plain floats for a few values, where a ufunc call costs more."""
    return all(map(math.isfinite, p.ravel().tolist())) if p.size <= 64 else bool(np.isfinite(p).all())


class VelocityEstimator:
    """Shapes: update(t_s, pos) with pos of any shape (..., 3); the estimate has the same shape."""

    def __init__(self, window_s: float = 0.1, max_samples: int = 256):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"velocity estimator: window_s must be > 0, got {window_s!r}")
        self.window_s = float(window_s)
        self.cap = int(max_samples)
        self.rejected = 0
        self.reset()

    def reset(self):
        self._tl = None         # (2·cap,) times (Python floats), each sample written twice so a window is one slice
        self._p = None          # (2·cap, k) flattened positions
        self._head = -1         # index (mod cap) of the newest sample
        self._count = 0
        self._start = 0         # absolute index of the oldest sample inside the window
        self._vel = None
        self._shape = None

    @property
    def velocity(self):
        return self._vel

    def update(self, t_s: float, pos) -> np.ndarray:
        """Add a pose (shape (..., 3), m) stamped t_s (s); return the velocity (same shape, m/s)."""
        p = np.asarray(pos, dtype=float)          # copied into the ring below, never kept
        if self._vel is None:
            self._vel = np.zeros_like(p)
            self._shape = p.shape
            self._tl = [0.0] * (2 * self.cap)
            self._p = np.empty((2 * self.cap, p.size))
        if not math.isfinite(t_s) or p.shape != self._shape or not _all_finite(p):
            self.rejected += 1
            return self._vel.copy()
        t_s = float(t_s)
        cap, tl = self.cap, self._tl
        last_t = tl[self._head % cap] if self._count else None
        if last_t is not None and t_s < last_t:
            self.rejected += 1
            return self._vel.copy()
        if last_t is not None and t_s == last_t:
            h = self._head % cap               # a repeated stamp replaces the newest sample
        else:
            self._head += 1
            self._count += 1
            h = self._head % cap
        flat = p.reshape(-1)
        tl[h] = tl[h + cap] = t_s
        self._p[h] = flat
        self._p[h + cap] = flat
        newest = self._head
        self._start = max(self._start, newest - cap + 1)
        while self._start < newest and tl[self._start % cap] < t_s - self.window_s - 1e-9:
            self._start += 1
        n = newest - self._start + 1
        first = self._start % cap
        if n < 2 or t_s - tl[first] < 0.5 * self.window_s - 1e-9:
            self._vel = np.zeros_like(p)
            return self._vel.copy()
        # Least-squares slope: Σ t̃ (p − p̄) / Σ t̃² = Σ t̃ p / Σ t̃² since Σ t̃ = 0 (t̃ = t − mean t). The
        # n ≈ 11 weights on plain floats; one dot product over the (n, k) window of positions.
        ts = tl[first:first + n]
        mean = sum(ts) / n
        tc = [t - mean for t in ts]
        ss = sum([t * t for t in tc])
        self._vel = np.dot([t / ss for t in tc], self._p[first:first + n]).reshape(self._shape)
        return self._vel.copy()
