"""The square-following experiment (docs/control.md "Square experiment"): leader, metrics from logged
arrays, runner and CLI."""
import json
import os

import numpy as np
import pytest

from dandelion.core.dynamics import DroneModelParams
from dandelion.experiment.__main__ import main
from dandelion.experiment.metrics import RunLog, lag_s, planar_speed, run_metrics
from dandelion.experiment.stacks import HeadlessStack, SquareConfig
from dandelion.experiment.trajectory import SquareTrajectory

# Tests integrate the drone model at the 10 ms loop period (the bench measured < 1 mm effect on every metric
# against the model's default 2 ms) to keep the suite quick on a shared machine.
ONE_LAP = SquareConfig(trajectory=SquareTrajectory(laps=1), drone=DroneModelParams(max_substep_s=0.01))


def test_leader_square_matches_the_papers_leader():
    tr = SquareTrajectory()
    t = np.arange(0, tr.duration_s, 0.001)
    pos, vel = tr.sample(t)
    speed = np.linalg.norm(vel, axis=1)
    assert np.isclose(speed.max(), 0.61)
    assert 0.16 < speed.mean() < 0.18                 # the paper's ground truth mean ≈ 0.18 with mocap noise
    assert np.isclose(tr.move_s, 2 * 0.61 / 1.2 + (0.4 - 0.61 ** 2 / 1.2) / 0.61)
    # Corners of the square, visited in order, back at the start after each lap.
    assert np.allclose(pos.min(axis=0)[:2], [0, 0], atol=1e-9) and np.allclose(pos.max(axis=0)[:2], [0.4, 0.4])
    assert np.allclose(pos[-1], tr.start_m, atol=1e-9)
    # Velocity is the derivative of position (consistent sampling).
    assert np.allclose(np.gradient(pos[:, 0], t)[5:-5], vel[5:-5, 0], atol=2e-3)
    # At rest during the corner pauses.
    seg = tr.move_s + tr.pause_s
    assert np.allclose(tr.sample([tr.lead_in_s + tr.move_s + 0.5 * tr.pause_s])[1], 0)
    assert np.allclose(tr.sample([tr.lead_in_s + seg + tr.move_s + 0.1])[0][0, :2], [0.4, 0.4])


def synthetic_log(delay_s=1.0, err=(0.05, -0.02)):
    tr = SquareTrajectory(laps=1)
    t = np.arange(0, tr.duration_s, 0.01)
    hand, _ = tr.sample(t)
    delayed, _ = tr.sample(t - delay_s)
    offsets = np.array([[0.1, 0.3, 0.3], [0.2, 0.0, 0.3]])
    drones = delayed[:, None, :] + offsets[None]
    return RunLog(t, hand, drones, offsets), t, hand, delayed


def test_lag_by_cross_correlation_recovers_a_known_delay():
    for d in (0.0, 0.4, 1.3):
        log, t, hand, delayed = synthetic_log(d)
        assert abs(lag_s(t, hand, delayed) - d) <= 0.02
        assert abs(run_metrics(log)["lag_s"] - d) <= 0.02


def test_lag_on_a_circle_needs_the_search_bounded_below_half_a_period():
    from dandelion.experiment.response import HandOnCircle
    hand_path = HandOnCircle(speed_m_s=0.25, radius_m=0.15, duration_s=12.0)
    t = np.arange(0.0, 12.0, 0.01)
    hand, _ = hand_path.sample(t)
    delayed, _ = hand_path.sample(t - 0.3)
    log = RunLog(t, hand, delayed[:, None, :], np.zeros((1, 3)))
    period_s = 2 * np.pi * 0.15 / 0.25
    assert abs(run_metrics(log, max_lag_s=period_s / 2)["lag_s"] - 0.3) <= 0.02


def test_metrics_of_a_constant_offset_error():
    log, t, hand, _ = synthetic_log(0.0)
    log.drones[:, 0, 0] += 0.05
    log.drones[:, 1, 1] -= 0.02
    log.drones[:, 1, 2] += 0.04
    m = run_metrics(log)
    assert np.isclose(m["mean_err_x"], 0.025) and np.isclose(m["mean_err_y"], 0.01)
    assert np.isclose(m["max_err_x"], 0.025) and np.isclose(m["max_err_y"], 0.01)
    assert np.isclose(m["mean_err_z"], 0.02) and np.isclose(m["max_err_z"], 0.02)
    e1 = np.hypot(0.02, 0.04)                     # drone 1's constant 3-D error; drone 0's is 0.05
    assert np.isclose(m["mean_err_3d"], (0.05 + e1) / 2) and np.isclose(m["max_err_3d"], (0.05 + e1) / 2)
    assert np.isclose(m["peak_err_3d"], max(0.05, e1))
    assert np.isclose(m["ground_truth"]["max_speed"], 0.61, atol=0.01)
    assert np.isclose(m["max_speed"], m["ground_truth"]["max_speed"], atol=1e-9)


def test_planar_speed_ignores_z():
    t = np.arange(0, 2, 0.01)
    pos = np.column_stack([0.3 * t, 0.4 * t, 5 * t])
    assert np.allclose(planar_speed(t, pos), 0.5)


