# Haptics node -> crazyflie node, per drone (on /cf<id>/vibration): switch the vibromotor.
# The driver sets the buzzer deck's sound.effect/sound.freq directly where the firmware can render
# freq_hz, and gates effect 12 on and off from the host below that (docs/crtp.md "The buzzer deck").
Header header                         # stamp: when the haptics node sent the command
bool on
float32 freq_hz                       # vibration (square-wave) frequency while on
float32 duration_s                    # > 0: switch off by itself after this long; 0: until the next command
