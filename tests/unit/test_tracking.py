"""follow.tracking: the feed-forward of the links' response to the hand, prediction, pushes on the links,
and the experiment's ordering (feedforward better than paper, the same compliance). Seeded, no wall clock."""
from dataclasses import replace

import numpy as np
import pytest

from dandelion.config import ConfigError
from dandelion.core.controllers import make_follow_controller
from dandelion.core.formation import formation_offsets
from dandelion.core.params import ControlParams
from dandelion.experiment.metrics import run_metrics
from dandelion.experiment.response import disturbance_response, jitter_at_rest
from dandelion.experiment.stacks import HeadlessStack, SquareConfig
from dandelion.experiment.trajectory import SquareTrajectory

DT = 0.01


def params(tracking="paper", mode="full_state", predict_s=0.0):
    return ControlParams.from_dict({"follow": {"tracking": tracking, "setpoint_mode": mode,
                                               "predict_s": predict_s}}, "test")


def run_line(name, p, v=(0.3, 0.0, 0.0), steps=600, push=None):
    """The hand on a straight line at constant velocity v (exact velocity given); returns the setpoints."""
    offsets = formation_offsets(3, p.formation)
    ctrl = make_follow_controller(name, p, offsets)
    hand0 = np.array([0.0, 0.0, 1.0])
    ctrl.reset(0.0, hand0, hand0 + offsets)
    v = np.asarray(v, float)
    out = []
    for k in range(1, steps + 1):
        t = k * DT
        if push is not None and k == steps // 2:
            push(ctrl)
        sp = ctrl.step(t, hand0 + v * t, v, None, None)
        out.append((t, hand0 + v * t, sp))
    return ctrl, offsets, out


@pytest.mark.parametrize("name", ["star", "ring", "tree"])
def test_feedforward_puts_the_reference_on_the_hand_in_steady_motion(name):
    p_paper, p_ff = params("paper"), params("feedforward")
    _, offsets, paper = run_line(name, p_paper)
    _, _, ff = run_line(name, p_ff)
    t, hand, sp = ff[-1]
    # The hand's motion no longer moves the links: reference = hand + offset, velocity = the hand's.
    assert np.allclose(sp.position, hand + offsets, atol=1e-9)
    assert np.allclose(sp.velocity, [0.3, 0.0, 0.0], atol=1e-9)
    # The paper's links lag K_v/K = 0.60 s per link in x (0.18 m at 0.3 m/s for the star).
    _, hand_p, sp_p = paper[-1]
    lag_x = (hand_p + offsets - sp_p.position)[:, 0]
    assert np.all(lag_x > 0.17)


def test_steady_tracking_takes_back_only_the_steady_lag():
    p = params("steady")
    _, offsets, out = run_line("star", p)
    _, hand, sp = out[-1]
    assert np.allclose(sp.position, hand + offsets, atol=1e-6)   # steady motion: the steady lag is all of it


@pytest.mark.parametrize("name", ["star", "ring", "tree"])
def test_a_push_moves_the_drones_as_the_papers_links_do(name):
    # Same force, same links: the response (pushed minus unpushed) is the paper's, whatever the tracking.
    f = np.zeros((3, 3))
    f[1, 0] = 2.0
    resp = {}
    for tracking in ("paper", "feedforward"):
        p = params(tracking)
        _, _, base = run_line(name, p)
        _, _, pushed = run_line(name, p, push=lambda c: c.push(f))
        resp[tracking] = np.array([b[2].position - q[2].position for b, q in zip(pushed, base)])
    assert np.allclose(resp["paper"], resp["feedforward"], atol=1e-9)
    # The pushed drone settles at F/K (20.88 N/m) ahead along the push.
    assert resp["paper"][-1, 1, 0] == pytest.approx(2.0 / 20.88, rel=1e-3)
    if name == "tree":     # D2 is the tree's root: D1 and D3 hang from it and yield with it
        assert resp["paper"][-1, 0, 0] > 0.05 and resp["paper"][-1, 2, 0] > 0.05
    if name == "star":
        assert np.allclose(resp["paper"][:, [0, 2]], 0.0)


