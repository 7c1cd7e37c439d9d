"""FrameStats: what the mocap node reports about its frames (rate, latency) over a sliding window.

Latency here is the host-side part: from the moment waitForNextFrame() returned in the worker to the moment
the node finished publishing the frame (worker hand-off, validation, serialisation, socket writes). The
system's own latency (exposure to frame delivery) is not exposed by the motioncapture 1.1 Python binding.
"""
from collections import deque

import numpy as np


class FrameStats:
    def __init__(self, window_s: float = 1.0):
        self.window_s = float(window_s)
        self._recent = deque()      # (arrival t_s, latency_s)
        self.frames = 0             # frames published since start
        self.skipped = 0            # frames left out by the rate cap
        self.rejected = {}          # body name -> how many times it was dropped

    def add(self, t_s: float, latency_s: float) -> None:
        self.frames += 1
        self._recent.append((t_s, latency_s))
        while self._recent and self._recent[0][0] < t_s - self.window_s:
            self._recent.popleft()

    def reject(self, name: str) -> None:
        self.rejected[name] = self.rejected.get(name, 0) + 1

    def snapshot(self, now_s: float) -> dict:
        """Figures over the frames of the last window_s before now_s (zeros when there were none)."""
        lat = np.array([l for t, l in self._recent if t >= now_s - self.window_s])
        # rejected as [name, count] pairs: a rejected name may be one a parameter key cannot be ("a/b", "")
        out = {"frames": self.frames, "skipped_by_rate": self.skipped,
               "rejected": [[n, c] for n, c in sorted(self.rejected.items())],
               "frame_rate_hz": round(len(lat) / self.window_s, 2)}
        if len(lat):
            ms = lat * 1e3
            out.update(latency_p50_ms=round(float(np.percentile(ms, 50)), 3),
                       latency_p99_ms=round(float(np.percentile(ms, 99)), 3),
                       latency_max_ms=round(float(ms.max()), 3))
        else:
            out.update(latency_p50_ms=0.0, latency_p99_ms=0.0, latency_max_ms=0.0)
        return out
