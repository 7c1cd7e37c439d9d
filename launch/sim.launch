<launch>
  <!-- The whole system with simulated drones (docs/design.md "Who runs what"): software Crazyflies that the real
       cflib flies over udp://, their truth as vicon_bridge mocap, the crazyflie node, the swarm node, the
       haptics node, the Unity bridge, a scripted hand (and the scripted Unity side of the session), a
       rosbag of the session and RViz. docs/swarm.md lists the args. -->
  <arg name="n_drones" default="3" doc="number of software Crazyflies (config/sim/crazyflies_N.yaml, N = 1..6 or 10)"/>
  <arg name="crazyflies_yaml" default="$(find dandelion)/config/sim/crazyflies_$(arg n_drones).yaml"/>
  <arg name="hands" default="1" doc="1: config/hands.yaml (the right hand) | 2: config/hands_2.yaml (right and left; with n_drones:=10)"/>
  <arg name="hands_yaml" default="$(eval find('dandelion') + ('/config/hands.yaml' if int(hands) == 1 else '/config/hands_%d.yaml' % int(hands)))"
       doc="the hands (passed as ~hands_yaml to the swarm, haptics and hand nodes)"/>
  <arg name="n_radios" default="$(eval 2 if int(n_drones) == 10 else 1)"
       doc="crazyflie (and sim) processes: 1 = one for every drone; N = one per radio, as many as the file's channels (crazyflies_10.yaml: 2, one per hand)"/>
  <arg name="topology" default="star" doc="follow controller: star | ring | tree | apf | rigid | a graph in swarm.yaml"/>
  <arg name="setpoint_mode" default="full_state" doc="position | full_state"/>
  <arg name="tracking" default="feedforward" doc="feedforward (the links' response to the hand added back: centimetre following) | paper (the paper's links alone) | steady"/>
  <arg name="loop_trigger" default="hand" doc="hand (a control tick as soon as the hand's sample is in) | timer (a tick every period, the paper's loop)"/>
  <arg name="swarm_yaml" default="$(find dandelion)/config/swarm.yaml"/>
  <arg name="script" default="$(eval 'two_hands' if int(hands) == 2 else 'demo')"
       doc="session script: short | demo | patterns (all 12 contacts) | hand_dropout | square | circle | hold | two_hands (hands:=2: each hand alone, both at once, one leaves; the default then)"/>
  <arg name="hand" default="true"
       doc="run the scripted hand and Unity side; false: a client (Unity) drives them, its /dandelion/hand relayed to /vicon/hand/hand"/>
  <arg name="object_m" default="[-0.5, 0.0, 0.7]" doc="where the scripted hand meets the object (m, world)"/>
  <arg name="headless" default="true" doc="false: RViz with config/dandelion.rviz (apt install rviz)"/>
  <arg name="bag" default="true" doc="record the contract topics with rosbag"/>
  <arg name="bag_dir" default="$(env HOME)/.ros" doc="directory of the bags (must exist)"/>
  <arg name="haptics" default="true" doc="run the haptics node"/>
  <arg name="bridge" default="true" doc="run the Unity bridge (rosbridge v2 on ws://:bridge_port)"/>
  <arg name="bridge_port" default="9090" doc="0: any free port (set as /unity_bridge/bound_port)"/>
  <arg name="bridge_impl" default="unity_bridge" doc="unity_bridge | rosbridge (rosbridge_suite, if installed)"/>
  <arg name="bridge_cpu_affinity" default="auto" doc="CPUs the bridge runs on: auto (one, the last), e.g. 3 or 2,3, or off (any)"/>
  <arg name="bridge_address" default="127.0.0.1" doc="address the bridge listens on (0.0.0.0: all)"/>
  <arg name="bridge_tcp_endpoint_port" default="0" doc="also serve Unity's ROS-TCP-Connector on this port (e.g. 10000); 0 = off"/>
  <arg name="bridge_max_inbound_rate_hz" default="2000" doc="per client: most messages a second the bridge reads on average (TCP slows a faster one, nothing dropped); 0 = no bound"/>
  <arg name="base_port" default="19850"
       doc="UDP port of the first software Crazyflie (cflib's scan range); 0: any free ports (two sims side by side)"/>
  <arg name="firmware" default="dandelion"
       doc="software Crazyflies' firmware: dandelion (the paper's modified one: vibro.freq, any frequency at once) | stock (buzzer deck sound.*, host gating below 5 Hz)"/>
  <arg name="vibration_actuator" default="auto" doc="crazyflie node: auto (modified firmware if the drone has it) | stock | modified"/>
  <arg name="takeoff_height_m" default="0.5"/>
  <arg name="mocap_noise_m" default="0.001"/>
  <!-- The software Crazyflies, their mocap and the nodes share a host: under load a mocap stream can pause
       for a few hundred ms, which a lab's Vicon does not do. -->
  <arg name="mocap_timeout_s" default="0.5"/>

  <!-- The software Crazyflies and the crazyflie node: one process each for every drone, or one each per radio. -->
  <include file="$(find dandelion)/launch/radios.launch">
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="sim" value="true"/>
    <arg name="base_port" value="$(arg base_port)"/>
    <arg name="firmware" value="$(arg firmware)"/>
    <arg name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="vibration_actuator" value="$(arg vibration_actuator)"/>
  </include>

  <include file="$(find dandelion)/launch/swarm.launch">
    <arg name="topology" value="$(arg topology)"/>
    <arg name="setpoint_mode" value="$(arg setpoint_mode)"/>
    <arg name="tracking" value="$(arg tracking)"/>
    <arg name="loop_trigger" value="$(arg loop_trigger)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="swarm_yaml" value="$(arg swarm_yaml)"/>
    <arg name="mocap_timeout_s" value="$(arg mocap_timeout_s)"/>
    <!-- the default hand's file means the same as none: only another one is passed (a swarm node that does not
         know ~hands_yaml refuses the key) -->
    <arg name="hands_yaml" value="$(eval '' if hands_yaml == find('dandelion') + '/config/hands.yaml' else hands_yaml)"/>
  </include>

  <!-- One scripted hand per hand (hands:=2: config/hands_2.yaml's right and left); with two, each waits for its
       drones' links before its script starts. -->
  <node if="$(arg hand)" pkg="dandelion" type="hand_source" name="hand_source" output="screen">
    <param name="script" value="$(arg script)"/>
    <rosparam param="object_m" subst_value="true">$(arg object_m)</rosparam>
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
    <param name="wait_links_s" value="$(eval 60 if int(hands) == 2 else 0)"/>
  </node>
  <node if="$(eval hand and int(hands) == 2)" pkg="dandelion" type="hand_source" name="hand_source_left" output="screen">
    <param name="script" value="$(arg script)"/>
    <rosparam param="object_m" subst_value="true">$(arg object_m)</rosparam>
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
    <param name="hand" value="left"/>
    <param name="wait_links_s" value="60"/>
  </node>
  <!-- hand:=false: the client's hand (Unity's HandPosePublisher) becomes the vicon_bridge hand subject; hands:=2:
       also /dandelion/left/hand becomes the left hand's subject. -->
  <node unless="$(arg hand)" pkg="dandelion" type="hand_relay" name="hand_relay" output="screen">
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
  </node>
  <node if="$(eval not hand and int(hands) == 2)" pkg="dandelion" type="hand_relay" name="hand_relay_left" output="screen">
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
    <param name="hand" value="left"/>
  </node>

  <node if="$(arg haptics)" pkg="dandelion" type="haptics" name="haptics" output="screen">
    <param name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
  </node>

  <include if="$(arg bridge)" file="$(find dandelion)/launch/bridge.launch">
    <arg name="impl" value="$(arg bridge_impl)"/>
    <arg name="address" value="$(arg bridge_address)"/>
    <arg name="port" value="$(arg bridge_port)"/>
    <arg name="cpu_affinity" value="$(arg bridge_cpu_affinity)"/>
    <arg name="tcp_endpoint_port" value="$(arg bridge_tcp_endpoint_port)"/>
    <arg name="max_inbound_rate_hz" value="$(arg bridge_max_inbound_rate_hz)"/>
  </include>

  <node if="$(arg bag)" pkg="rosbag" type="record" name="session_bag" output="log"
        args="-o $(arg bag_dir)/dandelion_session -e '/vicon/.*|/dandelion/.*|/cf[0-9]+/(cmd_full_state|health|vibration)|/sim/vibration'"/>

  <node unless="$(arg headless)" pkg="rviz" type="rviz" name="rviz" args="-d $(find dandelion)/config/dandelion.rviz"/>

  <!-- study:=true: the browser lab's study mode (docs/browser.md), participant logs in study_dir. -->
  <arg name="study" default="false" doc="true: run the study from the browser lab (study_web node)"/>
  <arg name="study_dir" default="$(env HOME)/.ros/dandelion_study" doc="directory of the participant logs"/>
  <arg name="study_dry_run" default="false" doc="true: the study plays nothing on the drones"/>
  <include if="$(arg study)" file="$(find dandelion)/launch/study_web.launch">
    <arg name="out" value="$(arg study_dir)"/>
    <arg name="dry_run" value="$(arg study_dry_run)"/>
  </include>
</launch>
