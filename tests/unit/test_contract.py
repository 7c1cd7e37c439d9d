import pytest

from dandelion.ros import contract


def test_vicon_topic_follows_vicon_bridge():
    assert contract.vicon_topic("hand") == "/vicon/hand/hand"
    assert contract.vicon_topic(contract.drone_name(3)) == "/vicon/cf3/cf3"
    assert contract.vicon_child_frame("cf3") == "vicon/cf3/cf3"      # <tracked_frame_suffix>/<subject>/<segment>


@pytest.mark.parametrize("bad", ["", "a/b"])
def test_vicon_topic_rejects_bad_subjects(bad):
    with pytest.raises(ValueError):
        contract.vicon_topic(bad)


def test_generated_messages_importable():
    from dandelion.msg import Contact, SwarmState, DroneState, HapticsPlayed, VibrationEdge, DroneCommand
    from dandelion.srv import SetTopology
    c = Contact(event=Contact.BEGIN, surface="rigid", direction="forward")
    assert Contact.END == 1 and c.surface == "rigid"
    s = SwarmState(state="IDLE", drones=[DroneState(name="cf1", id=1)])
    assert s.drones[0].name == "cf1"
    assert SetTopology._request_class().topology == ""


def test_pose_problem_rejects_nan_and_bad_quaternions():
    from geometry_msgs.msg import Point, Quaternion
    from dandelion.ros.hand_relay import pose_problem
    assert pose_problem(Point(0.1, 0.2, 1.0), Quaternion(0, 0, 0, 1)) == ""
    assert "non-finite" in pose_problem(Point(float("nan"), 0, 0), Quaternion(0, 0, 0, 1))
    assert "non-finite" in pose_problem(Point(0, 0, 0), Quaternion(0, 0, float("inf"), 1))
    assert "norm 2.000" in pose_problem(Point(0, 0, 0), Quaternion(0, 0, 0, 2))
