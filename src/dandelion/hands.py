"""The user's hands as data (config/hands.yaml): each hand's name, mocap subject, Unity topics and fingers.

One hand is the default: every config written before hands existed (no hands.yaml, no `hand` key on a drone)
means one hand named ``right`` tracked as vicon subject ``hand``. The first hand of the file is the default
hand: a drone without a `hand` key serves it, a Contact with an empty `hand` field touches it, and its topics
are the one-hand names of the ROS contract. Topic names left out here are the contract's defaults for the
hand (dandelion.ros.contract.hand_topics); this module is pure and names no ROS topic itself.

Loaded and validated once; errors are dandelion.config.ConfigError naming the file and the key.
"""
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

from dandelion.config import ConfigError, load_yaml, unknown_keys

SIDES = ("right", "left")
HAND_KEYS = ("name", "mocap_subject", "side", "fingers", "unity_topic", "proximity_topic")
DEFAULT_HAND = "right"
DEFAULT_SUBJECT = "hand"


@dataclass(frozen=True)
class HandSpec:
    """One hand. fingers: the fingertips its drones may serve (empty = any finger a drone names).
    side: right | left (the haptics mirror the right hand's finger positions for a left hand).
    unity_topic / proximity_topic: "" = the contract's default for this hand."""
    name: str
    mocap_subject: str
    side: str = "right"
    fingers: Tuple[str, ...] = ()
    unity_topic: str = ""
    proximity_topic: str = ""


@dataclass(frozen=True)
class Hands:
    source: str
    hands: Tuple[HandSpec, ...]

    @property
    def names(self) -> Tuple[str, ...]:
        return tuple(h.name for h in self.hands)

    @property
    def default(self) -> HandSpec:
        return self.hands[0]

    def resolve(self, name: str) -> str:
        """The hand a drone's `hand` key or a Contact's `hand` field means ("" = the default hand)."""
        return name or self.default.name

    def get(self, name: str) -> Optional[HandSpec]:
        n = self.resolve(name)
        for h in self.hands:
            if h.name == n:
                return h
        return None

    def drones_of(self, swarm) -> Dict[str, Tuple[int, ...]]:
        """Indices (in crazyflies.yaml order) of each hand's drones, every hand present (maybe empty).
        swarm: a dandelion.drivers.config.SwarmConfig (or anything with .crazyflies having .hand)."""
        out = {h.name: [] for h in self.hands}
        for i, c in enumerate(swarm.crazyflies):
            out[self.resolve(c.hand)].append(i)
        return {k: tuple(v) for k, v in out.items()}


ONE_HAND = Hands("defaults", (HandSpec(DEFAULT_HAND, DEFAULT_SUBJECT),))


def _name(source, key, v) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(source, key, f"must be a non-empty string, got {v!r}")
    v = v.strip()
    if "/" in v or " " in v:
        raise ConfigError(source, key, f"must be a single ROS name segment (no '/' or spaces), got {v!r}")
    return v


def _topic(source, key, v) -> str:
    if not isinstance(v, str) or not v.startswith("/") or " " in v or len(v) < 2:
        raise ConfigError(source, key, f"must be an absolute ROS topic name like /dandelion/hand, got {v!r}")
    return v


