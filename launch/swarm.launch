<launch>
  <!-- The swarm node alone (state machine + controllers), as sim.launch and lab.launch start it.
       Parameters: config/swarm.yaml into the node's private namespace, validated once at start. -->
  <arg name="topology" default="star" doc="follow controller: star | ring | tree | apf | rigid | a graph in swarm.yaml"/>
  <arg name="n_drones" default="0" doc="use the first n drones of crazyflies.yaml (0: all)"/>
  <arg name="crazyflies_yaml" default="$(find dandelion)/config/crazyflies.yaml"/>
  <arg name="swarm_yaml" default="$(find dandelion)/config/swarm.yaml"/>
  <arg name="setpoint_mode" default="full_state" doc="position | full_state"/>
  <arg name="tracking" default="feedforward" doc="feedforward | paper | steady (follow.tracking, docs/control.md)"/>
  <arg name="loop_trigger" default="hand" doc="hand | timer (follow.loop_trigger, docs/control.md)"/>
  <arg name="mocap_timeout_s" default="" doc="override swarm.yaml's mocap.timeout_s (sim on a loaded host: 0.5)"/>
  <arg name="hands_yaml" default="" doc="config/hands.yaml or config/hands_2.yaml (a session per hand); empty: the one default hand, tracked as swarm.yaml's hand_subject"/>
  <node pkg="dandelion" type="swarm" name="swarm" output="screen" required="true">
    <rosparam file="$(arg swarm_yaml)" command="load"/>
    <param name="topology" value="$(arg topology)"/>
    <param name="follow/setpoint_mode" value="$(arg setpoint_mode)"/>
    <param name="follow/tracking" value="$(arg tracking)"/>
    <param name="follow/loop_trigger" value="$(arg loop_trigger)"/>
    <param name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <param name="n_drones" value="$(arg n_drones)" type="int"/>
    <param if="$(eval hands_yaml != '')" name="hands_yaml" value="$(arg hands_yaml)"/>
    <param if="$(eval mocap_timeout_s != '')" name="mocap/timeout_s" value="$(arg mocap_timeout_s)" type="double"/>
  </node>
</launch>
