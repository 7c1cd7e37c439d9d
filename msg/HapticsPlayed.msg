# What the haptics node played for one contact (on /dandelion/haptics/played).
# Onsets are seconds after header.stamp (the time the contact was received).
Header header
string pattern                        # two letters: texture + direction, e.g. "RF"; "" if refused
string surface
string texture                        # soft | elastic | rigid | ...
string direction                      # forward backward right left none
float32 freq_hz
string actuator_mode                  # modified | firmware | gated (several, comma-separated, if the drones differ)
string hand                           # the hand whose drones played it (config/hands.yaml name; the default
                                      # hand's for a Contact with hand ""); an unknown hand: as the Contact sent it
string[] fingers
string[] drones
float64[] planned_onset_s
float64[] sent_onset_s               # s after header.stamp; -1 = cancelled before it was sent
