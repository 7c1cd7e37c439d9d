# The swarm node's state, published every control tick on /dandelion/state.
Header header
string state                          # IDLE TAKEOFF APPROACH FOLLOW LAND HOLD EMERGENCY
float32 state_age_s                   # time since the last transition
string topology                       # follow controller: star ring tree apf rigid or a config name
string last_event                     # the event that caused the last transition
bool hand_valid                       # hand mocap fresh and finite
geometry_msgs/Pose hand               # position 0 when hand_valid is false (never NaN)
geometry_msgs/Vector3 hand_velocity
DroneState[] drones
float32 min_drone_separation_m        # smallest drone-drone distance this tick; -1 = fewer than two drones
float32 min_hand_separation_m         # smallest drone-hand distance this tick; -1 = no hand
# Every hand's session (config/hands.yaml), the default hand first. The fields above describe the default hand
# (state, hand, topology, ...), except the separations, which are over all drones and all hands; a one-hand
# client can ignore this list.
HandState[] hands
