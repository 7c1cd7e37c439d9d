"""dandelion.haptics: the pattern model (data from config/haptics.yaml), the direction rule, the player
(deadline scheduling on an injected monotonic clock) and the actuator interface. Pure: no rospy."""
from dandelion.haptics.model import (MOVING_DIRECTIONS, PATTERN_NAMES, Direction, Finger, FingerOnset,
                                     HapticsConfig, Pattern, PatternPlan, Refused, ServedFinger, Texture,
                                     TextureParams, load_config, parse_config, plan_pattern,
                                     served_from_crazyflies)
from dandelion.haptics.direction import direction_from_velocity, world_to_hand
from dandelion.haptics.player import (Actuator, OnsetRecord, PlayedReport, Player, RecordingActuator,
                                      onset_error_stats)
from dandelion.haptics.renderer import HapticRenderer, resolve_contact
from dandelion.haptics.hands import HandRouter, hand_configs, mirrored
