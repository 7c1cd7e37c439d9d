"""The impedance link (docs/control.md "Impedance link": paper eqs. 1–7 with their errors corrected).

Per axis, M Δẍ + D Δẋ + K Δx = F with Δx = x_c − x_d (the drone's reference minus its desired position), state
s = [Δx, Δẋ], ṡ = A s + B F, A = [[0, 1], [−K/M, −D/M]], B = [0, 1/M]. Discretized exactly by zero-order hold:
zoh_discretize through one matrix exponential of the augmented matrix [[A, B], [0, 0]]·T (equal to
scipy.signal.cont2discrete(..., 'zoh')), the reference; zoh_closed_form gives the same matrices from a closed
form, and is what the links step with (the loop's period changes every tick). The paper's closed forms
(eqs. 5–6) are not used: as printed they are unstable. The hand enters only through F = force_sign · K_v · v
(not through the state's velocity slot as in the paper's eq. 4).
"""
import math

import numpy as np
from scipy.linalg import expm

from dandelion.core.params import ImpedanceParams


def continuous_matrices(mass_kg: float, damping_ns_m: float, stiffness_n_m: float):
    """(A (2,2), B (2,)) of one axis of the link."""
    a = np.array([[0.0, 1.0], [-stiffness_n_m / mass_kg, -damping_ns_m / mass_kg]])
    b = np.array([0.0, 1.0 / mass_kg])
    return a, b


def zoh_discretize(mass_kg: float, damping_ns_m: float, stiffness_n_m: float, period_s: float):
    """Exact ZOH discretization for sample period period_s: (A_d (2,2), B_d (2,)).

    expm([[A, B], [0, 0]] T) = [[A_d, B_d], [0, 1]]."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise ValueError(f"impedance: period_s must be a finite number > 0, got {period_s!r}")
    a, b = continuous_matrices(mass_kg, damping_ns_m, stiffness_n_m)
    aug = np.zeros((3, 3))
    aug[:2, :2] = a
    aug[:2, 2] = b
    e = expm(aug * period_s)
    return e[:2, :2].copy(), e[:2, 2].copy()


def zoh_closed_form(mass_kg: float, damping_ns_m: float, stiffness_n_m: float, period_s: float):
    """The same (A_d, B_d) as zoh_discretize, in closed form: about a hundred times cheaper than a matrix
    exponential, so a loop whose period changes every tick can afford it every tick.

    For a 2×2 A with s = tr(A)/2 and q² = s² − det(A) (Cayley–Hamilton): e^{AT} = e^{sT}(c I + S (A − sI)),
    c = cosh(qT), S = sinh(qT)/q (cos and sin of √(−q²)T when q² < 0; their series when q²T² is tiny, the
    critically damped case). B_d = A⁻¹(A_d − I)B, A being invertible for K > 0."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise ValueError(f"impedance: period_s must be a finite number > 0, got {period_s!r}")
    m, d, k, t = mass_kg, damping_ns_m, stiffness_n_m, period_s
    s = -d / (2.0 * m)
    q2 = s * s - k / m
    x = q2 * t * t
    if abs(x) < 1e-6:
        c = 1.0 + x / 2.0 + x * x / 24.0
        sh = t * (1.0 + x / 6.0 + x * x / 120.0)
    elif q2 > 0:
        q = math.sqrt(q2)
        c, sh = math.cosh(q * t), math.sinh(q * t) / q
    else:
        w = math.sqrt(-q2)
        c, sh = math.cos(w * t), math.sin(w * t) / w
    e = math.exp(s * t)
    # A − sI = [[−s, 1], [−k/m, −d/m − s]]
    ad = np.array([[e * (c - sh * s), e * sh],
                   [-e * sh * k / m, e * (c + sh * (-d / m - s))]])
    # A⁻¹ = [[−d/k, −m/k], [1, 0]]; (A_d − I)B = (A_d − I)[:, 1] / m
    u0, u1 = ad[0, 1] / m, (ad[1, 1] - 1.0) / m
    bd = np.array([-d / k * u0 - m / k * u1, u0])
    return ad, bd


