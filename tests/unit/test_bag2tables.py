"""bag2tables on a bag written with the real message types: the summary (sequence, time per state,
separations, contacts) and the experiment's metrics on the FOLLOW part match what was put in."""
import json
import os

import numpy as np
import pytest

rosbag = pytest.importorskip("rosbag")
import rospy  # noqa: E402  (genpy Time; no master needed)

from dandelion.experiment.bag2tables import bag_to_tables, main  # noqa: E402
from dandelion.msg import Contact, DroneHealth, DroneState, SwarmState  # noqa: E402

OFFSETS = np.array([[0.1, 0.3, 0.3], [0.2, 0.0, 0.3], [0.1, -0.3, 0.3]])


def write_bag(path, lag_m=0.05):
    plan = [("IDLE", 1.0), ("TAKEOFF", 2.0), ("APPROACH", 3.0), ("FOLLOW", 6.0), ("LAND", 2.0), ("IDLE", 1.0)]
    t, k = 100.0, 0
    with rosbag.Bag(path, "w") as bag:
        for state, dur in plan:
            for _ in range(int(dur * 100)):
                m = SwarmState()
                m.header.stamp = rospy.Time.from_sec(t)
                m.state, m.topology, m.last_event = state, "star", f"into {state}"
                hx = 0.1 * np.sin(0.5 * (t - 100.0)) if state == "FOLLOW" else 0.0
                m.hand.position.x, m.hand.position.z = hx, 0.7
                for i in range(3):
                    d = DroneState()
                    d.name = f"cf{i + 1}"
                    p = np.array([hx, 0.0, 0.7]) + OFFSETS[i] + [lag_m, 0.0, 0.0]
                    d.position.x, d.position.y, d.position.z = p
                    d.error.x = lag_m
                    m.drones.append(d)
                m.min_drone_separation_m = 0.3 if state != "IDLE" else -1.0
                m.min_hand_separation_m = 0.42
                bag.write("/dandelion/state", m, m.header.stamp)
                if state == "FOLLOW" and k % 150 == 0:
                    c = Contact()
                    c.event, c.surface, c.direction = Contact.BEGIN, "soft", "forward"
                    bag.write("/dandelion/contact", c, m.header.stamp)
                t += 0.01
                k += 1
        for i in range(3):
            h = DroneHealth()
            h.name, h.flying, h.flight_mode, h.health = f"cf{i + 1}", False, "idle", "ok"
            bag.write(f"/cf{i + 1}/health", h, rospy.Time.from_sec(t))


def test_summary_and_tables(tmp_path):
    bag = str(tmp_path / "s.bag")
    write_bag(bag, lag_m=0.05)
    s = bag_to_tables(bag, str(tmp_path / "out"))
    assert s["state_sequence"] == ["IDLE", "TAKEOFF", "APPROACH", "FOLLOW", "LAND", "IDLE"]
    assert s["time_in_state_s"]["FOLLOW"] == pytest.approx(6.0, abs=0.02)
    assert s["min_drone_separation_m"] == pytest.approx(0.3) and s["min_hand_separation_m"] == pytest.approx(0.42)
    assert s["follow_error_m"]["max"] == pytest.approx(0.05)
    assert len(s["contacts"]) == 4 and s["final_state"] == "IDLE"
    assert all(not d["flying"] for d in s["drones_final"].values())
    # The experiment's metrics see a constant 5 cm lag in x, none in y.
    assert s["tables"]["mean_err_x"] == pytest.approx(0.05, abs=1e-6)
    assert s["tables"]["mean_err_y"] == pytest.approx(0.0, abs=1e-6)
    for f in s["files"]:
        assert os.path.getsize(f) > 0, f
    res = json.load(open(tmp_path / "out" / "results.json"))
    assert res["star"]["mean_err_x"] == pytest.approx(0.05, abs=1e-6)
    assert "Table I" in open(tmp_path / "out" / "results.md").read()


