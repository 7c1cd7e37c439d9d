# One hand's session, as the swarm node runs it (one state machine per hand, config/hands.yaml).
string name                           # the hand's name in config/hands.yaml (the first hand is the default)
string state                          # IDLE TAKEOFF APPROACH FOLLOW LAND HOLD EMERGENCY
float32 state_age_s                   # time since this hand's last transition
string topology                       # this hand's follow controller
string last_event                     # the event that caused this hand's last transition
bool hand_valid                       # this hand's mocap fresh and finite
geometry_msgs/Pose hand               # position 0 when hand_valid is false (never NaN)
geometry_msgs/Vector3 hand_velocity
string[] drones                       # Crazyswarm names of the drones serving this hand
float32 min_hand_separation_m         # smallest distance from any drone (either hand's) to this hand; -1 = no hand
