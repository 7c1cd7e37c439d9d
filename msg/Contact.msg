# A contact event from Unity: the hand begins or ends touching a virtual surface.
# (docs/haptics.md "The pattern model") The surface selects the texture through config/haptics.yaml; the direction
# selects the finger order. An empty direction means "take it from hand_velocity".
uint8 BEGIN=0
uint8 END=1

Header header
uint8 event                           # BEGIN or END
string surface                        # surface name or numeric id as text, mapped in haptics.yaml
string direction                      # forward | backward | right | left | "" (derive from velocity)
geometry_msgs/Vector3 hand_velocity   # m/s, world frame; used when direction is ""
string[] fingers                      # fingers in contact; empty = all fingers
string hand                           # the touching hand (config/hands.yaml name); "" = the default (first) hand
float32 time_to_contact_s             # BEGIN only: > 0 = a prediction, the contact will happen this long after
                                      # the message is received; 0 = it is happening now (a real BEGIN, which
                                      # also corrects an earlier prediction of the same pattern)
