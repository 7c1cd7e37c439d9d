# Haptic patterns of DandelionTouch (docs/haptics.md "The pattern model"). Data, not code: loaded and
# validated once by dandelion.haptics.load_config; an unknown key or texture is an error naming it.
#
# A pattern = texture (vibration frequency) x direction (finger order). Each finger's onset is its rank
# along the direction times the texture's delay_s; fingers with equal projections (within
# tie_tolerance_m) start together. The sweep repeats while the contact lasts (repeat: true) with period
# (ranks - 1) * delay_s + pulse_s + gap_s, and stops at once on END (or after max_contact_s).

textures:
  # freq_hz from the paper (Table III). Delays, pulses and gaps are ours (the paper does not give them):
  # longer at 3.3 Hz, where the paper found direction hardest to recognise; a pulse lasts two periods
  # at 3.3 Hz, at least three at 8 Hz.
  soft:    {freq_hz: 3.3,   delay_s: 0.30, pulse_s: 0.60, gap_s: 0.40, repeat: true}
  elastic: {freq_hz: 8.0,   delay_s: 0.20, pulse_s: 0.40, gap_s: 0.30, repeat: true}
  rigid:   {freq_hz: 100.0, delay_s: 0.15, pulse_s: 0.30, gap_s: 0.30, repeat: true}

# Unit vectors in the hand frame: +x from the wrist toward the fingertips, +y to the hand's left.
directions:
  forward:  [1.0, 0.0, 0.0]
  backward: [-1.0, 0.0, 0.0]
  right:    [0.0, -1.0, 0.0]
  left:     [0.0, 1.0, 0.0]

# Fingertips in the hand frame (m), right hand, palm down; the drone (Crazyswarm name) whose motor each
# finger wears. The haptics node's ~finger_drones param or config/crazyflies.yaml's `finger` key
# (~crazyflies_yaml) can re-map drones. Any number of fingers.
fingers:
  - {name: index,  position_m: [0.090,  0.020, 0.0], drone: cf1}
  - {name: middle, position_m: [0.100,  0.000, 0.0], drone: cf2}
  - {name: ring,   position_m: [0.090, -0.020, 0.0], drone: cf3}

# More places on the same right hand (same frame), served by no drone unless crazyflies.yaml says so: a drone
# there with `finger: thumb` (and `hand:`) serves it (five-finger hands: config/hands_2.yaml,
# config/sim/crazyflies_10.yaml). A left hand (hands.yaml `side: left`) uses every position mirrored in y.
extra_fingers:
  - {name: thumb,  position_m: [0.040,  0.060,  0.000]}
  - {name: little, position_m: [0.070, -0.040,  0.000]}
  - {name: palm,   position_m: [0.020,  0.000, -0.020]}

# Unity surface names or numeric ids (as text) -> texture. Texture names map to themselves.
surfaces:
  "0": soft
  "1": elastic
  "2": rigid
  sponge: soft
  pillow: soft
  rubber: elastic
  balloon: elastic
  wood: rigid
  metal: rigid
  table: rigid

# A contact with direction "" takes it from the hand velocity: the dominant horizontal axis in the hand
# frame; a component below this means "none" (all fingers together).
direction_from_velocity:
  threshold_m_s: 0.05

tie_tolerance_m: 0.002
max_contact_s: 10.0     # a contact whose END never comes stops repeating after this long

actuator:
  # Below this the buzzer deck cannot render the frequency (crtp.md: prescaler 329500/f, 16 bit) and
  # the crazyflie node gates effect 12 on and off from the host. Reported as actuator_mode.
  firmware_min_freq_hz: 5.0
