"""The impedance link (docs/control.md "Impedance link"): exact ZOH vs scipy, vs the corrected closed
form, vs physics."""
import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from dandelion.core.impedance import (ImpedanceLinks, continuous_matrices, critically_damped_closed_form,
                                      zoh_closed_form, zoh_discretize)
from dandelion.core.params import ImpedanceParams

M, D, K = 1.9, 12.6, 20.88


def test_spec_values_at_10_ms():
    ad, bd = zoh_discretize(M, D, K, 0.01)
    assert np.allclose(ad, [[0.999463, 0.009674], [-0.106311, 0.935310]], atol=2e-6)
    assert np.allclose(bd, [2.574e-5, 5.0915e-3], rtol=1e-3)


@pytest.mark.parametrize("period_s", [0.001, 0.01, 0.02, 0.05, 0.2])
def test_matches_scipy_cont2discrete(period_s):
    a, b = continuous_matrices(M, D, K)
    ad_ref, bd_ref, *_ = cont2discrete((a, b[:, None], np.eye(2), np.zeros((2, 1))), period_s, method="zoh")
    ad, bd = zoh_discretize(M, D, K, period_s)
    assert np.allclose(ad, ad_ref, atol=1e-12)
    assert np.allclose(bd, bd_ref[:, 0], atol=1e-12)


@pytest.mark.parametrize("period_s", [0.005, 0.01, 0.05])
def test_matches_the_corrected_critically_damped_closed_form(period_s):
    d_crit = 2 * math.sqrt(M * K)            # exactly critical: the closed form is exact
    ad, bd = zoh_discretize(M, d_crit, K, period_s)
    ad_cf, bd_cf = critically_damped_closed_form(M, K, period_s)
    assert np.allclose(ad, ad_cf, atol=1e-12) and np.allclose(bd, bd_cf, atol=1e-14)
    # With the paper's D (ζ = 1.00023) the closed form is a close approximation, not equal.
    ad_p, _ = zoh_discretize(M, D, K, period_s)
    assert np.max(np.abs(ad_p - ad_cf)) < 1e-3


def test_the_paper_eq5_as_printed_is_unstable_and_ours_is_not():
    # docs/control.md "Impedance link": eq. 5 with a = −D/M, b = −K/M and its signs gives spectral
    # radius ≈ 1.08 at 10 ms.
    ad, _ = zoh_discretize(M, D, K, 0.01)
    assert max(abs(np.linalg.eigvals(ad))) < 1.0


@pytest.mark.parametrize("period_s", [0.001, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.5])
def test_stable_for_every_period_up_to_50_ms_and_beyond(period_s):
    links = ImpedanceLinks(1, ImpedanceParams())
    for _ in range(int(20 / period_s)):
        links.step(np.ones((1, 3)), period_s)
    # A constant 1 N force settles at Δx = F/K, no growth.
    assert np.allclose(links.dx, 1 / K, rtol=1e-3)
    ad, _ = links.matrices(period_s)
    assert max(abs(np.linalg.eigvals(ad))) < 1.0


def test_steady_lag_is_kv_over_k_under_constant_hand_velocity():
    p = ImpedanceParams()
    links = ImpedanceLinks(1, p)
    v_hand = np.array([[0.3, -0.2, 0.1]])
    for _ in range(1000):
        dx, dv, _ = links.step(links.force(v_hand), 0.01)
    # Δx = −(K_v/K) v: the reference trails the hand by K_v/K = 0.603 s.
    assert np.allclose(dx, -(p.velocity_gain_ns_m / p.stiffness_n_m) * v_hand, rtol=1e-4)
    assert np.allclose(dv, 0, atol=1e-6)


def test_force_sign_is_configurable():
    lead = ImpedanceLinks(1, ImpedanceParams(force_sign=1.0))
    for _ in range(1000):
        dx, _, _ = lead.step(lead.force([[0.3, 0, 0]]), 0.01)
    assert dx[0, 0] > 0.17   # the drone now leads the hand


