"""Follow controllers (docs/control.md "Cascade rule"): the cascade rule, APF following, rigid formation."""
import numpy as np
import pytest

from dandelion.core.controllers import FollowController, make_follow_controller
from dandelion.core.formation import formation_offsets
from dandelion.core.params import ControlParams, FollowParams
from dandelion.core.setpoint import SetpointMode
from dandelion.core.topology import TopologyError

P = ControlParams.from_dict({})
O = formation_offsets(3)
LAG = P.impedance.velocity_gain_ns_m / P.impedance.stiffness_n_m


def run_ramp(name, params=P, v=0.3, seconds=10.0, n=3):
    o = formation_offsets(n)
    c = make_follow_controller(name, params, o)
    h = np.array([0.0, 0.0, 1.0])
    c.reset(0.0, h, h + o)
    for k in range(1, int(seconds / 0.01) + 1):
        t = k * 0.01
        h = np.array([v * t, 0, 1.0])
        sp = c.step(t, h, [v, 0, 0], h + o, np.zeros((n, 3)))
    return sp, h + o


@pytest.mark.parametrize("name,links", [("star", [1, 1, 1]), ("ring", [1, 2, 1]), ("tree", [2, 1, 2])])
def test_steady_lag_is_links_times_kv_over_k(name, links):
    sp, target = run_ramp(name)
    assert isinstance(make_follow_controller(name, P, O), FollowController)
    assert np.allclose(sp.position[:, 0] - target[:, 0], -0.3 * LAG * np.array(links), rtol=1e-3)
    assert np.allclose(sp.position[:, 1:], target[:, 1:], atol=1e-9)


def test_rigid_is_hand_plus_offset_and_apf_lags():
    sp, target = run_ramp("rigid")
    assert np.allclose(sp.position, target)
    sp, target = run_ramp("apf", seconds=20)
    # APF at k_att = 0.5 1/s: steady lag v / k_att = 0.6 m, within the leash (0.5 m) → the leash binds.
    assert np.all(sp.position[:, 0] < target[:, 0] - 0.3)


def test_start_is_smooth_and_settles_into_formation():
    c = make_follow_controller("ring", P, O)
    hand = np.array([0.0, 0.0, 1.0])
    start = hand + O + [0.2, -0.1, 0.0]
    c.reset(0.0, hand, start)
    first = c.step(0.01, hand, np.zeros(3), start, None)
    assert np.allclose(first.position, start, atol=1e-3)
    for k in range(2, 1000):
        sp = c.step(k * 0.01, hand, np.zeros(3), start, None)
    assert np.allclose(sp.position, hand + O, atol=1e-3)


def test_full_state_mode_carries_the_reference_velocity():
    params = P.with_(follow=FollowParams(setpoint_mode=SetpointMode.FULL_STATE))
    sp, _ = run_ramp("tree", params)
    assert sp.mode is SetpointMode.FULL_STATE
    assert np.allclose(sp.velocity[:, 0], 0.3, atol=1e-3)
    assert np.allclose(sp.acceleration, 0, atol=1e-3)


def test_graph_from_config_and_many_drones():
    params = ControlParams.from_dict({"graphs": {"chain": [["H", "D1"], ["D1", "D2"], ["D2", "D3"]]}})
    sp, target = run_ramp("chain", params)
    assert np.allclose(sp.position[:, 0] - target[:, 0], -0.3 * LAG * np.array([1, 2, 3]), rtol=1e-3)
    sp, target = run_ramp("star", n=50, seconds=6)
    assert sp.position.shape == (50, 3) and np.allclose(sp.position[:, 0] - target[:, 0], -0.3 * LAG, rtol=1e-2)


def test_same_depth_links_use_the_partners_previous_reference():
    params = ControlParams.from_dict({"graphs": {"tri": [["H", "D1"], ["H", "D2"], ["D1", "D2"]]}})
    sp, target = run_ramp("tri", params, n=2)
    # D1 averages the hand link (lag 1·LAG) and the lateral link from D2 (2·LAG and one step): ≈ 1.5 links.
    lag = -(sp.position[:, 0] - target[:, 0]) / 0.3 / LAG
    assert np.all(lag > 1.2) and np.all(lag < 2.2) and np.isclose(lag[0], lag[1])


def test_bad_hand_input_and_bad_stamps_do_not_poison_the_state():
    c = make_follow_controller("star", P, O)
    h = np.array([0.0, 0.0, 1.0])
    c.reset(0.0, h, h + O)
    good = c.step(0.01, h, [0.1, 0, 0], h + O, None)
    nan = c.step(0.02, [np.nan, 0, 1], [np.nan] * 3, h + O, None)
    assert np.all(np.isfinite(nan.position))
    same = c.step(0.02, h, [0, 0, 0], h + O, None)            # repeated stamp: previous output held
    back = c.step(0.015, h, [0, 0, 0], h + O, None)           # out of order: held
    assert np.allclose(same.position, back.position)
    for k in range(3, 600):
        sp = c.step(k * 0.01, h, [0, 0, 0], h + O, None)
    assert np.all(np.isfinite(sp.position)) and np.allclose(sp.position, h + O, atol=1e-3)
    assert np.all(np.isfinite(good.position))


@pytest.mark.parametrize("name", ["mesh", "Star", ""])
def test_unknown_controller_name(name):
    with pytest.raises(TopologyError, match="unknown topology"):
        make_follow_controller(name, P, O)


@pytest.mark.parametrize("name", ["star", "ring", "apf", "rigid"])
def test_missing_velocities_and_poses_are_tolerated(name):
    c = make_follow_controller(name, P, O)
    h = np.array([0.0, 0.0, 1.0])
    c.reset(0.0, h, None)                                   # no drone poses yet: start from the formation
    for k in range(1, 50):
        sp = c.step(k * 0.01, h, None, None if k % 2 else h + O, None)
    assert np.all(np.isfinite(sp.position)) and np.allclose(sp.position, h + O, atol=1e-6)
