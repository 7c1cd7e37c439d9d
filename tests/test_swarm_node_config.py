"""The swarm node validates config/swarm.yaml once at start: a bad value stops it with the key named
(a real roscore and the real node; no drones needed for that)."""
import os
import subprocess
import sys

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_node(roscore, params, timeout_s=60):
    import rosparam
    os.environ["ROS_MASTER_URI"] = roscore
    try:
        rosparam.delete_param("/swarm")       # start from a clean namespace each time
    except Exception:
        pass
    rosparam.upload_params("/swarm", params)
    env = dict(os.environ, ROS_MASTER_URI=roscore)
    return subprocess.run([sys.executable, os.path.join(ROOT, "nodes", "swarm"), "__name:=swarm"], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=timeout_s)


def good():
    return yaml.safe_load(open(os.path.join(ROOT, "config", "swarm.yaml")))


def test_bad_values_stop_the_node_naming_the_key(roscore):
    d = good()
    d["mocap"]["timeout_s"] = -1
    p = run_node(roscore, d)
    assert p.returncode == 2, p.stdout
    assert "bad configuration" in p.stdout and "mocap.timeout_s: must be > 0" in p.stdout


def test_unknown_key_and_topology(roscore):
    d = good()
    d["machine"]["grace_seconds"] = 2
    p = run_node(roscore, d)
    assert p.returncode == 2 and "machine.grace_seconds: unknown key" in p.stdout, p.stdout
    d = good()
    d["topology"] = "pentagram"
    p = run_node(roscore, d)
    assert p.returncode == 2 and "pentagram" in p.stdout, p.stdout


def test_a_health_topic_key_left_in_the_yaml_stops_the_node_saying_what_to_do(roscore):
    """The drones' health topics are the contract's for every node; an old swarm.yaml's key is refused."""
    d = good()
    d["driver"] = {"drone_health_topic": "/{name}/status"}
    p = run_node(roscore, d)
    assert p.returncode == 2, p.stdout
    assert "driver.drone_health_topic: is no longer configurable" in p.stdout and "delete the key" in p.stdout


def test_a_hand_section_for_an_unknown_hand_stops_the_node_naming_it(roscore):
    """swarm.yaml's hands: is checked against the node's hands (~hands_yaml; none: the one default hand)."""
    d = good()
    d["hands"] = {"left": {"topology": "ring"}}
    p = run_node(roscore, d)
    assert p.returncode == 2, p.stdout
    assert "hands.left: unknown hand 'left'" in p.stdout, p.stdout
    d = good()
    d["hands"] = {"left": {"formation": {"offsets_m": [[0.1, 0.3]]}}}
    d["hands_yaml"] = os.path.join(ROOT, "config", "hands_2.yaml")
    d["crazyflies_yaml"] = os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml")
    p = run_node(roscore, d)
    assert p.returncode == 2 and "hands.left.formation" in p.stdout and "1 offsets given for 5 drones" in p.stdout, \
        p.stdout