def critically_damped_closed_form(mass_kg: float, stiffness_n_m: float, period_s: float):
    """The corrected closed form for D = 2√(MK) (λ = −ω_n; (A − λI)² = 0). A test oracle only."""
    wn = math.sqrt(stiffness_n_m / mass_kg)
    lam = -wn
    t = period_s
    e = math.exp(lam * t)
    ad = e * np.array([[1 - lam * t, t], [-wn ** 2 * t, 1 + lam * t]])
    bd = np.array([1 - e * (1 - lam * t), wn ** 2 * t * e]) / stiffness_n_m
    return ad, bd


MATRIX_CACHE_SIZE = 256       # periods whose ZOH matrices a link set keeps (a loop's jitter visits a few dozen)


class ImpedanceLinks:
    """L independent links, each with a 3-axis state, stepped together (vectorized over links and axes).

    State: dx (L, 3) m and dv (L, 3) m/s. ``step(force, period_s)`` advances one period with the force held
    (ZOH) and returns the new (dx, dv, da); da is the link's acceleration (m/s²) at the new state under the
    same force. The measured loop period jitters from tick to tick: the ZOH matrices of every period met are
    kept, and a period within params.period_tolerance (relative) of one already met reuses its matrices; a
    period unlike any before is computed (zoh_closed_form; ``recomputations`` counts them)."""

    def __init__(self, n_links: int, params: ImpedanceParams = ImpedanceParams()):
        self.params = params
        self.dx = np.zeros((n_links, 3))
        self.dv = np.zeros((n_links, 3))
        self._cache = {}              # log-period bin -> [(period_s, A_d, B_d)]
        self._log_step = math.log1p(params.period_tolerance)
        self.recomputations = 0

    @property
    def n(self) -> int:
        return self.dx.shape[0]

    def matrices(self, period_s: float):
        """The ZOH matrices for period_s: those of a period met before within the tolerance, else computed
        (exactly for period_s) and kept. The same period always returns the same array objects."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"impedance: period_s must be a finite number > 0, got {period_s!r}")
        tol = self.params.period_tolerance
        k = math.floor(math.log(period_s) / self._log_step)
        for b in (k, k - 1, k + 1):       # a period within tol of period_s lies in its bin or a neighbour
            for t, ad, bd in self._cache.get(b, ()):
                if abs(period_s - t) <= tol * t:
                    return ad, bd
        if sum(len(v) for v in self._cache.values()) >= MATRIX_CACHE_SIZE:
            self._cache.clear()
        p = self.params
        ad, bd = zoh_closed_form(p.mass_kg, p.damping_ns_m, p.stiffness_n_m, period_s)
        self._cache.setdefault(k, []).append((period_s, ad, bd))
        self.recomputations += 1
        return ad, bd

    def force(self, parent_velocity):
        """F = force_sign · K_v · v_parent (N per axis)(default sign −1: the drone lags)."""
        return self.params.force_sign * self.params.velocity_gain_ns_m * np.asarray(parent_velocity, float)

    def reset(self, dx=None, dv=None):
        self.dx = np.zeros_like(self.dx) if dx is None else np.array(dx, float).reshape(self.dx.shape)
        self.dv = np.zeros_like(self.dv) if dv is None else np.array(dv, float).reshape(self.dv.shape)

    def step(self, force, period_s: float, index=None):
        """Advance links (all, or those selected by ``index``) by one period under force (·, 3) N."""
        ad, bd = self.matrices(period_s)
        sel = slice(None) if index is None else index
        f = np.asarray(force, float)
        x, v = self.dx[sel], self.dv[sel]
        nx = ad[0, 0] * x + ad[0, 1] * v + bd[0] * f
        nv = ad[1, 0] * x + ad[1, 1] * v + bd[1] * f
        self.dx[sel] = nx
        self.dv[sel] = nv
        p = self.params
        na = (f - p.damping_ns_m * nv - p.stiffness_n_m * nx) / p.mass_kg
        return nx, nv, na
