# The swarm node's parameters (docs/swarm.md). The launch files load this file into the node's private
# namespace (<rosparam file=... command="load" ns="swarm"/>); the node validates it once at start and
# refuses to run with a clear error naming the key. Units are in the key names.
#
# The control core's sections (impedance, apf, safety, formation, graphs, follow) are the same as in
# docs/control.md; they are parsed by dandelion.core.params.ControlParams.

hand_subject: hand          # vicon_bridge subject of the hand: /vicon/hand/hand
topology: star              # follow controller: star | ring | tree | apf | rigid | a name under graphs

mocap:
  timeout_s: 0.25           # a subject whose last pose is older than this is stale (Vicon runs at 100 Hz)
  ground_jump_m: 0.05       # IDLE: a drone's pose this far from where it rests is a marker swap: no takeoff
  # A live tracker (Vicon, OptiTrack) never repeats a pose bit for bit: true makes a repeated hand pose no
  # new sample (a frozen hand stream goes stale like a silent one). Off here: the sim's scripted hand, the
  # browser's virtual hand and libmotioncapture's mock repeat their poses exactly while at rest.
  repeated_hand_pose_is_stale: false
  # A hand pose further from the last one than a hand moves at hand_max_speed_m_s (a marker swap, the fit
  # snapping to another object) is held back until the stream has been continuous for hand_reacquire_s (the
  # hand is stale meanwhile: HOLD; the drones keep off both poses). 0 switches it off.
  hand_max_speed_m_s: 3.0
  hand_reacquire_s: 1.0

machine:                    # dandelion.core.state_machine.MachineParams
  grace_s: 2.0              # proximity may be gone this long before the session ends
  hold_timeout_s: 2.0       # HOLD (mocap stale) lands the swarm after this long
  takeoff_timeout_s: 10.0   # TAKEOFF not done by then: land
  approach_timeout_s: 15.0  # APPROACH not arrived by then: follow anyway (the safety filter still separates)
  land_timeout_s: 10.0      # LAND not on the ground by then: motors off
  link_loss: land_swarm     # an active drone's link lost in flight: land_swarm (land every drone) or
                            # land_drone (drop that drone: its firmware stops it; the others go on)

takeoff:                    # the crazyflie node flies the takeoff (its ~takeoff_height_m, ~takeoff_duration_s)
  done_height_m: 0.35       # every drone above this ...
  settle_speed_m_s: 0.15    # ... and slower than this: takeoff done

approach:
  arrive_tol_m: 0.05        # every drone this close to its point above the finger: follow

land:
  landed_height_m: 0.05     # every drone below this (and slower than takeoff.settle_speed_m_s): landed
  # The drones land straight down and hover over the fingers: before landing, drones above the hand and
  # within clear_radius_m of it (horizontally) move out to that radius (at clear_speed_m_s, for at most
  # clear_timeout_s). 0 switches it off.
  clear_radius_m: 0.35
  clear_timeout_s: 3.0
  clear_speed_m_s: 0.5
  # The crazyflie node's ~land_duration_s: the land watch (a landing drone with the hand come under it is
  # taken back and moved clear) acts only while that and a clearing fit before machine.land_timeout_s.
  duration_s: 3.0

driver:                     # the crazyflie node's services the swarm node calls (Takeoff, Land, Trigger). Unset keys
  {}                        # take the ROS contract's names (README "ROS interface"); set takeoff_service,
                            # land_service, emergency_service, drone_land_service or drone_takeoff_service
                            # (with {name}) only to drive another node. Health is always the contract's
                            # /<name>/health topic.

hands: {}                   # per hand of config/hands.yaml (the node's ~hands_yaml), optional: a hand's own
                            # topology and formation, e.g.  left: {topology: ring, formation: {offsets_m: [...]}}
                            # (unset: the ones above; a left hand's formation is the right's mirrored in y)

markers:                    # RViz (/dandelion/markers)
  drone_diameter_m: 0.1
  hand_diameter_m: 0.08
  rate_hz: 20.0

# --- the control core (docs/control.md "The model"; defaults written out so the lab sees them) ---
impedance:
  mass_kg: 1.9
  damping_ns_m: 12.6
  stiffness_n_m: 20.88
  velocity_gain_ns_m: 12.6
  force_sign: -1.0          # the drones lag the hand by velocity_gain/stiffness = 0.6 s per link

apf:
  k_att_1_s: 0.5
  k_rep: 0.005
  radius_m: 0.3
  v_max_m_s: 0.45

safety:
  geofence_min_m: [-2.0, -2.0, 0.05]
  geofence_max_m: [2.0, 2.0, 2.5]
  min_drone_separation_m: 0.15
  min_hand_separation_m: 0.20
  v_max_m_s: 1.0
  a_max_m_s2: 5.0
  hand_brake_m_s2: 0.5      # near the hand, setpoints approach it no faster than the drone stops from at this
                            # deceleration before the keep-out (v <= sqrt(2 a d)); larger: closer, faster, less margin
  hand_lead_s: 0.5          # a hand coming at a setpoint held on its keep-out pushes it this long ahead of its
                            # approach (the drone's lag behind a moving setpoint, 2ζ/ω ≈ 0.5 s); 0: off

formation:
  offsets_m: [[0.10, 0.30], [0.20, 0.00], [0.10, -0.30]]   # from the hand (x forward, y left), one per drone
  height_m: 0.30

follow:
  setpoint_mode: full_state # position | full_state (velocity and acceleration feed-forward)
  velocity_window_s: 0.1
  loop_rate_hz: 100.0
  # feedforward: each link's reference also gets the links' response to the hand's motion taken back, so
  # the drones follow within ~2 cm while the links (M, D, K) still answer every push as the paper's do.
  # paper: the paper's links alone (0.6 s of lag per link). The launch files' tracking arg overrides it.
  tracking: feedforward
  # hand: a tick as soon as the hand's new sample is in (within 0.8-1.25 periods; a stale hand: on the clock);
  # timer: a tick every period (the paper's loop; a sample waits up to a period). docs/control.md "The loop"
  loop_trigger: hand
  predict_s: 0.0            # hand prediction (s) over the pipeline delay; measured no gain (docs/control.md)

graphs: {}                  # more topologies: name: [[H, D1], [D1, D2], ...]
