# 10 software Crazyflies for sim.launch n_drones:=10 hands:=2 (config/hands_2.yaml): five fingertips per hand.
# Crazyswarm keys + finger + hand; udp:// URIs come from the launch's uri_template. Each hand's drones share a
# channel, hence a radio (right: channel 80 = radio 0, left: channel 90 = radio 1), one crazyflie node each.
# Two lines along y, 0.3 m apart, on the floor at x = 0: the right hand's at y < 0, the left hand's at y > 0.
crazyflies:
  - id: 1
    channel: 80
    initialPosition: [0.0, -0.15, 0.0]
    type: default
    finger: thumb
    hand: right
  - id: 2
    channel: 80
    initialPosition: [0.0, -0.45, 0.0]
    type: default
    finger: index
    hand: right
  - id: 3
    channel: 80
    initialPosition: [0.0, -0.75, 0.0]
    type: default
    finger: middle
    hand: right
  - id: 4
    channel: 80
    initialPosition: [0.0, -1.05, 0.0]
    type: default
    finger: ring
    hand: right
  - id: 5
    channel: 80
    initialPosition: [0.0, -1.35, 0.0]
    type: default
    finger: little
    hand: right
  - id: 6
    channel: 90
    initialPosition: [0.0, 0.15, 0.0]
    type: default
    finger: thumb
    hand: left
  - id: 7
    channel: 90
    initialPosition: [0.0, 0.45, 0.0]
    type: default
    finger: index
    hand: left
  - id: 8
    channel: 90
    initialPosition: [0.0, 0.75, 0.0]
    type: default
    finger: middle
    hand: left
  - id: 9
    channel: 90
    initialPosition: [0.0, 1.05, 0.0]
    type: default
    finger: ring
    hand: left
  - id: 10
    channel: 90
    initialPosition: [0.0, 1.35, 0.0]
    type: default
    finger: little
    hand: left