def test_displace_springs_back_and_refuses_bad_input():
    ctrl, offsets, out = run_line("star", params("feedforward"), v=(0.0, 0.0, 0.0), steps=400,
                                  push=lambda c: c.displace(0, [0.1, 0.0, 0.0]))
    x = np.array([o[2].position[0, 0] - o[1][0] - offsets[0, 0] for o in out])
    assert x[200] > 0.09 and abs(x[-1]) < 0.002 and x.min() > -0.001   # critically damped: no overshoot
    with pytest.raises(ValueError, match="displace"):
        ctrl.displace(5, [0.1, 0, 0])
    with pytest.raises(ValueError, match="displace"):
        ctrl.displace(0, [np.nan, 0, 0])
    ctrl.push(np.full((3, 3), np.nan))     # non-finite forces count as none
    sp = ctrl.step(10.0, [0, 0, 1.0], [0, 0, 0], None, None)
    assert np.all(np.isfinite(sp.position))


def test_prediction_leads_the_hand_by_predict_s_and_not_in_paper_mode():
    _, offsets, out = run_line("rigid", params("feedforward", predict_s=0.05))
    _, hand, sp = out[-1]
    assert np.allclose(sp.position - offsets - hand, [0.3 * 0.05, 0, 0], atol=1e-9)
    _, _, out = run_line("rigid", params("paper", predict_s=0.05))
    _, hand, sp = out[-1]
    assert np.allclose(sp.position - offsets, hand, atol=1e-12)


def test_tracking_key_is_validated():
    with pytest.raises(ConfigError, match="follow.tracking.*unknown tracking mode 'fast'"):
        ControlParams.from_dict({"follow": {"tracking": "fast"}}, "swarm.yaml")
    with pytest.raises(ConfigError, match="follow.predict_s"):
        ControlParams.from_dict({"follow": {"predict_s": -0.1}}, "swarm.yaml")
    assert ControlParams.from_dict({"follow": {"tracking": "feed-forward"}}, "x").follow.tracking == "feedforward"


ONE_LAP = SquareConfig(trajectory=SquareTrajectory(laps=1)).with_mode("full_state")


@pytest.mark.parametrize("name", ["star", "ring", "tree"])
def test_feedforward_beats_paper_on_error_with_the_same_compliance(name):
    """The ordering the tracking modes must keep, seeded: feedforward has a lower mean error than paper
    (on the square), and its response to a step force equals paper's within 10 % (peak and settling)."""
    paper, ff = ONE_LAP.with_tracking("paper"), ONE_LAP.with_tracking("feedforward")
    e_paper = np.mean([run_metrics(HeadlessStack().fly(name, paper, s))["mean_err_x"] for s in (0, 1)])
    e_ff = np.mean([run_metrics(HeadlessStack().fly(name, ff, s))["mean_err_x"] for s in (0, 1)])
    assert e_ff < 0.5 * e_paper, (e_ff, e_paper)
    r_p = disturbance_response(name, paper, 0, duration_s=8.0)
    r_f = disturbance_response(name, ff, 0, duration_s=8.0)
    for k in ("peak_drone_m", "settle_drone_s", "peak_setpoint_m", "settle_setpoint_s", "peak_others_m"):
        assert r_f[k] == pytest.approx(r_p[k], rel=0.10, abs=1e-6), (k, r_f[k], r_p[k])
    assert r_p["peak_setpoint_m"] == pytest.approx(2.0 / 20.88, rel=0.05)


def test_feedforward_adds_no_jitter_at_rest():
    cfg = replace(ONE_LAP)
    j_p = jitter_at_rest("star", cfg.with_tracking("paper"), 0, duration_s=6.0)
    j_f = jitter_at_rest("star", cfg.with_tracking("feedforward"), 0, duration_s=6.0)
    assert j_f["jitter_setpoint_m"] <= 1.05 * j_p["jitter_setpoint_m"], (j_f, j_p)
    assert j_f["jitter_drone_m"] <= 1.05 * j_p["jitter_drone_m"], (j_f, j_p)
    assert j_p["jitter_setpoint_m"] > 0.0005          # the 1 mm mocap noise is there to be measured