def test_cli_errors_are_clear(tmp_path, capsys):
    assert main([str(tmp_path / "nope.bag"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    empty = str(tmp_path / "empty.bag")
    with rosbag.Bag(empty, "w"):
        pass
    assert main([empty, "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    assert "no /dandelion/state" in capsys.readouterr().err


def test_header_stamps_are_the_publishers_not_the_bags(tmp_path):
    from geometry_msgs.msg import TransformStamped
    from dandelion.ros.bag_reader import header_stamps
    path = str(tmp_path / "s.bag")
    with rosbag.Bag(path, "w") as bag:
        for k, stamp in enumerate((10.0, 10.01, 0.0)):        # a zero stamp falls back to the bag's time
            m = TransformStamped()
            m.header.stamp = rospy.Time.from_sec(stamp)
            bag.write("/vicon/hand/hand", m, rospy.Time.from_sec(20.0 + k))
    got = header_stamps(path, ["/vicon/hand/hand", "/vicon/cf1/cf1"])
    assert got["/vicon/hand/hand"] == pytest.approx([10.0, 10.01, 22.0])
    assert got["/vicon/cf1/cf1"] == []
    pairs = header_stamps(path, ["/vicon/hand/hand"], with_receipt=True)["/vicon/hand/hand"]
    assert pairs == [pytest.approx((10.0, 20.0)), pytest.approx((10.01, 21.0)), pytest.approx((22.0, 22.0))]


def test_stamped_positions_of_a_pose_topic(tmp_path):
    from geometry_msgs.msg import PoseStamped
    from dandelion.ros.bag_reader import stamped_positions
    path = str(tmp_path / "p.bag")
    with rosbag.Bag(path, "w") as bag:
        for k in range(3):
            m = PoseStamped()
            m.header.stamp = rospy.Time.from_sec(5.0 + 0.01 * k)
            m.pose.position.x, m.pose.position.z = 0.1 * k, 0.7
            bag.write("/dandelion/hand", m, rospy.Time.from_sec(30.0 + k))
    t, p = stamped_positions(path, "/dandelion/hand")
    assert t == pytest.approx([5.0, 5.01, 5.02])
    assert np.allclose(p, [[0.0, 0.0, 0.7], [0.1, 0.0, 0.7], [0.2, 0.0, 0.7]])


def test_two_hands_count_each_drone_only_while_its_own_hand_follows(tmp_path):
    """Two hands: the right hand follows while the left hand's drones still sit on the floor, 1.5 m from their
    formation points (the error the swarm node publishes for them). Their error is not the right hand's
    tracking error: each drone counts while its own hand is in FOLLOW, and Tables I/II are the default
    hand's drones."""
    from dandelion.msg import HandState
    bag = str(tmp_path / "two.bag")
    plan = [("FOLLOW", "IDLE", 3.0), ("FOLLOW", "FOLLOW", 3.0), ("LAND", "LAND", 1.0), ("IDLE", "IDLE", 0.5)]
    t = 100.0
    with rosbag.Bag(bag, "w") as b:
        for right, left, dur in plan:
            for _ in range(int(dur * 100)):
                m = SwarmState()
                m.header.stamp = rospy.Time.from_sec(t)
                m.state, m.topology = right, "star"
                m.hand.position.z = 0.7
                for name, st in (("right", right), ("left", left)):
                    h = HandState()
                    h.name, h.state = name, st
                    m.hands.append(h)
                for i, (hand, lag) in enumerate((("right", 0.03), ("right", 0.03), ("left", 0.04), ("left", 0.04))):
                    d = DroneState()
                    d.name, d.hand = f"cf{i + 1}", hand
                    grounded = hand == "left" and left == "IDLE"
                    d.error.x = 1.5 if grounded else lag
                    d.position.x, d.position.z = 0.2 + d.error.x, 0.7
                    m.drones.append(d)
                m.min_drone_separation_m = m.min_hand_separation_m = 0.3
                b.write("/dandelion/state", m, m.header.stamp)
                t += 0.01
    s = bag_to_tables(bag, str(tmp_path / "out"), plots=True)
    assert s["follow_error_m"]["max"] == pytest.approx(0.04)            # not the grounded drones' 1.5 m
    assert s["follow_error_m"]["per_drone_max"] == pytest.approx([0.03, 0.03, 0.04, 0.04])
    assert s["tables"]["mean_err_x"] == pytest.approx(0.03, abs=1e-6)   # the default (right) hand's drones
