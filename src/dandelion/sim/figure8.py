"""A figure-8 as poly4d pieces, for tests, the swarm demo and the trajectory upload examples.

The curve: x = a·sin θ, y = b·sin 2θ (a lemniscate through the origin), yaw 0, with θ(t) = 2π·s(t/T)
and s the rest-to-rest smooth step, so it starts and ends at rest. Each piece is a least-squares
7th-order fit over its span (position error < 1 mm for the defaults). Peak speed ≈ 2.19·2π·a/T.
"""
import math

import numpy as np

from .planner import smooth_step


def figure8_point(t, a=0.5, b=0.25, duration_s=12.0):
    """(x, y) of the figure-8 at time t (s from its start), relative to its start point."""
    th = 2 * math.pi * float(smooth_step(t / duration_s))
    return a * math.sin(th), b * math.sin(2 * th)


def figure8_pieces(a=0.5, b=0.25, duration_s=12.0, n_pieces=12, z=0.0):
    """[(coeffs (8, 4), piece duration)] for trajectory.Piecewise / poly4d upload (x, y, z, yaw)."""
    d = duration_s / n_pieces
    pieces = []
    for k in range(n_pieces):
        t = np.linspace(0.0, d, 60)
        xy = np.array([figure8_point(k * d + ti, a, b, duration_s) for ti in t])
        c = np.zeros((8, 4))
        for axis in range(2):
            c[:, axis] = np.polynomial.polynomial.polyfit(t, xy[:, axis], 7)
        c[0, 2] = z
        pieces.append((c, d))
    return pieces
