# Vibromotor types for the software Crazyflies (src/dandelion/sim/vibromotor.py; docs/haptics.md "The vibromotor").
# Times are the datasheet's step response: rise_time_s rest -> 90 % of rated speed at rated voltage,
# stop_time_s rated -> 10 % once the drive is removed. felt_threshold: the fraction of rated speed at which
# the fingertip is taken to feel the motor start / stop (/sim/felt).
default: pmd_305_000
felt_threshold: 0.5
types:
  pmd_305_000:
    part: "Precision Microdrives 305-000, 5 mm ERM (Precision Haptic range)"
    rated_voltage_v: 1.3        # datasheet
    max_voltage_v: 1.7          # datasheet maximum operating voltage: the overdrive limit
    rated_amplitude_g: 0.4      # datasheet step response: peak 0.4 G at rated voltage
    rise_time_s: 0.180          # datasheet step response: peak amplitude after ~180 ms (taken as the 90 % point)
    stop_time_s: 0.200          # NOT from the datasheet text: estimate, coast-down a little slower than spin-up
    rated_speed_rpm: 12000      # NOT from the datasheet text: typical of 4-6 mm cylinder ERMs
