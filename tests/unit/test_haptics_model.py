"""The pattern model: config validation, the 12 schedules, other finger counts, the velocity rule,
refusals (docs/haptics.md "The pattern model")."""
import copy
import math
import os

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from dandelion.config import ConfigError
from dandelion.haptics import (PATTERN_NAMES, Direction, Pattern, Refused, Texture, direction_from_velocity,
                               load_config, parse_config, plan_pattern, resolve_contact, served_from_crazyflies,
                               world_to_hand)

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
CONFIG = os.path.join(ROOT, "config", "haptics.yaml")


@pytest.fixture(scope="module")
def raw():
    with open(CONFIG) as f:
        return yaml.safe_load(f)


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG)


def with_fingers(raw, fingers):
    d = copy.deepcopy(raw)
    d["fingers"] = [{"name": n, "position_m": list(p), "drone": f"cf{i + 1}"} for i, (n, p) in enumerate(fingers)]
    return parse_config(d, "test.yaml")


def ranks(plan):
    return {o.finger: o.rank for o in plan.onsets}


def test_pattern_names_are_the_papers_twelve():
    assert PATTERN_NAMES == ("SF", "SB", "SR", "SL", "EF", "EB", "ER", "EL", "RF", "RB", "RR", "RL")
    assert Pattern.from_name("rr") == Pattern(Texture.RIGID, Direction.RIGHT)
    assert Pattern.from_name("SN").direction == Direction.NONE
    with pytest.raises(Refused, match="'XX'"):
        Pattern.from_name("XX")


def test_shipped_config_frequencies_are_table_iii(cfg):
    assert cfg.textures[Texture.SOFT].freq_hz == 3.3
    assert cfg.textures[Texture.ELASTIC].freq_hz == 8.0
    assert cfg.textures[Texture.RIGID].freq_hz == 100.0
    # the paper's suggestion: longer delays at 3.3 Hz
    assert cfg.textures[Texture.SOFT].delay_s > cfg.textures[Texture.ELASTIC].delay_s
    assert cfg.finger_names == ("index", "middle", "ring")
    assert [f.drone for f in cfg.fingers] == ["cf1", "cf2", "cf3"]


# Default geometry: index (0.09, +0.02), middle (0.10, 0), ring (0.09, -0.02) in the hand frame.
EXPECTED_RANKS = {
    "F": {"index": 0, "middle": 1, "ring": 0},      # index and ring equally far back: together
    "B": {"index": 1, "middle": 0, "ring": 1},
    "R": {"index": 0, "middle": 1, "ring": 2},      # right = -y: from the index (left) to the ring
    "L": {"index": 2, "middle": 1, "ring": 0},
}


@pytest.mark.parametrize("name", PATTERN_NAMES)
def test_schedule_of_every_pattern(cfg, name):
    p = Pattern.from_name(name)
    plan = plan_pattern(cfg, p.texture, p.direction)
    assert plan.name == name
    delay = cfg.textures[p.texture].delay_s
    assert ranks(plan) == EXPECTED_RANKS[name[1]]
    for o in plan.onsets:
        assert o.onset_s == pytest.approx(o.rank * delay)
    assert plan.freq_hz == cfg.textures[p.texture].freq_hz
    n_ranks = max(ranks(plan).values()) + 1
    assert plan.period_s == pytest.approx((n_ranks - 1) * delay + plan.params.pulse_s + plan.params.gap_s)


def test_no_direction_plays_all_fingers_together(cfg):
    plan = plan_pattern(cfg, "rigid", "none")
    assert plan.name == "RN" and all(o.onset_s == 0.0 for o in plan.onsets)


def test_one_finger(raw):
    c = with_fingers(raw, [("index", (0.09, 0.0, 0.0))])
    for d in ("forward", "backward", "right", "left"):
        plan = plan_pattern(c, "elastic", d)
        assert [(o.finger, o.onset_s) for o in plan.onsets] == [("index", 0.0)]


def test_two_fingers(raw):
    c = with_fingers(raw, [("a", (0.05, 0.01, 0.0)), ("b", (0.08, -0.01, 0.0))])
    assert ranks(plan_pattern(c, "soft", "forward")) == {"a": 0, "b": 1}
    assert ranks(plan_pattern(c, "soft", "backward")) == {"a": 1, "b": 0}
    assert ranks(plan_pattern(c, "soft", "right")) == {"a": 0, "b": 1}
    assert ranks(plan_pattern(c, "soft", "left")) == {"a": 1, "b": 0}
    assert plan_pattern(c, "soft", "left").onsets[0].onset_s == pytest.approx(0.30)


FOUR = [("index", (0.09, 0.03, 0.0)), ("middle", (0.10, 0.01, 0.0)),
        ("ring", (0.095, -0.01, 0.0)), ("little", (0.075, -0.03, 0.0))]


