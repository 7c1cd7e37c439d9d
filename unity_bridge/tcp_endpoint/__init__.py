"""Unity Robotics Hub's ROS-TCP-Connector protocol (ROS 1, v0.7), served beside the websocket on the same
rospy adapter: ``frames.py`` (the wire format, no I/O), ``endpoint.py`` (system commands, per-connection
state; no I/O, no rospy), ``server.py`` (the asyncio TCP server). See docs/bridge.md "ROS-TCP-Connector"."""
