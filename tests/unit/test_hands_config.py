"""Hands as data: config/hands.yaml, the default hand, and drones assigned to (hand, finger)."""
import os

import pytest

from dandelion.config import ConfigError
from dandelion.drivers.config import load_crazyflies
from dandelion.hands import ONE_HAND, check_drones, load_hands, parse_hands
from dandelion.ros import contract

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CFG = os.path.join(ROOT, "config")


def _swarm(drones):
    return load_crazyflies("crazyflies.yaml", data={"crazyflies": drones})


def test_the_shipped_hands_files_load():
    one = load_hands(os.path.join(CFG, "hands.yaml"))
    assert one.names == ("right",) and one.default.mocap_subject == "hand"
    two = load_hands(os.path.join(CFG, "hands_2.yaml"))
    assert two.names == ("right", "left")
    assert [h.side for h in two.hands] == ["right", "left"]
    assert two.get("left").fingers == ("thumb", "index", "middle", "ring", "little")


def test_no_file_means_one_default_hand_with_the_one_hand_topics():
    hands = load_hands("")
    assert hands is ONE_HAND and hands.resolve("") == "right"
    assert contract.hand_topics(hands.default, True) == ("/vicon/hand/hand", contract.HAND_POSE, contract.PROXIMITY)


def test_other_hands_get_their_own_topics_unless_named():
    hands = parse_hands({"hands": [{"name": "right"}, {"name": "left"},
                                   {"name": "extra", "unity_topic": "/lab/extra_pose"}]})
    assert contract.hand_topics(hands.get("left"), False) == (
        "/vicon/hand_left/hand_left", "/dandelion/left/hand", "/dandelion/left/proximity")
    assert contract.hand_topics(hands.get("extra"), False)[1] == "/lab/extra_pose"


@pytest.mark.parametrize("data, key", [
    ({"hands": []}, "hands"),
    ({"hands": [{"mocap_subject": "h"}]}, "hands[0].name"),
    ({"hands": [{"name": "a/b"}]}, "hands[0].name"),
    ({"hands": [{"name": "r"}, {"name": "r"}]}, "hands[1].name"),
    ({"hands": [{"name": "r", "mocap_subject": "s"}, {"name": "l", "mocap_subject": "s"}]}, "hands[1].mocap_subject"),
    ({"hands": [{"name": "r", "side": "up"}]}, "hands[0].side"),
    ({"hands": [{"name": "r", "fingers": ["index", "index"]}]}, "hands[0].fingers[1]"),
    ({"hands": [{"name": "r", "unity_topic": "relative"}]}, "hands[0].unity_topic"),
    ({"hands": [{"name": "r", "colour": "red"}]}, "hands[0].colour"),
])
def test_bad_hands_are_errors_naming_the_key(data, key):
    with pytest.raises(ConfigError) as e:
        parse_hands(data, "hands.yaml")
    assert e.value.key == key and "hands.yaml" in str(e.value)


def test_drones_are_assigned_to_hands_and_checked():
    hands = load_hands(os.path.join(CFG, "hands_2.yaml"))
    swarm = _swarm([{"id": 1, "channel": 80, "initialPosition": [0, 0, 0], "finger": "index"},
                    {"id": 2, "channel": 90, "initialPosition": [1, 0, 0], "finger": "index", "hand": "left"},
                    {"id": 3, "channel": 80, "initialPosition": [2, 0, 0], "finger": "thumb", "hand": "right"}])
    check_drones(hands, swarm)
    assert hands.drones_of(swarm) == {"right": (0, 2), "left": (1,)}
    assert [c.radio for c in swarm.crazyflies] == [0, 1, 0] and swarm.radios == (0, 1)
    assert swarm.crazyflies[1].uri == "radio://1/90/2M/E7E7E7E702"
    assert swarm.on_radio(0).names == ["cf1", "cf3"]
    with pytest.raises(ConfigError, match="radio 7"):
        swarm.on_radio(7)


@pytest.mark.parametrize("drone, key, text", [
    ({"hand": "middle"}, "crazyflies[0].hand", "unknown hand 'middle'"),
    ({"finger": "palm"}, "crazyflies[0].finger", "no finger 'palm'"),
])
def test_bad_drone_assignments_name_the_drone(drone, key, text):
    hands = load_hands(os.path.join(CFG, "hands_2.yaml"))
    d = {"id": 1, "channel": 80, "initialPosition": [0, 0, 0], "finger": "index", **drone}
    with pytest.raises(ConfigError) as e:
        check_drones(hands, _swarm([d]))
    assert e.value.key == key and text in str(e.value)


def test_a_finger_served_twice_is_an_error_however_its_hand_is_spelled():
    hands = load_hands(os.path.join(CFG, "hands_2.yaml"))
    d = {"id": 1, "channel": 80, "initialPosition": [0, 0, 0], "finger": "index"}
    check_drones(hands, _swarm([d, {**d, "id": 2, "hand": "left"}]))     # one finger of each hand: two drones
    # "" and "right" are the same (default) hand: the parser cannot know, the hands check does.
    for twin in ({**d, "id": 2, "hand": "right"}, {**d, "id": 2}):
        with pytest.raises(ConfigError, match=r"crazyflies\[1\]\.finger: finger 'index' of hand 'right' is "
                                              r"served by two drones \(also cf1\)"):
            check_drones(hands, _swarm([d, twin]))


def test_every_shipped_drone_file_fits_its_hands():
    two = load_hands(os.path.join(CFG, "hands_2.yaml"))
    for f in sorted(os.listdir(os.path.join(CFG, "sim"))) + ["../crazyflies.yaml"]:
        swarm = load_crazyflies(os.path.join(CFG, "sim", f))
        if any(c.hand for c in swarm.crazyflies):
            check_drones(two, swarm)
            assert {k: len(v) for k, v in two.drones_of(swarm).items()} == {"right": 5, "left": 5}
            assert swarm.radios == (0, 1)
        else:
            check_drones(ONE_HAND, swarm)
            assert set(ONE_HAND.drones_of(swarm)) == {"right"}