def test_four_fingers(raw):
    c = with_fingers(raw, FOUR)
    assert ranks(plan_pattern(c, "rigid", "forward")) == {"little": 0, "index": 1, "ring": 2, "middle": 3}
    assert ranks(plan_pattern(c, "rigid", "backward")) == {"middle": 0, "ring": 1, "index": 2, "little": 3}
    assert ranks(plan_pattern(c, "rigid", "right")) == {"index": 0, "middle": 1, "ring": 2, "little": 3}
    assert ranks(plan_pattern(c, "rigid", "left")) == {"little": 0, "ring": 1, "middle": 2, "index": 3}
    plan = plan_pattern(c, "rigid", "right")
    assert [o.onset_s for o in plan.onsets] == pytest.approx([0.0, 0.15, 0.30, 0.45])


def test_five_fingers_with_ties(raw):
    five = [("thumb", (0.04, 0.06, 0.0))] + FOUR[:3] + [("little", (0.09, -0.03, 0.0))]
    c = with_fingers(raw, five)
    # index and little both at x = 0.09: they start together; ranks stay dense (0, 1, 2, ...)
    assert ranks(plan_pattern(c, "elastic", "forward")) == \
        {"thumb": 0, "index": 1, "little": 1, "ring": 2, "middle": 3}
    assert ranks(plan_pattern(c, "elastic", "left")) == \
        {"little": 0, "ring": 1, "middle": 2, "index": 3, "thumb": 4}
    plan = plan_pattern(c, "elastic", "forward")
    assert {o.finger: o.onset_s for o in plan.onsets}["middle"] == pytest.approx(3 * 0.20)


def test_fingers_in_contact_are_ranked_among_themselves(cfg):
    plan = plan_pattern(cfg, "rigid", "right", ["middle", "ring"])
    assert ranks(plan) == {"middle": 0, "ring": 1}
    with pytest.raises(Refused, match="unknown finger 'pinky'"):
        plan_pattern(cfg, "rigid", "right", ["middle", "pinky"])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)), min_size=1, max_size=7),
       st.sampled_from(["forward", "backward", "right", "left"]))
def test_onset_order_follows_projection(raw, pts, d):
    c = with_fingers(raw, [(f"f{i}", (x, y, 0.0)) for i, (x, y) in enumerate(pts)])
    plan = plan_pattern(c, "rigid", d)
    u = c.directions[Direction(d)]
    proj = {f.name: f.position_m[0] * u[0] + f.position_m[1] * u[1] for f in c.fingers}
    r = ranks(plan)
    assert min(r.values()) == 0 and sorted(set(r.values())) == list(range(max(r.values()) + 1))
    for a in r:
        for b in r:
            if proj[a] < proj[b] - c.tie_tolerance_m * 2 * len(pts):
                assert r[a] < r[b]
            if r[a] < r[b]:
                assert proj[a] < proj[b]


# -- direction from velocity --------------------------------------------------------------------

def test_velocity_rule_identity_orientation(cfg):
    assert direction_from_velocity(cfg, (0.3, 0.1, 0.0)) == Direction.FORWARD
    assert direction_from_velocity(cfg, (-0.3, 0.1, 0.0)) == Direction.BACKWARD
    assert direction_from_velocity(cfg, (0.1, -0.3, 0.0)) == Direction.RIGHT
    assert direction_from_velocity(cfg, (0.1, 0.3, 0.0)) == Direction.LEFT
    # vertical motion is not a horizontal direction; slow motion is "none"
    assert direction_from_velocity(cfg, (0.02, 0.01, 0.9)) == Direction.NONE
    assert direction_from_velocity(cfg, (0.049, 0.0, 0.0)) == Direction.NONE
    assert direction_from_velocity(cfg, (0.051, 0.0, 0.0)) == Direction.FORWARD
    with pytest.raises(Refused, match="non-finite hand velocity"):
        direction_from_velocity(cfg, (math.nan, 0.0, 0.0))


def test_velocity_rule_in_the_hand_frame(cfg):
    yaw90 = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))   # hand +x points along world +y
    assert world_to_hand((0.0, 1.0, 0.0), yaw90) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert direction_from_velocity(cfg, (0.0, 0.4, 0.0), yaw90) == Direction.FORWARD
    assert direction_from_velocity(cfg, (0.4, 0.0, 0.0), yaw90) == Direction.RIGHT
    roll180 = (1.0, 0.0, 0.0, 0.0)                                        # palm up: hand +y = world -y
    assert direction_from_velocity(cfg, (0.0, -0.4, 0.0), roll180) == Direction.LEFT


# -- contacts and refusals ----------------------------------------------------------------------

def test_resolve_contact_surfaces_and_directions(cfg):
    assert resolve_contact(cfg, "2", "right").name == "RR"
    assert resolve_contact(cfg, "sponge", "Backward").name == "SB"
    assert resolve_contact(cfg, "elastic", "").name == "EN"          # zero velocity, no fallback
    assert resolve_contact(cfg, "elastic", "", (0.0, 0.2, 0.0)).name == "EL"
    assert resolve_contact(cfg, "rigid", "", (0.0, 0.0, 0.0), fallback_velocity=(0.3, 0, 0)).name == "RF"
    assert resolve_contact(cfg, "rigid", "", (0.0, -0.3, 0.0), fallback_velocity=(0.3, 0, 0)).name == "RR"


