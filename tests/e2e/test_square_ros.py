"""The square experiment through the whole ROS stack (--stack ros: software Crazyflies, real cflib, the
crazyflie and swarm nodes, in real time) agrees with the headless one: mean errors within 2 cm. One lap of the
default controller (star) through ROS to keep it short (~35 s); bench/bench_swarm_square_ros.py runs every
controller for 3 laps."""
import json
import os
import subprocess
import sys

import pytest

HEADLESS = "star,apf"
ROS = "star"


def run(stack, out, controllers):
    cmd = [sys.executable, "-m", "dandelion.experiment", "square", "--stack", stack, "--controllers", controllers,
           "--runs", "1", "--laps", "1", "--setpoint", "position", "--out", str(out), "--no-plots"]
    env = dict(os.environ)
    env.pop("ROS_MASTER_URI", None)          # the ros stack starts its own master on a free port
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=400)
    assert p.returncode == 0, p.stdout[-4000:]
    return json.load(open(os.path.join(out, "results.json")))


@pytest.mark.timeout(450)
def test_ros_stack_agrees_with_headless(tmp_path):
    hl = run("headless", tmp_path / "headless", HEADLESS)
    ros = run("ros", tmp_path / "ros", ROS)
    assert ros["parameters"]["stack"] == "ros"
    for c in ROS.split(","):
        for k in ("mean_err_x", "mean_err_y"):
            assert abs(ros[c][k] - hl[c][k]) < 0.02, (c, k, ros[c][k], hl[c][k])
    # ... and the comparison can fail: the controllers differ by more than that from each other.
    assert abs(hl["apf"]["mean_err_x"] - hl["star"]["mean_err_x"]) > 0.02
