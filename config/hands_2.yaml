# Two hands, five fingertips each (sim.launch hands:=2, with config/sim/crazyflies_10.yaml). Keys: config/hands.yaml.
hands:
  - name: right
    mocap_subject: hand
    side: right
    fingers: [thumb, index, middle, ring, little]
  - name: left
    mocap_subject: hand_left
    side: left
    fingers: [thumb, index, middle, ring, little]
