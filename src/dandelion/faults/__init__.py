"""The headless fault campaign: random interactions with random faults against the swarm core, the drone
model and the firmware's watchdog rules, with the safety invariants checked every tick (docs/safety.md).

``python -m dandelion.faults campaign --sessions N --seed S --out DIR``; ``... replay --seed S --index K``.
"""
