# dandelion's drones, in Crazyswarm's crazyflies.yaml format (id, channel, initialPosition, type),
# plus two dandelion keys per drone:
#   finger  the fingertip this drone serves (docs/haptics.md; matches config/haptics.yaml's fingers)
#   uri     optional cflib URI; without it the URI is built from uri_template below.
# Top-level optional keys:
#   uri_template  default Crazyswarm's "radio://0/{channel}/2M/E7E7E7E7{id:02X}".
#                 Fields: {id} {channel} {index} (0-based position in this list) {port} (base_port + index).
#                 The simulation launch overrides it with "udp://127.0.0.1:{port}".
#   base_port     first UDP port of the software Crazyflies (default 19850, cflib's UDP scan range).
crazyflies:
  - id: 1
    channel: 80
    initialPosition: [0.0, 0.3, 0.0]
    type: default
    finger: index
  - id: 2
    channel: 80
    initialPosition: [0.0, 0.0, 0.0]
    type: default
    finger: middle
  - id: 3
    channel: 80
    initialPosition: [0.0, -0.3, 0.0]
    type: default
    finger: ring
