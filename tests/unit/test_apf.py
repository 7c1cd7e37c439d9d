"""Artificial potential field (docs/control.md "Potential field")."""
import numpy as np
import pytest

from dandelion.core.apf import ApfApproach, apf_velocity
from dandelion.core.params import ApfParams

P = ApfParams()


def test_attraction_only_far_from_obstacles_and_capped():
    v = apf_velocity([[0, 0, 1]], [[0.2, 0, 1]], [[5, 5, 5]], P, exclude_self=False)
    assert np.allclose(v, [[0.1, 0, 0]])
    v = apf_velocity([[0, 0, 1]], [[10, 0, 1]], np.zeros((0, 3)), P)
    assert np.isclose(np.linalg.norm(v), P.v_max_m_s)


def test_repulsion_formula_and_range():
    p = ApfParams(k_att_1_s=0.0, v_max_m_s=10.0)
    v = apf_velocity([[0.1, 0, 0]], [[0.1, 0, 0]], [[0, 0, 0]], p, exclude_self=False)
    expect = p.k_rep * (1 / 0.1 ** 2 - 1 / p.radius_m ** 2)
    assert np.allclose(v, [[expect, 0, 0]])
    assert np.allclose(apf_velocity([[0.31, 0, 0]], [[0.31, 0, 0]], [[0, 0, 0]], p, exclude_self=False), 0)


def test_approach_reaches_goals_without_collisions():
    starts = np.array([[-1.0, 0.5, 0.3], [-1.0, 0.0, 0.3], [-1.0, -0.5, 0.3]])
    hand = np.array([0.0, 0.0, 1.0])
    goals = hand + np.array([[0.1, 0.3, 0.3], [0.2, 0.0, 0.3], [0.1, -0.3, 0.3]])
    apf = ApfApproach(P)
    pos = starts.copy()
    min_sep = np.inf
    for k in range(2000):
        sp = apf.step(k * 0.01, pos, goals, hand, 0.01)
        pos = sp.position          # an ideal drone for this test: the setpoint is where it is
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(3) * 9
        min_sep = min(min_sep, d.min())
        if apf.arrived(pos, goals, 0.02).all():
            break
    assert apf.arrived(pos, goals, 0.02).all(), f"not arrived after {k} steps: {pos}"
    assert min_sep > 0.2
    assert np.all(np.linalg.norm(sp.velocity, axis=1) <= P.v_max_m_s + 1e-9)


def test_crossing_drones_keep_apart():
    # Two drones swapping places head-on: repulsion keeps them apart.
    apf = ApfApproach(ApfParams(k_rep=0.01))
    pos = np.array([[-0.5, 0.0, 1.0], [0.5, 0.01, 1.0]])
    goals = pos[::-1].copy()
    closest = np.inf
    for k in range(1500):
        pos = apf.step(k * 0.01, pos, goals, [9, 9, 9], 0.01).position
        closest = min(closest, np.linalg.norm(pos[0] - pos[1]))
    assert closest > 0.05


def test_leash_and_bad_inputs():
    apf = ApfApproach(P)
    sp = apf.step(0, [[0, 0, 1]], [[5, 0, 1]], [np.nan] * 3, 10.0)
    assert np.linalg.norm(sp.position[0] - [0, 0, 1]) <= P.leash_m + 1e-9
    sp = apf.step(0.01, [[0, 0, 1]], [[np.nan, 0, 1]], [0, 0, 0], 0.01)
    assert np.all(np.isfinite(sp.position))
    assert apf.arrived([[np.nan, 0, 0], [0, 0, 0]], [[0, 0, 0], [0, 0, 0.01]], 0.02).tolist() == [False, True]


def test_accepts_the_whole_control_params_as_the_swarm_node_passes_them():
    from dandelion.core.params import ControlParams
    from dandelion.core.safety import SafetyFilter
    from dandelion.core.setpoint import Setpoints
    cp = ControlParams.from_dict({"apf": {"v_max_m_s": 0.2}})
    apf = ApfApproach(cp)
    sp = apf.step(0.0, [[0, 0, 1]], [[5, 0, 1]], [9, 9, 9], 0.01)
    assert np.isclose(np.linalg.norm(sp.velocity[0]), 0.2)
    out, _ = SafetyFilter(cp).apply(sp, [[0, 0, 1]], [9, 9, 9], 0.01)
    assert isinstance(out, Setpoints)
