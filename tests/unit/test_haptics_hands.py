"""Contacts per hand (docs/haptics.md "Hands"): the (hand, finger) -> drone map from crazyflies.yaml and
hands.yaml, the left hand's mirrored positions, and the routing of contacts to their hand's drones, executed in
stepped time on a fake clock."""
import os

import pytest

from dandelion.config import ConfigError, load_yaml
from dandelion.hands import ONE_HAND, load_hands, parse_hands
from dandelion.haptics import (HandRouter, HapticRenderer, Player, RecordingActuator, ServedFinger, hand_configs,
                               load_config, mirrored, served_from_crazyflies)

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
CONFIG = os.path.join(ROOT, "config", "haptics.yaml")
HANDS_2 = os.path.join(ROOT, "config", "hands_2.yaml")
CF_10 = os.path.join(ROOT, "config", "sim", "crazyflies_10.yaml")
CF_3 = os.path.join(ROOT, "config", "crazyflies.yaml")
RIGHT_DRONES = ("cf1", "cf2", "cf3", "cf4", "cf5")
LEFT_DRONES = ("cf6", "cf7", "cf8", "cf9", "cf10")


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def two_hands():
    return load_hands(HANDS_2)


@pytest.fixture(scope="module")
def configs10(cfg, two_hands):
    return hand_configs(cfg, two_hands, served_from_crazyflies(load_yaml(CF_10), CF_10), CF_10)


def make_rig(configs, hands):
    """One Player per hand on a shared fake clock and a shared recording actuator (as the node runs them)."""
    clock = FakeClock()
    act = RecordingActuator(clock)
    reports = []
    renderers = {name: HapticRenderer(c, Player(act, clock, on_played=reports.append))
                 for name, c in configs.items()}
    return clock, act, HandRouter(hands, renderers), reports


def advance(clock, router, until):
    """Step the fake clock like a perfect scheduler, over every hand's player."""
    players = [r.player for r in router.renderers.values()]
    while True:
        due = [d for d in (p.next_due() for p in players) if d is not None and d <= until]
        if not due:
            clock.t = until
            for p in players:
                p.run_due()
            return
        clock.t = max(clock.t, min(due))
        for p in players:
            p.run_due()


def onset_order(act, since_t, drones):
    """The drones in the order of their first switch-on at or after since_t (ties in drone order)."""
    first = {}
    for c in act.commands:
        if c.on and c.t_s >= since_t and c.drone in drones and c.drone not in first:
            first[c.drone] = c.t_s
    return sorted(first, key=lambda d: (first[d], drones.index(d))), first


# -- the map -------------------------------------------------------------------------------------

def test_one_hand_without_crazyflies_is_the_config_itself(cfg):
    assert hand_configs(cfg, ONE_HAND) == {"right": cfg}
    assert hand_configs(cfg, ONE_HAND)["right"] is cfg
    # the shipped crazyflies.yaml maps the same three drones, in the same order
    c = hand_configs(cfg, ONE_HAND, served_from_crazyflies(load_yaml(CF_3), CF_3), CF_3)["right"]
    assert [(f.name, f.drone) for f in c.fingers] == [("index", "cf1"), ("middle", "cf2"), ("ring", "cf3")]
    assert c.fingers == cfg.fingers


def test_shipped_config_places_thumb_little_and_palm_without_drones(cfg):
    assert [f.name for f in cfg.extra_fingers] == ["thumb", "little", "palm"]
    assert all(f.drone == "" for f in cfg.extra_fingers)
    assert cfg.finger_names == ("index", "middle", "ring")     # the one-hand default is unchanged
    thumb, little = cfg.position_m("thumb"), cfg.position_m("little")
    assert thumb[1] > cfg.position_m("index")[1] and little[1] < cfg.position_m("ring")[1]   # right hand, palm down


def test_ten_drones_two_hands(configs10):
    assert set(configs10) == {"right", "left"}
    r, l = configs10["right"], configs10["left"]
    assert r.finger_names == l.finger_names == ("thumb", "index", "middle", "ring", "little")
    assert tuple(f.drone for f in r.fingers) == RIGHT_DRONES
    assert tuple(f.drone for f in l.fingers) == LEFT_DRONES
    for fr, fl in zip(r.fingers, l.fingers):            # the left hand: the right hand's positions mirrored in y
        assert fl.position_m == (fr.position_m[0], -fr.position_m[1], fr.position_m[2])
    assert l.position_m("thumb")[1] < 0 < l.position_m("little")[1]    # left thumb on the world right


def test_mirrored_twice_is_the_config(cfg):
    assert mirrored(mirrored(cfg)).fingers == cfg.fingers
    assert mirrored(mirrored(cfg)).extra_fingers == cfg.extra_fingers