def test_no_overshoot_when_critically_damped():
    links = ImpedanceLinks(1, ImpedanceParams())
    xs = []
    for _ in range(1000):
        dx, _, _ = links.step(np.full((1, 3), 2.0), 0.01)
        xs.append(dx[0, 0])
    xs = np.array(xs)
    assert xs.max() <= 2.0 / K * (1 + 1e-6)
    assert np.all(np.diff(xs) >= -1e-12)     # monotone approach


def test_recomputes_when_the_period_drifts_but_not_for_jitter():
    links = ImpedanceLinks(2, ImpedanceParams(period_tolerance=0.02))
    links.step(np.zeros((2, 3)), 0.01)
    links.step(np.zeros((2, 3)), 0.0101)      # 1 % jitter: cached
    assert links.recomputations == 1
    links.step(np.zeros((2, 3)), 0.012)       # 20 % drift: recomputed
    assert links.recomputations == 2
    ad, _ = links.matrices(0.012)
    assert np.allclose(ad, zoh_discretize(M, D, K, 0.012)[0])


@pytest.mark.parametrize("m,d,k", [(M, D, K), (1.0, 0.1, 10.0), (1.0, 20.0, 1.0), (2.0, 0.0, 5.0),
                                   (M, D * (1 + 1e-7), K), (M, D * (1 - 1e-7), K)])
@pytest.mark.parametrize("period_s", [1e-5, 1e-3, 0.0099, 0.01, 0.05, 0.5, 2.0])
def test_the_closed_form_is_the_matrix_exponential(m, d, k, period_s):
    """Under-, over- and critically damped (the defaults), and either side of critical by a hair."""
    ad, bd = zoh_closed_form(m, d, k, period_s)
    ad_ref, bd_ref = zoh_discretize(m, d, k, period_s)
    assert np.allclose(ad, ad_ref, rtol=1e-10, atol=1e-13)
    assert np.allclose(bd, bd_ref, rtol=1e-10, atol=1e-15)


def test_a_jittering_loop_computes_each_period_once():
    """A real-time loop's period jitters around its nominal value every tick: the matrices of the periods met
    are kept, so after the first few ticks none costs a matrix exponential, and each period's matrices are
    those of a period within the tolerance."""
    tol = 0.02
    links = ImpedanceLinks(1, ImpedanceParams(period_tolerance=tol))
    rng = np.random.default_rng(3)
    periods = 0.01 * (1 + rng.uniform(-0.15, 0.15, 2000))       # +-15 % jitter, far beyond the tolerance
    for t in periods:
        links.step(np.zeros((1, 3)), float(t))
    assert links.recomputations <= 2 * 0.3 / tol               # the span 0.3 covered by bins of width tol
    before = links.recomputations
    for t in periods[:200]:
        ad, bd = links.matrices(float(t))
        exact = zoh_discretize(M, D, K, float(t))[0]
        # no further from the exact matrices than those of a period tol away
        bound = max(np.abs(zoh_discretize(M, D, K, float(t) * (1 + tol))[0] - exact).max(),
                    np.abs(zoh_discretize(M, D, K, float(t) / (1 + tol))[0] - exact).max())
        assert np.abs(ad - exact).max() <= bound * 1.001, t
    assert links.recomputations == before
    assert links.matrices(0.0123)[0] is links.matrices(0.0123)[0]


def test_links_are_independent():
    links = ImpedanceLinks(3, ImpedanceParams())
    f = np.zeros((3, 3))
    f[1, 0] = 1.0
    for _ in range(100):
        links.step(f, 0.01)
    assert links.dx[1, 0] > 0 and np.all(links.dx[[0, 2]] == 0) and np.all(links.dx[1, 1:] == 0)


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf")])
def test_bad_period_is_refused(bad):
    with pytest.raises(ValueError, match="period_s"):
        zoh_discretize(M, D, K, bad)
