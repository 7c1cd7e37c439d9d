"""The ROS interface of dandelion, named once (docs/design.md "The ROS contract").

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



# Several hands (config/hands.yaml, dandelion.hands): the first hand keeps the one-hand names above; hand <name>
# of the others is /vicon/<subject>/<subject>, /dandelion/<name>/hand and /dandelion/<name>/proximity, unless
# hands.yaml names its topics itself. The contact topic is shared: Contact.hand says which hand touches.
def hand_topics(spec, is_default: bool):
    """(vicon topic, Unity pose topic, proximity topic) of one hand (a dandelion.hands.HandSpec)."""
    if is_default:
        pose, prox = HAND_POSE, PROXIMITY
    else:
        pose, prox = f"{NAMESPACE}/{spec.name}/hand", f"{NAMESPACE}/{spec.name}/proximity"
    return vicon_topic(spec.mocap_subject), spec.unity_topic or pose, spec.proximity_topic or prox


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
SIM_VIBRATION = "/sim/vibration"          # dandelion/VibrationEdge: the motor pin's edges
SIM_FELT = "/sim/felt"                    # dandelion/VibrationEdge: motor speed crossing the felt threshold (on = onset)
SIM_VIBROMOTOR = "/sim/vibromotor"        # dandelion/VibromotorSpeed: every motor's speed, every physics tick
SIM_EVENTS = "/sim/events"                # std_msgs/String "<drone> <sim time s> <what the firmware did itself>"
SIM_FAULT = "/sim/fault"                  # std_msgs/String, in: "<drone> <action> [value]" (docs/sim.md)


# Haptics node -> crazyflie node, per drone (dandelion/VibrationCommand).
def drone_vibration_topic(drone_id: int) -> str:
    return f"/{drone_name(drone_id)}/vibration"


# Crazyflie node -> everyone, per drone (dandelion/DroneHealth, latched): link, battery, vibromotor interface.
def drone_health_topic(name: str) -> str:
    """/<name>/health for a Crazyswarm drone name (cf<id>)."""
    return f"/{name}/health"


# Crazyflie node -> everyone, per drone (geometry_msgs/PoseStamped): the drone's own state estimate.
def drone_pose_topic(name: str) -> str:
    return f"/{name}/pose"


# The crazyflie node's services, Crazyswarm's names and fields (dandelion/Takeoff, Land, GoTo, UploadTrajectory,
# StartTrajectory, SetGroupMask, NotifySetpointsStop; emergency is std_srvs/Trigger). Per drone /<name>/<service>;
# for all drones the node's private ~takeoff|~land|~go_to|~start_trajectory|~emergency, i.e. /crazyflie/... under
# the launch files' node name `crazyflie` in the root namespace (Crazyswarm's node-level set).
DRONE_SERVICES = ("takeoff", "land", "emergency", "go_to", "upload_trajectory", "start_trajectory",
                  "set_group_mask", "notify_setpoints_stop")
NODE_SERVICES = ("takeoff", "land", "emergency", "go_to", "start_trajectory")
CRAZYFLIE_NODE = "crazyflie"


def drone_service(name: str, service: str) -> str:
    """/<name>/<service> for a Crazyswarm drone name and one of DRONE_SERVICES; name may be the template
    "{name}"."""
    if service not in DRONE_SERVICES:
        raise ValueError(f"unknown drone service {service!r} (known: {', '.join(DRONE_SERVICES)})")
    return f"/{name}/{service}"


def crazyflie_service(service: str) -> str:
    """The crazyflie node's service for all drones: /crazyflie/<service>."""
    if service not in NODE_SERVICES:
        raise ValueError(f"unknown crazyflie node service {service!r} (known: {', '.join(NODE_SERVICES)})")
    return f"/{CRAZYFLIE_NODE}/{service}"


# The swarm node's driver section (swarm.yaml `driver:`, each key overridable there): the services it calls.
DRIVER_SERVICES = {
    "takeoff_service": crazyflie_service("takeoff"),
    "land_service": crazyflie_service("land"),
    "emergency_service": crazyflie_service("emergency"),
    "drone_land_service": drone_service("{name}", "land"),   # {name}: the drone's Crazyswarm name
    "drone_takeoff_service": drone_service("{name}", "takeoff"),
}


def vicon_child_frame(subject: str) -> str:
    """vicon_bridge's child_frame_id for a subject: vicon/<subject>/<segment>, the segment being the subject
    for a Vicon Tracker object (the topic without its leading slash)."""
    return vicon_topic(subject)[1:]


# The study from the browser lab (dandelion.ros.study_web_node), std_msgs/String carrying JSON.
STUDY_COMMAND = NAMESPACE + "/study/command"   # in: {"op": "start", "participant", "seed"?, "demo"?} | {"op": "answer", "text"}
STUDY_STATUS = NAMESPACE + "/study/status"     # out, latched: participant, prompt, waiting, answered, lines