def test_a_one_hand_left_setup_is_mirrored(cfg):
    left = parse_hands({"hands": [{"name": "left", "mocap_subject": "hand"}]}, "h.yaml")
    c = hand_configs(cfg, left)["left"]
    assert c.position_m("index")[1] == -cfg.position_m("index")[1]
    assert [f.drone for f in c.fingers] == ["cf1", "cf2", "cf3"]


def test_a_hand_without_drones_has_no_config(cfg, two_hands):
    assert set(hand_configs(cfg, two_hands, served_from_crazyflies(load_yaml(CF_3), CF_3), CF_3)) == {"right"}


def test_finger_drones_override_applies_to_the_default_hand(cfg, configs10, two_hands):
    served = served_from_crazyflies(load_yaml(CF_10), CF_10)
    c = hand_configs(cfg, two_hands, served, CF_10, overrides={"thumb": "cf11"})
    assert c["right"].fingers[0].drone == "cf11" and c["left"] == configs10["left"]


@pytest.mark.parametrize("served,match", [
    ([ServedFinger("middle_hand", "index", "cf1", "crazyflies[0]")],
     r"c\.yaml: crazyflies\[0\]\.hand: unknown hand 'middle_hand' \(hands in .*hands_2\.yaml: right, left\)"),
    ([ServedFinger("left", "palm", "cf1", "crazyflies[0]")],
     r"c\.yaml: crazyflies\[0\]\.finger: hand 'left' has no finger 'palm' \(fingers: thumb, index, middle"),
    ([ServedFinger("left", "index", "cf1", "crazyflies[0]"), ServedFinger("left", "index", "cf2", "crazyflies[1]")],
     r"crazyflies\[1\]\.finger: finger 'index' of hand 'left' is served by two drones \(also cf1\)"),
    ([ServedFinger("", "index", "cf1", "crazyflies[0]"), ServedFinger("right", "index", "cf2", "crazyflies[1]")],
     r"crazyflies\[1\]\.finger: finger 'index' of hand 'right' is served by two drones"),
    # the default hand's ring keeps haptics.yaml's cf3, which the left hand's drone is too
    ([ServedFinger("left", "index", "cf3", "crazyflies[0]")], r"c\.yaml: cf3: serves two fingers: right/ring and left/index"),
])
def test_map_errors_name_the_key(cfg, two_hands, served, match):
    with pytest.raises(ConfigError, match=match):
        hand_configs(cfg, two_hands, served, "c.yaml")


def test_a_finger_without_a_place_is_an_error(cfg):
    with pytest.raises(ConfigError, match=r"c\.yaml: crazyflies\[0\]\.finger: finger 'pinky' has no position in "
                                          r".*haptics\.yaml \(fingers there: index, middle, ring, thumb, little, palm\)"):
        hand_configs(cfg, ONE_HAND, [ServedFinger("", "pinky", "cf1", "crazyflies[0]")], "c.yaml")


def test_served_fingers_from_crazyflies_yaml():
    s = served_from_crazyflies(load_yaml(CF_10), CF_10)
    assert [(x.hand, x.finger, x.drone) for x in s[4:6]] == [("right", "little", "cf5"), ("left", "thumb", "cf6")]
    assert served_from_crazyflies({"crazyflies": [{"id": 1}, {"id": 2, "finger": "index"}]}) == (
        ServedFinger("", "index", "cf2", "crazyflies[1]"),)
    with pytest.raises(ConfigError, match=r"crazyflies\[0\]\.hand: must be a hand name"):
        served_from_crazyflies({"crazyflies": [{"id": 1, "finger": "index", "hand": 3}]})
    with pytest.raises(ConfigError, match=r"crazyflies\[0\]\.id: must be an integer"):
        served_from_crazyflies({"crazyflies": [{"id": "x", "finger": "index"}]})


def test_extra_fingers_config_errors(cfg):
    import copy

    import yaml
    from dandelion.haptics import parse_config
    raw = yaml.safe_load(open(CONFIG))
    for mutate, match in [
            (lambda d: d["extra_fingers"].append({"name": "thumb", "position_m": [0, 0, 0]}),
             r"extra_fingers\.name: 'thumb' appears more than once"),
            (lambda d: d["extra_fingers"][0].__setitem__("drone", "cf4"), r"extra_fingers\[0\]\.drone: unknown key"),
            (lambda d: d["extra_fingers"][1].pop("position_m"), r"extra_fingers\[1\]\.position_m: missing"),
            (lambda d: d.__setitem__("extra_fingers", {"thumb": 1}), r"extra_fingers: must be a list")]:
        d = copy.deepcopy(raw)
        mutate(d)
        with pytest.raises(ConfigError, match="t.yaml: " + match):
            parse_config(d, "t.yaml")
    # a place that is also one of `fingers` is that finger (with its drone): the fingers entry wins
    d = copy.deepcopy(raw)
    d["extra_fingers"].append({"name": "index", "position_m": [0, 0, 0]})
    c = parse_config(d, "t.yaml")
    assert c.position_m("index") == (0.09, 0.02, 0.0) and "index" not in [f.name for f in c.extra_fingers]


