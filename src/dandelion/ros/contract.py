"""The ROS interface of dandelion, named once (DESIGN.md "The ROS interface is a contract").

Every node, launch file and test takes its names from here; the README documents the same table.
Names are relative to the node's namespace only where noted; defaults are absolute so that Unity
(over the bridge) and vicon_bridge find them without remapping.
"""

NAMESPACE = "/dandelion"

# In, from vicon_bridge (or the simulated mocap): geometry_msgs/TransformStamped.
HAND_SUBJECT = "hand"


def vicon_topic(subject: str) -> str:
    """vicon_bridge's topic for a subject: /vicon/<subject>/<subject>."""
    if not subject or "/" in subject:
        raise ValueError(f"invalid vicon subject name {subject!r}")
    return f"/vicon/{subject}/{subject}"


def drone_name(drone_id: int) -> str:
    """Crazyswarm's name for a drone: cf<id>."""
    return f"cf{int(drone_id)}"


# In, from Unity.
PROXIMITY = NAMESPACE + "/proximity"      # std_msgs/Bool
CONTACT = NAMESPACE + "/contact"          # dandelion/Contact
HAND_POSE = NAMESPACE + "/hand"           # geometry_msgs/PoseStamped (optional hand source)

# Out.
STATE = NAMESPACE + "/state"              # dandelion/SwarmState
HAPTICS_PLAYED = NAMESPACE + "/haptics/played"  # dandelion/HapticsPlayed
MARKERS = NAMESPACE + "/markers"          # visualization_msgs/MarkerArray

# Services (std_srvs/Trigger, and dandelion/SetTopology).
TAKEOFF = NAMESPACE + "/takeoff"
LAND = NAMESPACE + "/land"
EMERGENCY = NAMESPACE + "/emergency"
SET_TOPOLOGY = NAMESPACE + "/set_topology"
RESET = NAMESPACE + "/reset"              # leave EMERGENCY (std_srvs/Trigger)

# Swarm node -> crazyflie node, per drone (dandelion/DroneCommand), Crazyswarm-style per-drone namespace.
def drone_cmd_topic(drone_id: int) -> str:
    return f"/{drone_name(drone_id)}/cmd_full_state"


# Simulator truth.
SIM_VIBRATION = "/sim/vibration"          # dandelion/VibrationEdge


# Haptics node -> crazyflie node, per drone (dandelion/VibrationCommand).
def drone_vibration_topic(drone_id: int) -> str:
    return f"/{drone_name(drone_id)}/vibration"


# Crazyflie node -> everyone, per drone (dandelion/DroneHealth, latched): link, battery, vibromotor interface.
def drone_health_topic(name: str) -> str:
    """/<name>/health for a Crazyswarm drone name (cf<id>)."""
    return f"/{name}/health"


# The study from the browser lab (dandelion.ros.study_web_node), std_msgs/String carrying JSON.
STUDY_COMMAND = NAMESPACE + "/study/command"   # in: {"op": "start", "participant", "seed"?, "demo"?} | {"op": "answer", "text"}
STUDY_STATUS = NAMESPACE + "/study/status"     # out, latched: participant, prompt, waiting, answered, lines
