# One drone in the swarm, as the swarm node sees it (world frame, metres, m/s).
uint8 BATTERY_OK=0
uint8 BATTERY_LOW=1
uint8 BATTERY_CRITICAL=2

string name                           # Crazyswarm name, cf<id>
uint8 id
string finger                         # the fingertip this drone serves
string hand                           # the hand it serves (config/hands.yaml name)
geometry_msgs/Point position          # measured (mocap) position
geometry_msgs/Vector3 velocity        # measured velocity
geometry_msgs/Point setpoint          # position setpoint sent this tick (after the safety filter)
geometry_msgs/Vector3 setpoint_velocity
geometry_msgs/Vector3 error           # position - (hand + formation offset)
bool link_up
float32 last_packet_age_s             # s; -1 = no packet yet (every float here is finite: -1 or 0 stand in)
float32 mocap_age_s                   # s; 1e6 = never seen
float32 battery_v                     # V; -1 = unknown
uint8 battery_state                   # BATTERY_*
string health                         # ok | mocap_stale | link_lost | battery_low | battery_critical | ...
bool vibrating
float32 vibration_freq_hz