def parse_hands(data, source: str = "hands.yaml") -> Hands:
    """Hands from a mapping {hands: [...]}; None or {} = the one default hand."""
    if not data:
        return ONE_HAND
    if not isinstance(data, dict):
        raise ConfigError(source, "(top level)", f"must be a mapping, got {type(data).__name__}")
    unknown_keys(source, "", data, ("hands",))
    items = data.get("hands")
    if not isinstance(items, list) or not items:
        raise ConfigError(source, "hands", f"must be a non-empty list of hands, got {items!r}")
    out, seen = [], {}
    for i, item in enumerate(items):
        k = f"hands[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(source, k, f"must be a mapping, got {item!r}")
        unknown_keys(source, k, item, HAND_KEYS)
        if "name" not in item:
            raise ConfigError(source, f"{k}.name", "missing key")
        name = _name(source, f"{k}.name", item["name"])
        subject = _name(source, f"{k}.mocap_subject",
                        item.get("mocap_subject", DEFAULT_SUBJECT if i == 0 else f"hand_{name}"))
        side = item.get("side", name if name in SIDES else "right")
        if side not in SIDES:
            raise ConfigError(source, f"{k}.side", f"must be one of {', '.join(SIDES)}, got {side!r}")
        fingers = item.get("fingers", [])
        if not isinstance(fingers, list):
            raise ConfigError(source, f"{k}.fingers", f"must be a list of finger names, got {fingers!r}")
        fingers = tuple(_name(source, f"{k}.fingers[{j}]", f) for j, f in enumerate(fingers))
        for j, f in enumerate(fingers):
            if fingers.index(f) != j:
                raise ConfigError(source, f"{k}.fingers[{j}]", f"finger {f!r} listed twice")
        topics = {t: _topic(source, f"{k}.{t}", item[t]) for t in ("unity_topic", "proximity_topic") if t in item}
        h = HandSpec(name, subject, side, fingers, **topics)
        for what, v in (("name", h.name), ("mocap_subject", h.mocap_subject), ("unity_topic", h.unity_topic),
                        ("proximity_topic", h.proximity_topic)):
            if v and (what, v) in seen:
                raise ConfigError(source, f"{k}.{what}", f"{v!r} is also hands[{seen[(what, v)]}]'s {what}")
            seen[(what, v)] = i
        out.append(h)
    return Hands(source, tuple(out))


def load_hands(path: str = "") -> Hands:
    """config/hands.yaml (or another file); an empty path = the one default hand."""
    return parse_hands(load_yaml(path), path) if path else ONE_HAND


@dataclass(frozen=True)
class ServedFinger:
    """A drone that serves a finger of a hand (from crazyflies.yaml). hand "" = the default hand;
    key: where it came from, for errors (e.g. "crazyflies[3]")."""
    hand: str
    finger: str
    drone: str
    key: str = ""


def served_by_hand(hands: Hands, served: Iterable[ServedFinger], source: str) -> Dict[str, Tuple[ServedFinger, ...]]:
    """hand name -> the drones that serve its fingers, for every hand of ``hands`` (empty when none does).

    The one check of a drone -> finger assignment: every drone's hand exists and, where the hand lists its
    fingers, the drone's finger is one of them; no finger of a hand is served twice ("" and the default hand's
    name are the same hand). Raises ConfigError naming ``source`` and the drone's key."""
    by_hand: Dict[str, list] = {h.name: [] for h in hands.hands}
    for s in served:
        k = s.key or s.drone
        h = hands.get(s.hand)
        if h is None:
            raise ConfigError(source, f"{k}.hand", f"unknown hand {s.hand!r} (hands in {hands.source}: "
                                                   f"{', '.join(hands.names)})")
        if h.fingers and s.finger not in h.fingers:
            raise ConfigError(source, f"{k}.finger", f"hand {h.name!r} has no finger {s.finger!r} "
                                                     f"(fingers: {', '.join(h.fingers)})")
        twin = [t for t in by_hand[h.name] if t.finger == s.finger]
        if twin:
            raise ConfigError(source, f"{k}.finger", f"finger {s.finger!r} of hand {h.name!r} is served by two "
                                                     f"drones (also {twin[0].drone})")
        by_hand[h.name].append(s)
    return {name: tuple(v) for name, v in by_hand.items()}


def check_drones(hands: Hands, swarm) -> None:
    """served_by_hand's check over every drone of a crazyflies.yaml (a drivers.config.SwarmConfig)."""
    served_by_hand(hands, (ServedFinger(c.hand, c.finger, c.name, f"crazyflies[{i}]")
                           for i, c in enumerate(swarm.crazyflies)), swarm.source)