# -- routing, stepped time ---------------------------------------------------------------------

@pytest.mark.parametrize("hand,drones,order", [
    # the world's right: the right hand's thumb is its leftmost finger, the left hand's little finger is
    ("right", RIGHT_DRONES, ("cf1", "cf2", "cf3", "cf4", "cf5")),
    ("left", LEFT_DRONES, ("cf10", "cf9", "cf8", "cf7", "cf6")),
])
def test_direction_right_runs_over_that_hands_fingers_in_world_order(configs10, two_hands, hand, drones, order):
    clock, act, router, reports = make_rig(configs10, two_hands)
    out = router.begin(hand, "rigid", direction="right")
    assert out.hand == hand and not out.refused
    advance(clock, router, clock.t + 1.0)
    got, first = onset_order(act, 100.0, RIGHT_DRONES + LEFT_DRONES)
    assert tuple(got) == order                          # only this hand's drones, in the world's right order
    assert [round(first[d] - 100.0, 6) for d in order] == [0.0, 0.15, 0.30, 0.45, 0.60]
    assert reports[0].drones == list(drones)


def test_left_and_right_directions_keep_the_worlds_meaning(configs10, two_hands):
    clock, act, router, _ = make_rig(configs10, two_hands)
    router.begin("left", "wood", direction="left")
    advance(clock, router, clock.t + 1.0)
    got, _ = onset_order(act, 100.0, LEFT_DRONES)
    assert tuple(got) == LEFT_DRONES                    # world left: from the left thumb (rightmost) to little


def test_empty_hand_is_the_default_hand_and_fingers_are_that_hands(configs10, two_hands):
    clock, act, router, reports = make_rig(configs10, two_hands)
    assert router.begin("", "rubber", direction="forward", fingers=["index", "ring"]).hand == "right"
    assert router.begin("left", "rubber", direction="forward", fingers=["index"]).hand == "left"
    advance(clock, router, clock.t + 0.5)
    assert {c.drone for c in act.on_commands()} == {"cf2", "cf4", "cf7"}
    assert [r.fingers for r in reports] == [["index", "ring"], ["index"]]


def test_unknown_hand_is_refused_and_the_other_hand_plays_on(configs10, two_hands):
    clock, act, router, _ = make_rig(configs10, two_hands)
    router.begin("right", "soft", direction="none")
    n = len(act.commands)
    out = router.begin("middle_hand", "rigid", direction="right")
    assert out.plan is None and "unknown hand 'middle_hand'" in out.refused and "right, left" in out.refused
    assert router.end("middle_hand").refused.startswith("unknown hand")
    assert len(act.commands) == n                        # nothing stopped, nothing started
    assert set(router.renderers["right"].player.vibrating_fingers()) == set(configs10["right"].finger_names)
    out = router.begin("left", "soft", fingers=["palm"])    # placed, but no drone serves it
    assert out.plan is None and "unknown finger 'palm'" in out.refused


def test_a_hand_without_drones_is_refused_with_the_reason(cfg, two_hands):
    configs = hand_configs(cfg, two_hands, served_from_crazyflies(load_yaml(CF_3), CF_3), CF_3)
    clock, act, router, _ = make_rig(configs, two_hands)
    out = router.begin("left", "wood", direction="right")
    assert out.plan is None and "hand 'left' has no drones" in out.refused and not act.commands


def test_end_on_one_hand_never_stops_the_other(configs10, two_hands):
    clock, act, router, _ = make_rig(configs10, two_hands)
    router.begin("right", "soft", direction="none")
    router.begin("left", "soft", direction="none")
    advance(clock, router, clock.t + 0.1)
    router.end("left")
    offs = {c.drone for c in act.commands if not c.on}
    assert offs == set(LEFT_DRONES)
    assert router.renderers["left"].player.active_fingers() == []
    assert len(router.renderers["right"].player.active_fingers()) == 5
    # both hands at once, same finger names: each hand's index is its own job
    router.begin("left", "wood", direction="right", fingers=["index"])
    router.end("right", ["index"])
    assert "index" in router.renderers["left"].player.active_fingers()
    assert "index" not in router.renderers["right"].player.active_fingers()


def test_a_lost_drone_is_left_out_of_its_own_hand_only(configs10, two_hands):
    clock, act, router, _ = make_rig(configs10, two_hands)
    router.begin("left", "soft", direction="none")
    advance(clock, router, clock.t + 0.1)
    n = len(act.commands)
    assert router.set_link("cf2", up=False)              # the right index
    assert act.commands[n:] == []                         # the left hand's motors keep going
    assert len(router.renderers["left"].player.active_fingers()) == 5
    assert not router.set_link("cf99", up=False)         # serves no finger: nothing changes
    out = router.begin("right", "wood", direction="right")
    assert [o.drone for o in out.plan.onsets] == ["cf1", "cf3", "cf4", "cf5"]
    assert router.set_link("cf2", up=True)
