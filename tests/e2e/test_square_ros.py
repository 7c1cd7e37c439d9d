"""The square experiment through the whole ROS stack (--stack ros: software Crazyflies, real cflib, the
crazyflie and swarm nodes, in real time) agrees with the headless one: mean errors within 2 cm per controller.
One lap per controller to keep it short (~1 min); bench/bench_swarm_square_ros.py runs 3 laps."""
import json
import os
import subprocess
import sys

import pytest

CONTROLLERS = "star,apf"


def run(stack, out):
    cmd = [sys.executable, "-m", "dandelion.experiment", "square", "--stack", stack, "--controllers", CONTROLLERS,
           "--runs", "1", "--laps", "1", "--setpoint", "position", "--out", str(out), "--no-plots"]
    env = dict(os.environ)
    env.pop("ROS_MASTER_URI", None)          # the ros stack starts its own master on a free port
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=400)
    assert p.returncode == 0, p.stdout[-4000:]
    return json.load(open(os.path.join(out, "results.json")))


@pytest.mark.timeout(450)
def test_ros_stack_agrees_with_headless(tmp_path):
    hl = run("headless", tmp_path / "headless")
    ros = run("ros", tmp_path / "ros")
    assert ros["parameters"]["stack"] == "ros"
    for c in CONTROLLERS.split(","):
        for k in ("mean_err_x", "mean_err_y"):
            assert abs(ros[c][k] - hl[c][k]) < 0.02, (c, k, ros[c][k], hl[c][k])
    # ... and the comparison can fail: the controllers differ by more than that from each other.
    assert abs(hl["apf"]["mean_err_x"] - hl["star"]["mean_err_x"]) > 0.02
