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


def test_crazyflie_node_names_follow_crazyswarm_and_the_launch_files():
    import os
    import xml.etree.ElementTree as ET
    assert contract.drone_service("cf2", "land") == "/cf2/land"
    assert contract.drone_pose_topic("cf2") == "/cf2/pose"
    assert contract.drone_health_topic(contract.drone_name(2)) == "/cf2/health"
    assert contract.DRIVER_SERVICES["drone_land_service"].format(name="cf2") == "/cf2/land"
    assert contract.DRIVER_SERVICES["takeoff_service"] == contract.crazyflie_service("takeoff") == "/crazyflie/takeoff"
    for bad in ("hover", ""):
        with pytest.raises(ValueError):
            contract.drone_service("cf1", bad)
        with pytest.raises(ValueError):
            contract.crazyflie_service(bad)
    # The all-drone services are the node's private ~takeoff ...: the launch files must name it so, at the root,
    # one process for every drone or one per radio (the crazyflie node's process lives in
    # launch/crazyflie_radio.launch, included by sim.launch and lab.launch through launch/radios.launch).
    from test_launch_files import load
    ten = os.path.join(os.path.dirname(__file__), "..", "..", "config", "sim", "crazyflies_10.yaml")
    for f, args, radios in (("sim.launch", {}, [None]), ("lab.launch", {}, [None]),
                            ("sim.launch", {"n_drones": "10"}, [0, 1]),
                            ("lab.launch", {"n_radios": "2", "crazyflies_yaml": ten}, [0, 1])):
        nodes = [n for n in load(f, **args).nodes if n.type == "crazyflie"]
        assert sorted(n.name for n in nodes) == [contract.crazyflie_node_name(k) for k in radios], (f, args)
        assert all(n.namespace == "/" for n in nodes), (f, args)
        sims = sorted(n.name for n in load(f, **args).nodes if n.type == "sim_crazyflies")
        assert sims == ([contract.sim_node_name(k) for k in radios] if f == "sim.launch" else []), (f, args)


def test_per_radio_names_and_where_the_swarm_calls():
    assert contract.crazyflie_node_name() == "crazyflie" and contract.crazyflie_node_name(1) == "crazyflie_radio1"
    assert contract.sim_node_name() == "sim_crazyflies" and contract.sim_node_name(0) == "sim_crazyflies_radio0"
    assert contract.crazyflie_service("emergency", 1) == "/crazyflie_radio1/emergency"
    for bad in (-1, "1", True):
        with pytest.raises(ValueError):
            contract.crazyflie_node_name(bad)
    key, default = "emergency_service", contract.DRIVER_SERVICES["emergency_service"]
    registered = set()
    # One radio: the one process, whatever the master says (it may not be up yet: the call waits for it).
    assert contract.driver_targets(key, default, [0, 0, 0], registered.__contains__) == [(None, default)]
    # Several radios and no process for every drone: each radio's, in radio order, once each.
    assert contract.driver_targets(key, default, [1, 0, 1, 0], registered.__contains__) == [
        (0, "/crazyflie_radio0/emergency"), (1, "/crazyflie_radio1/emergency")]
    # One process serving every drone of a several-radio file: that one only.
    registered.add(default)
    assert contract.driver_targets(key, default, [0, 1], registered.__contains__) == [(None, default)]
    # A name swarm.yaml sets is called as it is.
    assert contract.driver_targets(key, "/other/stop", [0, 1], lambda n: False) == [(None, "/other/stop")]


# Crazyswarm's request fields and types (its srv/*.srv and msg/TrajectoryPolynomialPiece.msg), so a lab script
# ports by changing its import; the responses add success and message.
CRAZYSWARM_REQUESTS = {
    "Takeoff": [("groupMask", "uint8"), ("height", "float32"), ("duration", "duration")],
    "Land": [("groupMask", "uint8"), ("height", "float32"), ("duration", "duration")],
    "GoTo": [("groupMask", "uint8"), ("relative", "bool"), ("goal", "geometry_msgs/Point"), ("yaw", "float32"),
             ("duration", "duration")],
    "UploadTrajectory": [("trajectoryId", "uint8"), ("pieceOffset", "uint32"),
                         ("pieces", "dandelion/TrajectoryPolynomialPiece[]")],
    "StartTrajectory": [("groupMask", "uint8"), ("trajectoryId", "uint8"), ("timescale", "float32"),
                        ("reversed", "bool"), ("relative", "bool")],
    "SetGroupMask": [("groupMask", "uint8")],
    "NotifySetpointsStop": [("groupMask", "uint8"), ("remainValidMillisecs", "uint32")],
}


@pytest.mark.parametrize("name", sorted(CRAZYSWARM_REQUESTS))
def test_scripted_flight_services_have_crazyswarms_request_fields(name):
    import dandelion.srv as srv
    req, res = getattr(srv, name)._request_class, getattr(srv, name)._response_class
    assert list(zip(req.__slots__, req._slot_types)) == CRAZYSWARM_REQUESTS[name]
    assert list(zip(res.__slots__, res._slot_types)) == [("success", "bool"), ("message", "string")]
    from dandelion.msg import TrajectoryPolynomialPiece as P
    assert list(zip(P.__slots__, P._slot_types)) == [("poly_x", "float32[]"), ("poly_y", "float32[]"),
                                                     ("poly_z", "float32[]"), ("poly_yaw", "float32[]"),
                                                     ("duration", "duration")]
    assert contract.drone_service("cf1", "upload_trajectory") == "/cf1/upload_trajectory"
    assert contract.crazyflie_service("start_trajectory") == "/crazyflie/start_trajectory"
    with pytest.raises(ValueError):
        contract.crazyflie_service("upload_trajectory")     # per drone only, as in Crazyswarm


def test_the_swarm_nodes_driver_requests_take_the_crazyflie_nodes_defaults():
    """The swarm node's takeoff and land are Crazyswarm requests with every field 0: all drones, the
    crazyflie node's own height and durations (docs/driver.md "Scripted flights"); emergency is a Trigger."""
    from std_srvs.srv import Trigger
    from dandelion.core.supervisor import DriverKind
    from dandelion.ros.driver_requests import driver_request
    from dandelion.srv import Land, Takeoff
    for kind, srv in ((DriverKind.TAKEOFF, Takeoff), (DriverKind.TAKEOFF_DRONE, Takeoff),
                      (DriverKind.LAND, Land), (DriverKind.LAND_DRONE, Land)):
        got, req = driver_request(kind)
        assert got is srv and isinstance(req, srv._request_class)
        assert (req.groupMask, req.height, req.duration.is_zero()) == (0, 0.0, True)
    got, req = driver_request(DriverKind.EMERGENCY_STOP)
    assert got is Trigger and isinstance(req, Trigger._request_class)
    with pytest.raises(ValueError, match="unknown driver action"):
        driver_request("hover")


def test_one_drone_s_emergency_stop_is_a_trigger_too():
    """Several hands: a hand whose land did not finish stops its own drones (/<name>/emergency, std_srvs/Trigger)."""
    from std_srvs.srv import Trigger
    from dandelion.core.supervisor import DriverKind
    from dandelion.ros.driver_requests import driver_request
    assert driver_request(DriverKind.EMERGENCY_DRONE)[0] is Trigger