def test_runlog_refuses_inconsistent_arrays():
    with pytest.raises(ValueError, match="do not agree"):
        RunLog(np.arange(10.0), np.zeros((10, 3)), np.zeros((9, 2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="increasing"):
        RunLog(np.zeros(10), np.zeros((10, 3)), np.zeros((10, 2, 3)), np.zeros((2, 3)))


def test_headless_run_is_deterministic_for_a_seed():
    a = HeadlessStack().fly("star", ONE_LAP, 3)
    b = HeadlessStack().fly("star", ONE_LAP, 3)
    c = HeadlessStack().fly("star", ONE_LAP, 4)
    assert np.array_equal(a.drones, b.drones) and not np.array_equal(a.drones, c.drones)


def test_star_ring_tree_ordering_as_in_the_paper():
    # A model property (deeper drones accumulate K_v/K of lag per link), not timing.
    err = {n: np.mean([run_metrics(HeadlessStack().fly(n, ONE_LAP, s))["mean_err_x"] for s in (0, 1)])
           for n in ("star", "ring", "tree")}
    assert err["star"] < err["ring"] < err["tree"], err
    lag = {n: run_metrics(HeadlessStack().fly(n, ONE_LAP, 0))["lag_s"] for n in ("star", "tree")}
    assert lag["tree"] > lag["star"] + 0.2, lag


def test_full_state_setpoints_reduce_the_error_and_latency_adds_lag():
    pos = run_metrics(HeadlessStack().fly("star", ONE_LAP, 0))
    full = run_metrics(HeadlessStack().fly("star", ONE_LAP.with_mode("full-state"), 0))
    assert full["mean_err_x"] < 0.8 * pos["mean_err_x"] and full["lag_s"] < pos["lag_s"] - 0.2
    from dataclasses import replace
    lab = run_metrics(HeadlessStack().fly("star", replace(ONE_LAP, mocap_latency_s=0.2, setpoint_latency_s=0.2), 0))
    assert lab["lag_s"] > pos["lag_s"] + 0.2


def test_cli_writes_results_json_md_and_figures(tmp_path, capsys):
    out = tmp_path / "sq"
    rc = main(["square", "--controllers", "star,rigid", "--runs", "2", "--laps", "1", "--out", str(out),
               "--setpoint", "position,full-state", "--pipeline", "lab", "--substep-s", "0.01"])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    for key in ("star", "rigid", "star@full-state", "rigid@full-state"):
        for k in ("mean_err_x", "mean_err_y", "max_err_x", "max_err_y", "max_speed", "mean_speed", "lag_s"):
            assert np.isfinite(res[key][k]), (key, k)
        assert res[key]["runs"] == 2
    assert set(res["ground_truth"]) == {"max_speed", "mean_speed"}
    p = res["parameters"]
    assert p["mocap_latency_s"] == 0.03 and p["setpoint_latency_s"] == 0.05 and p["impedance"]["K_v_Ns_m"] == 12.6
    md = (out / "results.md").read_text()
    assert "Table I" in md and "Table II" in md and "| Impedance, star | " in md and "[full-state]" in md
    for f in ("fig6_xy_position.png", "fig7_speed_position.png", "fig6_xy_full-state.png", "fig7_speed_full-state.png"):
        assert (out / f).stat().st_size > 10_000
    err = capsys.readouterr().err
    assert "[1/8] star position paper run 1/2" in err and "wrote" in err


@pytest.mark.parametrize("args,msg", [
    (["--controllers", "star,mesh"], "unknown topology 'mesh'"),
    (["--setpoint", "thrust"], "unknown setpoint mode"),
    (["--kv", "-1"], "--kv"),
    (["--mocap-latency-s", "-0.1"], "--mocap-latency-s"),
    (["--stack", "gazebo"], "unknown --stack"),
    (["--runs", "0"], "runs must be >= 1"),
    (["--rate-hz", "0"], "--rate-hz"),
    (["--follow", "paper,fast"], "unknown tracking mode 'fast'"),
    (["--predict-s", "-1"], "--predict-s"),
])
def test_cli_refuses_bad_options_clearly(tmp_path, capsys, args, msg):
    rc = main(["square", "--out", str(tmp_path / "x"), "--runs", "1", "--laps", "1"] + args)
    assert rc == 2 and msg in capsys.readouterr().err
    assert not (tmp_path / "x" / "results.json").exists()


def test_cli_graph_from_config_and_bad_config(tmp_path, capsys):
    cfg = tmp_path / "swarm.yaml"
    cfg.write_text("graphs:\n  chain: [[H, D1], [D1, D2], [D2, D3]]\nimpedance:\n  velocity_gain_ns_m: 10\n")
    rc = main(["square", "--controllers", "chain", "--runs", "1", "--laps", "1", "--out", str(tmp_path / "o"),
               "--config", str(cfg), "--no-plots", "--substep-s", "0.01"])
    assert rc == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["parameters"]["impedance"]["K_v_Ns_m"] == 10 and res["chain"]["lag_s"] > 1.0
    cfg.write_text("graphs:\n  broken: [[H, D1], [D2, D3]]\n")
    rc = main(["square", "--controllers", "broken", "--out", str(tmp_path / "p"), "--config", str(cfg)])
    assert rc == 2 and "not connected to the hand" in capsys.readouterr().err
    cfg.write_text("impedance:\n  stiffnes_n_m: 3\n")
    rc = main(["square", "--controllers", "star", "--out", str(tmp_path / "p"), "--config", str(cfg)])
    assert rc == 2 and "impedance.stiffnes_n_m" in capsys.readouterr().err
