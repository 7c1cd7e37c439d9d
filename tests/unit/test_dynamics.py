import numpy as np
import pytest

from dandelion.core.dynamics import DroneDynamics, DroneModelParams
from dandelion.core.setpoint import Setpoints, SetpointMode

QUIET = DroneModelParams(jitter_m=0.0)


def test_converges_to_a_position_setpoint():
    d = DroneDynamics([[0, 0, 0.5], [1, 1, 0.5]], QUIET)
    d.motors_on[:] = True
    target = np.array([[0.3, -0.2, 1.0], [1.0, 1.5, 0.8]])
    for _ in range(500):
        d.step(0.01, target)
    assert np.allclose(d.position, target, atol=1e-3)
    assert np.allclose(d.velocity, 0, atol=1e-3)


def test_limits_speed_and_floor():
    d = DroneDynamics([[0, 0, 1.0]], QUIET)
    d.motors_on[:] = True
    top = 0.0
    for _ in range(300):
        d.step(0.01, [[10, 0, 1.0]])
        top = max(top, np.linalg.norm(d.velocity))
    assert top <= QUIET.v_max + 1e-9
    d.motors_on[:] = False
    for _ in range(200):
        d.step(0.01)
    assert d.position[0, 2] == pytest.approx(QUIET.floor_z)
    assert np.allclose(d.velocity, 0)


def test_hover_jitter_is_about_one_centimetre_and_seeded():
    runs = []
    for _ in range(2):
        d = DroneDynamics([[0, 0, 1.0]] * 4, DroneModelParams(), seed=7)
        d.motors_on[:] = True
        xs = []
        for _ in range(3000):
            d.step(0.01, [[0, 0, 1.0]] * 4)
            xs.append(d.position[:, 0].copy())
        runs.append(np.array(xs))
    assert np.array_equal(runs[0], runs[1])
    std = runs[0][500:].std()
    assert 0.004 < std < 0.02


def test_full_state_feed_forward_removes_lag():
    """Following a ramp, position-only lags by about 2ζ/ω_n; full state does not
    (docs/control.md "Square experiment")."""
    lags = {}
    for mode in SetpointMode:
        d = DroneDynamics([[0, 0, 1.0]], QUIET)
        d.motors_on[:] = True
        v = 0.3
        for k in range(600):
            t = k * 0.01
            sp = Setpoints([[v * t, 0, 1.0]], [[v, 0, 0]], mode=mode)
            d.step(0.01, *sp.effective())
        lags[mode] = (v * 5.99 - d.position[0, 0]) / v
    assert lags[SetpointMode.POSITION] == pytest.approx(2 * 0.9 / 3.5, rel=0.1)
    assert abs(lags[SetpointMode.FULL_STATE]) < 0.02


def test_rejects_bad_parameters_and_steps():
    with pytest.raises(ValueError, match="omega_xy"):
        DroneModelParams(omega_xy=-1).validate()
    d = DroneDynamics([[0, 0, 0]])
    with pytest.raises(ValueError):
        d.step(float("nan"))
    with pytest.raises(ValueError, match="unknown setpoint mode"):
        SetpointMode.parse("velocity")