@pytest.mark.parametrize("surface,direction,match", [
    ("lava", "forward", "unknown surface 'lava'"),
    ("7", "forward", "unknown surface '7'"),
    ("rigid", "up", "unknown direction 'up'"),
    ("rigid", "diagonal", "unknown direction 'diagonal'"),
])
def test_unknown_names_are_refused(cfg, surface, direction, match):
    with pytest.raises(Refused, match=match):
        resolve_contact(cfg, surface, direction)


def test_unknown_texture_is_refused(cfg):
    with pytest.raises(Refused, match="unknown texture 'velvet'"):
        plan_pattern(cfg, "velvet", "forward")


# -- config validation --------------------------------------------------------------------------

@pytest.mark.parametrize("mutate,match", [
    (lambda d: d["textures"].pop("rigid"), r"textures\.rigid: missing"),
    (lambda d: d["textures"].__setitem__("velvet", d["textures"]["soft"]), r"textures\.velvet: unknown texture"),
    (lambda d: d["textures"]["soft"].__setitem__("freq_hz", 0), r"textures\.soft\.freq_hz: must be > 0"),
    (lambda d: d["textures"]["soft"].__setitem__("delay_s", -0.1), r"textures\.soft\.delay_s: must be >= 0"),
    (lambda d: d["textures"]["soft"].__setitem__("pulse_s", "long"), r"textures\.soft\.pulse_s: must be a number"),
    (lambda d: d["textures"]["soft"].__setitem__("repeat", "yes"), r"textures\.soft\.repeat: must be true or false"),
    (lambda d: d["textures"]["soft"].pop("gap_s"), r"textures\.soft\.gap_s: missing"),
    (lambda d: d["textures"]["soft"].__setitem__("freq", 3), r"textures\.soft\.freq: unknown key"),
    (lambda d: d["directions"].__setitem__("up", [0, 0, 1]), r"directions\.up: unknown direction"),
    (lambda d: d["directions"].__setitem__("left", [0, 0, 0]), r"directions\.left: must not be the zero"),
    (lambda d: d.__setitem__("fingers", []), r"fingers: must be a non-empty list"),
    (lambda d: d["fingers"][1].__setitem__("drone", "drone2"), r"fingers\[1\]\.drone: drone must be a Crazyswarm"),
    (lambda d: d["fingers"][2].__setitem__("drone", "cf1"), r"fingers\.drone: 'cf1' appears more than once"),
    (lambda d: d["fingers"][2].__setitem__("name", "index"), r"fingers\.name: 'index' appears more than once"),
    (lambda d: d["fingers"][0].__setitem__("position_m", [0, 1]), r"fingers\[0\]\.position_m: must be a list of 3"),
    (lambda d: d["fingers"][0].pop("drone"), r"fingers\[0\]\.drone: missing"),
    (lambda d: d["surfaces"].__setitem__("lava", "hot"), r"surfaces\.lava: unknown texture 'hot'"),
    (lambda d: d.__setitem__("max_contact_s", float("nan")), r"max_contact_s: must be finite"),
    (lambda d: d.__setitem__("speed", 1), r"speed: unknown key"),
    (lambda d: d["direction_from_velocity"].__setitem__("threshold_m_s", -1), r"direction_from_velocity\.threshold_m_s: must be >= 0"),
])
def test_config_errors_name_the_key(raw, mutate, match):
    d = copy.deepcopy(raw)
    mutate(d)
    with pytest.raises(ConfigError, match="test.yaml: " + match):
        parse_config(d, "test.yaml")


def test_config_file_errors(tmp_path):
    p = tmp_path / "h.yaml"
    p.write_text("textures: [1, 2\n")
    with pytest.raises(ConfigError, match="h.yaml: \\(file\\): is not valid YAML"):
        load_config(str(p))


def test_drone_mapping_from_crazyflies_yaml(cfg):
    data = {"crazyflies": [{"id": 7, "uri": "udp://127.0.0.1:19850", "finger": "middle"},
                           {"id": 4, "finger": "index"}, {"id": 9}]}
    served = served_from_crazyflies(data, "crazyflies.yaml")
    mapping = {s.finger: s.drone for s in served}
    assert mapping == {"middle": "cf7", "index": "cf4"} and {s.key for s in served} == {"crazyflies[0]", "crazyflies[1]"}
    c = cfg.with_drones(mapping, "crazyflies.yaml")
    assert [f.drone for f in c.fingers] == ["cf4", "cf7", "cf3"]
    with pytest.raises(ConfigError, match="crazyflies.yaml: thumb: unknown finger"):
        cfg.with_drones({"thumb": "cf5"}, "crazyflies.yaml")
    with pytest.raises(ConfigError, match="appears more than once"):
        cfg.with_drones({"index": "cf3"}, "param")
    with pytest.raises(ConfigError, match=r"crazyflies\[0\]\.id: must be an integer"):
        served_from_crazyflies({"crazyflies": [{"id": "one", "finger": "index"}]})
