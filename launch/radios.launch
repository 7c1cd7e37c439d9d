<launch>
  <!-- The radio side, as sim.launch and lab.launch start it: n_radios:=1 one crazyflie node (and with sim:=true
       one sim_crazyflies) for every drone; n_radios:=N (2..4) one process per radio, so a slow or dead link on
       one radio never delays another: crazyflie_radio<k> (and sim_crazyflies_radio<k>), k = 0..N-1, radio k
       being the k-th distinct channel of crazyflies.yaml. roslaunch has no loops: one include per radio.
       docs/driver.md "One process per radio". -->
  <arg name="n_radios" default="1" doc="1: one process for every drone; 2..4: one per radio (must be the file's count)"/>
  <arg name="crazyflies_yaml" default="$(find dandelion)/config/crazyflies.yaml"/>
  <arg name="sim" default="false"/>
  <arg name="base_port" default="19850"/>
  <arg name="firmware" default="dandelion"/>
  <arg name="mocap_noise_m" default="0.001"/>
  <arg name="takeoff_height_m" default="0.5"/>
  <arg name="vibration_actuator" default="auto"/>
  <arg name="required" default="true" doc="false: the launch goes on when a radio's processes die (tests)"/>
  <arg name="machine0" default="" doc="machine of radio 0's crazyflie node (or of the only one); empty: here"/>
  <arg name="machine1" default=""/>
  <arg name="machine2" default=""/>
  <arg name="machine3" default=""/>
  <!-- Anything else stops the launch naming the problem (an undefined arg of that name is the error). -->
  <arg name="_n_radios_ok" value="$(eval 1 &lt;= int(n_radios) &lt;= 4 or n_radios_must_be_1_to_4)"/>

  <include file="$(find dandelion)/launch/crazyflie_radio.launch">
    <arg name="radio" value="$(eval 0 if int(n_radios) &gt; 1 else '')"/>
    <arg name="machine" value="$(arg machine0)"/>
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="sim" value="$(arg sim)"/>
    <arg name="base_port" value="$(arg base_port)"/>
    <arg name="firmware" value="$(arg firmware)"/>
    <arg name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="vibration_actuator" value="$(arg vibration_actuator)"/>
    <arg name="required" value="$(arg required)"/>
  </include>
  <include if="$(eval int(n_radios) &gt;= 2)" file="$(find dandelion)/launch/crazyflie_radio.launch">
    <arg name="radio" value="1"/>
    <arg name="machine" value="$(arg machine1)"/>
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="sim" value="$(arg sim)"/>
    <arg name="base_port" value="$(arg base_port)"/>
    <arg name="firmware" value="$(arg firmware)"/>
    <arg name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="vibration_actuator" value="$(arg vibration_actuator)"/>
    <arg name="required" value="$(arg required)"/>
  </include>
  <include if="$(eval int(n_radios) &gt;= 3)" file="$(find dandelion)/launch/crazyflie_radio.launch">
    <arg name="radio" value="2"/>
    <arg name="machine" value="$(arg machine2)"/>
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="sim" value="$(arg sim)"/>
    <arg name="base_port" value="$(arg base_port)"/>
    <arg name="firmware" value="$(arg firmware)"/>
    <arg name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="vibration_actuator" value="$(arg vibration_actuator)"/>
    <arg name="required" value="$(arg required)"/>
  </include>
  <include if="$(eval int(n_radios) &gt;= 4)" file="$(find dandelion)/launch/crazyflie_radio.launch">
    <arg name="radio" value="3"/>
    <arg name="machine" value="$(arg machine3)"/>
    <arg name="n_radios" value="$(arg n_radios)"/>
    <arg name="crazyflies_yaml" value="$(arg crazyflies_yaml)"/>
    <arg name="sim" value="$(arg sim)"/>
    <arg name="base_port" value="$(arg base_port)"/>
    <arg name="firmware" value="$(arg firmware)"/>
    <arg name="mocap_noise_m" value="$(arg mocap_noise_m)"/>
    <arg name="takeoff_height_m" value="$(arg takeoff_height_m)"/>
    <arg name="vibration_actuator" value="$(arg vibration_actuator)"/>
    <arg name="required" value="$(arg required)"/>
  </include>
</launch>
