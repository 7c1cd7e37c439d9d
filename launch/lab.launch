<launch>
  <!-- The lab (docs/design.md "Who runs what"): real Crazyflies over Crazyradio (radio:// URIs from
       config/crazyflies.yaml), Vicon through vicon_bridge (/vicon/<subject>/<subject>; run vicon_bridge
       yourself with subjects hand, cf1, cf2, ...), Unity on another machine over the bridge.
       The crazyflie node (the radio side) can run on another host: machine_address, machine_user and
       env_loader (that host's workspace env script) select it; "localhost" runs it here. With n_radios:=N
       (the number of distinct channels in crazyflies.yaml, up to 4) each radio gets its own crazyflie node
       process, crazyflie_radio<k>, on host radio<k>_host (default machine_address): docs/driver.md
       "One process per radio" has a two-host example. docs/swarm.md lists the other args. -->
  <arg name="crazyflies_yaml" default="$(find dandelion)/config/crazyflies.yaml"/>
  <arg name="topology" default="star" doc="follow controller: star | ring | tree | apf | rigid | a graph in swarm.yaml"/>
  <arg name="setpoint_mode" default="full_state" doc="position | full_state"/>
  <arg name="tracking" default="feedforward" doc="feedforward (the links' response to the hand added back: centimetre following) | paper (the paper's links alone) | steady"/>
  <arg name="loop_trigger" default="hand" doc="hand (a control tick as soon as the hand's sample is in) | timer (a tick every period, the paper's loop)"/>
  <arg name="swarm_yaml" default="$(find dandelion)/config/swarm.yaml"/>
  <arg name="mocap" default="vicon_bridge" doc="vicon_bridge (external, run it yourself) | vicon | optitrack | qualisys | vrpn | mock: the mocap node on libmotioncapture"/>
  <arg name="mocap_host" default="localhost" doc="host (or host:port) of the motion-capture server, for mocap:=vicon etc."/>
  <arg name="mocap_options" default="{}" doc="YAML dict handed to motioncapture.connect, e.g. {rigid_bodies: 'hand(0,0,1,1,0,0,0);cf1(0,0.3,0,1,0,0,0)'} for mock"/>
  <arg name="mocap_rate" default="0" doc="highest publish rate of the mocap node (Hz); 0: every frame of the system"/>
  <arg name="hand_relay" default="false" doc="true: the hand pose comes from Unity (/dandelion/hand), relayed to /vicon/hand/hand"/>
  <arg name="haptics" default="true" doc="run the haptics node"/>
  <arg name="bridge" default="true" doc="run the Unity bridge"/>
  <arg name="bridge_address" default="0.0.0.0" doc="address the bridge listens on (Unity connects to ws://host:bridge_port)"/>
  <arg name="bridge_port" default="9090"/>
  <arg name="bridge_impl" default="unity_bridge" doc="unity_bridge | rosbridge (rosbridge_suite, if installed)"/>
  <arg name="bridge_cpu_affinity" default="auto" doc="CPUs the bridge runs on: auto (one, the last), e.g. 3 or 2,3, or off (any)"/>
  <arg name="bridge_tcp_endpoint_port" default="0" doc="also serve Unity's ROS-TCP-Connector on this port (e.g. 10000); 0 = off"/>
  <arg name="bridge_max_inbound_rate_hz" default="2000" doc="per client: most messages a second the bridge reads on average (TCP slows a faster one, nothing dropped); 0 = no bound"/>
  <arg name="bag" default="true" doc="record the contract topics with rosbag"/>
  <arg name="bag_dir" default="$(env HOME)/.ros" doc="directory of the bags (must exist)"/>
  <arg name="headless" default="true" doc="false: RViz with config/dandelion.rviz"/>
  <arg name="takeoff_height_m" default="0.5"/>
  <arg name="machine_address" default="localhost" doc="host of the crazyflie node (the one with the Crazyradios)"/>
  <arg name="machine_user" default="$(optenv USER root)"/>
  <arg name="env_loader" default="$(find dandelion)/../../devel/env.sh" doc="env script on that host (and on every radio host)"/>
  <arg name="n_radios" default="1" doc="1: one crazyflie node for every drone; 2..4: one per radio (= distinct channels in crazyflies.yaml)"/>
  <arg name="radio0_host" default="$(arg machine_address)" doc="host of radio 0's crazyflie node"/>
  <arg name="radio1_host" default="$(arg machine_address)" doc="host of radio 1's crazyflie node (n_radios >= 2)"/>
  <arg name="radio2_host" default="$(arg machine_address)"/>
  <arg name="radio3_host" default="$(arg machine_address)"/>
  <arg name="hands" default="1" doc="1: config/hands.yaml | 2: config/hands_2.yaml (right and left)"/>
  <arg name="hands_yaml" default="$(eval find('dandelion') + ('/config/hands.yaml' if int(hands) == 1 else '/config/hands_%d.yaml' % int(hands)))"
       doc="the hands (~hands_yaml of the swarm, haptics and hand relay nodes)"/>

  <machine name="radio" address="$(arg machine_address)" user="$(arg machine_user)"
           env-loader="$(arg env_loader)" default="never"/>
  <machine if="$(eval int(n_radios) &gt; 1)" name="radio0" address="$(arg radio0_host)" user="$(arg machine_user)"
           env-loader="$(arg env_loader)" default="never"/>
  <machine if="$(eval int(n_radios) &gt; 1)" name="radio1" address="$(arg radio1_host)" user="$(arg machine_user)"
           env-loader="$(arg env_loader)" default="never"/>
  <machine if="$(eval int(n_radios) &gt; 2)" name="radio2" address="$(arg radio2_host)" user="$(arg machine_user)"
           env-loader="$(arg env_loader)" default="never"/>
  <machine if="$(eval int(n_radios) &gt; 3)" name="radio3" address="$(arg radio3_host)" user="$(arg machine_user)"
           env-loader="$(arg env_loader)" default="never"/>

  <include file="$(find dandelion)/launch/radios.launch">
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="machine0" value="$(eval 'radio0' if int(n_radios) &gt; 1 else 'radio')"/>
    <arg name="machine1" value="radio1"/>
    <arg name="machine2" value="radio2"/>
    <arg name="machine3" value="radio3"/>
  </include>

  <include file="$(find dandelion)/launch/swarm.launch">
    <arg name="topology" value="$(arg topology)"/>
    <arg name="setpoint_mode" value="$(arg setpoint_mode)"/>
    <arg name="tracking" value="$(arg tracking)"/>
    <arg name="loop_trigger" value="$(arg loop_trigger)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="swarm_yaml" value="$(arg swarm_yaml)"/>
    <!-- the default hand's file means the same as none: only another one is passed -->
    <arg name="hands_yaml" value="$(eval '' if hands_yaml == find('dandelion') + '/config/hands.yaml' else hands_yaml)"/>
  </include>

  <node if="$(eval mocap != 'vicon_bridge')" pkg="dandelion" type="mocap" name="mocap" output="screen" required="true">
    <param name="type" value="$(arg mocap)"/>
    <param name="hostname" value="$(arg mocap_host)"/>
    <param name="options" type="yaml" value="$(arg mocap_options)"/>
    <param name="rate" value="$(arg mocap_rate)"/>
  </node>

  <node if="$(arg hand_relay)" pkg="dandelion" type="hand_relay" name="hand_relay" output="screen">
    <param name="hands_yaml" value="$(arg hands_yaml)"/>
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
        args="-o $(arg bag_dir)/dandelion_session -e '/vicon/.*|/dandelion/.*|/cf[0-9]+/(cmd_full_state|health|vibration)'"/>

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
