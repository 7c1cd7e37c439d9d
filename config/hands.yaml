# The user's hands (dandelion.hands; docs/swarm.md "Hands"). The first hand is the default: drones without a
# `hand` key in crazyflies.yaml serve it, a Contact with an empty `hand` touches it, and it keeps the one-hand
# topic names (/vicon/hand/hand, /dandelion/hand, /dandelion/proximity).
#   name             the hand's name (DroneState.hand, HandState.name, Contact.hand)
#   mocap_subject    its vicon_bridge subject: /vicon/<subject>/<subject>
#   side             right | left (a left hand mirrors haptics.yaml's right-hand finger positions)
#   fingers          optional: the fingertips its drones may serve (empty or absent: any)
#   unity_topic      optional: Unity's hand pose (geometry_msgs/PoseStamped); default /dandelion/hand for the
#                    first hand, /dandelion/<name>/hand for the others
#   proximity_topic  optional: Unity's "near an object" (std_msgs/Bool); default /dandelion/proximity for the
#                    first hand, /dandelion/<name>/proximity for the others
hands:
  - name: right
    mocap_subject: hand
    side: right
