<launch>
  <!-- One radio's processes (included by launch/radios.launch, once per radio): the crazyflie node serving the
       drones of radio `radio` (crazyflies.yaml: drones sharing a channel share a radio, numbered 0, 1, ... by
       first appearance), and with sim:=true the software Crazyflies of the same drones in their own process.
       radio:="" serves every drone from one process, named as before the radios were split: crazyflie and
       sim_crazyflies; radio k is crazyflie_radio<k> and sim_crazyflies_radio<k> (contract.crazyflie_node_name,
       contract.sim_node_name). docs/driver.md "One process per radio". -->
  <arg name="radio" default="" doc="the radio this process serves; empty: every drone"/>
  <arg name="n_radios" default="1" doc="how many per-radio processes the launch starts (checked against the file)"/>
  <arg name="crazyflies_yaml" default="$(find dandelion)/config/crazyflies.yaml"/>
  <arg name="machine" default="" doc="the machine (a &lt;machine&gt; name) the crazyflie node runs on; empty: here"/>
  <arg name="sim" default="false" doc="true: software Crazyflies over udp:// in a process of this radio"/>
  <arg name="base_port" default="19850" doc="sim: first UDP port (base_port + index in the file); 0: free ports"/>
  <arg name="firmware" default="dandelion" doc="sim: dandelion | stock"/>
  <arg name="mocap_noise_m" default="0.001"/>
  <arg name="takeoff_height_m" default="0.5"/>
  <arg name="vibration_actuator" default="auto"/>
  <arg name="required" default="true" doc="false: the launch goes on when this radio's processes die (tests)"/>
  <arg name="suffix" value="$(eval '' if radio == '' else '_radio' + str(radio))"/>

  <!-- clear_params: ~uris left on the master by an earlier run must not point the crazyflie node at old ports. -->
  <node if="$(arg sim)" pkg="dandelion" type="sim_crazyflies" name="sim_crazyflies$(arg suffix)" output="screen"
        required="$(arg required)" clear_params="true">
    <param name="config" value="$(arg crazyflies_yaml)"/>
    <param name="base_port" value="$(arg base_port)"/>
    <param name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <param name="firmware" value="$(arg firmware)"/>
    <param if="$(eval radio != '')" name="radio" value="$(arg radio)" type="int"/>
    <param if="$(eval radio != '')" name="n_radios" value="$(arg n_radios)" type="int"/>
  </node>

  <node machine="$(arg machine)" pkg="dandelion" type="crazyflie" name="crazyflie$(arg suffix)" output="screen"
        required="$(arg required)">
    <param name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <param if="$(eval radio != '')" name="radio" value="$(arg radio)" type="int"/>
    <param if="$(eval radio != '')" name="n_radios" value="$(arg n_radios)" type="int"/>
    <param if="$(arg sim)" name="uri_template" value="udp://127.0.0.1:{port}"/>
    <param if="$(arg sim)" name="base_port" value="$(arg base_port)"/>
    <!-- Connect where the sim really listens: it sets ~uris once bound (with base_port:=0, on free ports). -->
    <param if="$(arg sim)" name="uris_from" value="/sim_crazyflies$(arg suffix)"/>
    <param name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <param name="vibration_actuator" value="$(arg vibration_actuator)"/>
  </node>
</launch>
