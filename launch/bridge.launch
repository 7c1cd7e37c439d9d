<launch>
  <!-- unity_bridge: the rosbridge v2 server Unity (ROS#), roslibjs and roslibpy connect to
       (ws://<address>:<port>). Included by sim.launch and lab.launch; see docs/bridge.md.
       The lab launch sets `address` to the interface Unity reaches (or 0.0.0.0 for all). -->
  <arg name="address" default="127.0.0.1"/>
  <arg name="port" default="9090"/>
  <arg name="token" default=""/>                  <!-- shared secret; "" = no authentication -->
  <arg name="topics_glob" default=""/>            <!-- e.g. "['/dandelion/*', '/vicon/*']"; "" = all -->
  <arg name="services_glob" default=""/>
  <arg name="params_glob" default=""/>
  <arg name="max_clients" default="32"/>
  <arg name="max_frame_bytes" default="10000000"/>
  <arg name="client_service_timeout_s" default="10.0"/>
  <arg name="service_call_timeout_s" default="10.0"/>
  <arg name="client_count_topic" default="/client_count"/>
  <arg name="tcp_quickack" default="true"/>       <!-- ACK at once: clients with Nagle on (ROS#, roslibpy) -->
  <arg name="direct_write" default="true"/>       <!-- an idle client's frame goes out from rospy's thread -->
  <arg name="direct_read" default="true"/>        <!-- a client's message is handled as it is read -->
  <!-- per client: at most this many messages a second on average (burst: back to back); faster, its socket is
       read less often and TCP slows it down, nothing is dropped; 0 = no bound -->
  <arg name="max_inbound_rate_hz" default="2000"/>
  <arg name="inbound_burst" default="200"/>
  <!-- a new topic's messages of its first seconds are replayed to each ROS subscriber that connects
       within them (what a client publishes at once after advertising arrives); 0 = off -->
  <arg name="replay_window_s" default="1.0"/>
  <!-- CPUs the bridge runs on: auto = one (the last this machine allows), e.g. "3" or "2,3", off = any -->
  <arg name="cpu_affinity" default="auto"/>
  <!-- Unity's ROS-TCP-Connector (Unity Robotics Hub) on this TCP port as well, e.g. 10000 (its default); 0 = off.
       Same address, allow-lists and size limits as the websocket; no token (the connector cannot send one). -->
  <arg name="tcp_endpoint_port" default="0"/>
  <arg name="node_name" default="unity_bridge"/>
  <!-- impl: unity_bridge (this package) or rosbridge (rosbridge_suite's rosbridge_websocket + rosapi, where a
       lab has it installed; it gets address, port and the allow-lists; the other options are ours only). -->
  <arg name="impl" default="unity_bridge" doc="unity_bridge | rosbridge"/>
  <!-- Anything else stops the launch naming the problem (an undefined arg of that name is the error). -->
  <arg name="_impl_ok" value="$(eval impl in ('unity_bridge', 'rosbridge') or impl_must_be_unity_bridge_or_rosbridge)"/>
  <arg name="output" default="screen"/>

  <node if="$(eval impl == 'unity_bridge')" pkg="dandelion" type="unity_bridge" name="$(arg node_name)"
        output="$(arg output)" required="false">
    <param name="address" value="$(arg address)"/>
    <param name="port" value="$(arg port)"/>
    <param name="token" value="$(arg token)" type="str"/>
    <param name="topics_glob" value="$(arg topics_glob)" type="str"/>
    <param name="services_glob" value="$(arg services_glob)" type="str"/>
    <param name="params_glob" value="$(arg params_glob)" type="str"/>
    <param name="max_clients" value="$(arg max_clients)"/>
    <param name="max_frame_bytes" value="$(arg max_frame_bytes)"/>
    <param name="client_service_timeout_s" value="$(arg client_service_timeout_s)"/>
    <param name="service_call_timeout_s" value="$(arg service_call_timeout_s)"/>
    <param name="client_count_topic" value="$(arg client_count_topic)" type="str"/>
    <param name="tcp_quickack" value="$(arg tcp_quickack)"/>
    <param name="direct_write" value="$(arg direct_write)"/>
    <param name="direct_read" value="$(arg direct_read)"/>
    <param name="max_inbound_rate_hz" value="$(arg max_inbound_rate_hz)" type="double"/>
    <param name="inbound_burst" value="$(arg inbound_burst)" type="int"/>
    <param name="replay_window_s" value="$(arg replay_window_s)"/>
    <param name="cpu_affinity" value="$(arg cpu_affinity)" type="str"/>
    <param name="tcp_endpoint_port" value="$(arg tcp_endpoint_port)" type="int"/>
  </node>

  <include if="$(eval impl == 'rosbridge')" file="$(find rosbridge_server)/launch/rosbridge_websocket.launch">
    <arg name="address" value="$(arg address)"/>
    <arg name="port" value="$(arg port)"/>
    <arg name="topics_glob" value="$(arg topics_glob)"/>
    <arg name="services_glob" value="$(arg services_glob)"/>
    <arg name="params_glob" value="$(arg params_glob)"/>
  </include>
</launch>
