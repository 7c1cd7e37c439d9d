# tests/ros/radios.test: four software Crazyflies on two channels, hence two radios (80 = radio 0: cf1, cf2;
# 90 = radio 1: cf3, cf4), each radio served by its own crazyflie node and sim process.
crazyflies:
  - {id: 1, channel: 80, initialPosition: [0.0, 0.45, 0.0], type: default, finger: index}
  - {id: 2, channel: 80, initialPosition: [0.0, 0.15, 0.0], type: default, finger: middle}
  - {id: 3, channel: 90, initialPosition: [0.0, -0.15, 0.0], type: default, finger: ring}
  - {id: 4, channel: 90, initialPosition: [0.0, -0.45, 0.0], type: default, finger: little}
