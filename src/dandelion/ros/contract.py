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
SIM_HAND_TRUTH = "/sim/hand_truth"        # geometry_msgs/PointStamped: where a bench's scripted hand really is
                                          # (its mocap topic carries the faults it injects: bench/bench_faults_ros.py)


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
# the launch files' node name `crazyflie` in the root namespace (Crazyswarm's node-level set). One process may
# serve every drone (`crazyflie`, no ~radio) or each radio its own (`crazyflie_radio<k>` with ~radio k): the same
# rule names the software Crazyflies' process of each radio (`sim_crazyflies`, `sim_crazyflies_radio<k>`).
DRONE_SERVICES = ("takeoff", "land", "emergency", "go_to", "upload_trajectory", "start_trajectory",
                  "set_group_mask", "notify_setpoints_stop")
NODE_SERVICES = ("takeoff", "land", "emergency", "go_to", "start_trajectory")
CRAZYFLIE_NODE = "crazyflie"
SIM_NODE = "sim_crazyflies"


def _per_radio(node: str, radio) -> str:
    if radio is None:
        return node
    if isinstance(radio, bool) or not isinstance(radio, int) or radio < 0:
        raise ValueError(f"radio must be an integer >= 0 or None (every drone), got {radio!r}")
    return f"{node}_radio{radio}"


def crazyflie_node_name(radio=None) -> str:
    """The crazyflie node's name (root namespace): `crazyflie` serving every drone (radio None), else
    `crazyflie_radio<k>` serving the drones of radio k only."""
    return _per_radio(CRAZYFLIE_NODE, radio)


def sim_node_name(radio=None) -> str:
    """The software Crazyflies' node: `sim_crazyflies` (every drone), else `sim_crazyflies_radio<k>`."""
    return _per_radio(SIM_NODE, radio)


def sim_stats_service(radio=None) -> str:
    """The software Crazyflies' link and firmware counts (std_srvs/Trigger, JSON per drone) of one sim process."""
    return f"/{sim_node_name(radio)}/stats"


def drone_service(name: str, service: str) -> str:
    """/<name>/<service> for a Crazyswarm drone name and one of DRONE_SERVICES; name may be the template
    "{name}"."""
    if service not in DRONE_SERVICES:
        raise ValueError(f"unknown drone service {service!r} (known: {', '.join(DRONE_SERVICES)})")
    return f"/{name}/{service}"


def crazyflie_service(service: str, radio=None) -> str:
    """The crazyflie node's service for all its drones: /crazyflie/<service>, or /crazyflie_radio<k>/<service>
    for the process of radio k."""
    if service not in NODE_SERVICES:
        raise ValueError(f"unknown crazyflie node service {service!r} (known: {', '.join(NODE_SERVICES)})")
    return f"/{crazyflie_node_name(radio)}/{service}"


# The swarm node's driver section (swarm.yaml `driver:`, each key overridable there): the services it calls.
# takeoff/land/emergency_service are for every drone: when the swarm's drones use several radios and no process
# serves them all (nothing registered at the name below), the swarm node calls each radio's process instead
# (DRIVER_RADIO_SERVICES[key](k)), all at once.
DRIVER_SERVICES = {
    "takeoff_service": crazyflie_service("takeoff"),
    "land_service": crazyflie_service("land"),
    "emergency_service": crazyflie_service("emergency"),
    "drone_land_service": drone_service("{name}", "land"),   # {name}: the drone's Crazyswarm name
    "drone_takeoff_service": drone_service("{name}", "takeoff"),
}
DRIVER_RADIO_SERVICES = {
    "takeoff_service": lambda radio: crazyflie_service("takeoff", radio),
    "land_service": lambda radio: crazyflie_service("land", radio),
    "emergency_service": lambda radio: crazyflie_service("emergency", radio),
}


def driver_targets(key: str, configured: str, radios, registered):
    """Where the swarm node sends an all-drone driver call: [(radio or None, service name)].

    key: a DRIVER_RADIO_SERVICES key; configured: the name swarm.yaml (or the contract) gives it; radios: the
    radios of the swarm's drones; registered(name) -> bool asks the master. One process serving every drone
    (`crazyflie`) stays the target when it is there, as does any name swarm.yaml sets; only when the drones use
    several radios and nothing serves the contract's all-drone name does the call go to every radio's process."""
    radios = sorted(set(radios))
    if len(radios) < 2 or configured != DRIVER_SERVICES[key] or registered(configured):
        return [(None, configured)]
    return [(k, DRIVER_RADIO_SERVICES[key](k)) for k in radios]


def vicon_child_frame(subject: str) -> str:
    """vicon_bridge's child_frame_id for a subject: vicon/<subject>/<segment>, the segment being the subject
    for a Vicon Tracker object (the topic without its leading slash)."""
    return vicon_topic(subject)[1:]


# The study from the browser lab (dandelion.ros.study_web_node), std_msgs/String carrying JSON.
STUDY_COMMAND = NAMESPACE + "/study/command"   # in: {"op": "start", "participant", "seed"?, "demo"?} | {"op": "answer", "text"}
STUDY_STATUS = NAMESPACE + "/study/status"     # out, latched: participant, prompt, waiting, answered, lines
