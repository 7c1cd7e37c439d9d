"""The pattern model (docs/haptics.md "The pattern model"): textures, directions, fingers, surfaces.

Everything here is data loaded from config/haptics.yaml and validated once; `plan_pattern` turns a
(texture, direction, fingers) triple into a per-finger onset schedule. Pure: no ROS, no clock.

Frames: finger positions and direction vectors are in the *hand frame*: +x from the wrist toward the
fingertips ("forward"), +y to the hand's left (so "right" is -y), +z out of the back of the hand.
Units: metres, seconds, hertz (names carry them).
"""
import math
import re
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Dict, Iterable, Optional, Sequence, Tuple

from dandelion.config import ConfigError, load_yaml, number, unknown_keys, vector3
from dandelion.hands import ServedFinger


class Texture(str, Enum):
    """Surface textures rendered by vibration frequency (paper Table III)."""
    SOFT = "soft"
    ELASTIC = "elastic"
    RIGID = "rigid"

    @property
    def code(self) -> str:
        return _TEXTURE_CODES[self]


class Direction(str, Enum):
    """Directions of hand motion rendered by the finger order; NONE = all fingers together."""
    FORWARD = "forward"
    BACKWARD = "backward"
    RIGHT = "right"
    LEFT = "left"
    NONE = "none"

    @property
    def code(self) -> str:
        return _DIRECTION_CODES[self]


_TEXTURE_CODES = {Texture.SOFT: "S", Texture.ELASTIC: "E", Texture.RIGID: "R"}
_DIRECTION_CODES = {Direction.FORWARD: "F", Direction.BACKWARD: "B", Direction.RIGHT: "R",
                    Direction.LEFT: "L", Direction.NONE: "N"}
MOVING_DIRECTIONS = (Direction.FORWARD, Direction.BACKWARD, Direction.RIGHT, Direction.LEFT)

# The paper's 12 patterns, in the order of its Table IV (texture-major): SF SB SR SL EF ... RL.
PATTERN_NAMES = tuple(t.code + d.code for t in Texture for d in MOVING_DIRECTIONS)


class Refused(ValueError):
    """A contact that cannot be rendered (unknown surface, texture, direction or finger, bad velocity).
    The message names what was refused; nothing vibrates."""


def _parse_member(enum_cls, what, value):
    """The member of enum_cls whose value is ``value`` (case and surrounding blanks ignored); Refused naming
    the known values otherwise. A member itself is returned as it is."""
    if isinstance(value, enum_cls):
        return value
    key = str(value).strip().lower()
    for m in enum_cls:
        if m.value == key:
            return m
    raise Refused(f"unknown {what} {value!r} (known: {', '.join(m.value for m in enum_cls)})")


def parse_texture(value) -> Texture:
    """A texture name (soft elastic rigid)."""
    return _parse_member(Texture, "texture", value)


def parse_direction(value) -> Direction:
    """A direction name (forward backward right left none); "" is not accepted here (see resolve)."""
    return _parse_member(Direction, "direction", value)


@dataclass(frozen=True)
class Pattern:
    """A texture + direction; `name` is the paper's two letters (SF ... RL; "N" for no direction)."""
    texture: Texture
    direction: Direction

    @property
    def name(self) -> str:
        return self.texture.code + self.direction.code

    @classmethod
    def from_name(cls, name: str) -> "Pattern":
        key = str(name).strip().upper()
        for t in Texture:
            for d in Direction:
                if t.code + d.code == key:
                    return cls(t, d)
        raise Refused(f"unknown pattern {name!r} (known: {' '.join(PATTERN_NAMES)}, or texture + N)")


def _required(parse=None, **rules):
    """A field every haptics.yaml entry must give, with its check: parse(source, key, value) -> value, or a
    number checked by dandelion.config.number's ``rules``."""
    return field(metadata={"parse": parse or (lambda source, key, v: number(source, key, v, **rules))})


def _boolean(source, key, v):
    if not isinstance(v, bool):
        raise ConfigError(source, key, f"must be true or false, got {v!r}")
    return v


@dataclass(frozen=True)
class TextureParams:
    """How one texture is rendered.

    freq_hz: square-wave vibration frequency while a finger is on.
    delay_s: onset delay between successive finger ranks (longer at 3.3 Hz, where the paper found
             the direction hardest to tell).
    pulse_s: how long each finger vibrates per sweep.
    gap_s: pause after the last finger's pulse before the sweep repeats.
    repeat: repeat the sweep while the contact lasts (else play it once).
    """
    texture: Texture
    freq_hz: float = _required(positive=True)
    delay_s: float = _required(nonneg=True)
    pulse_s: float = _required(positive=True)
    gap_s: float = _required(nonneg=True)
    repeat: bool = _required(_boolean)


@dataclass(frozen=True)
class Finger:
    """A fingertip: its position in the hand frame (m) and the drone (cf<id>) whose motor it wears."""
    name: str
    position_m: Tuple[float, float, float]
    drone: str


@dataclass(frozen=True)
class HapticsConfig:
    textures: Dict[Texture, TextureParams]
    directions: Dict[Direction, Tuple[float, float, float]]   # unit vectors, hand frame
    fingers: Tuple[Finger, ...]
    surfaces: Dict[str, Texture]                             # surface name or id (as text) -> texture
    velocity_threshold_m_s: float = 0.05
    tie_tolerance_m: float = 0.002
    max_contact_s: float = 10.0
    firmware_min_freq_hz: float = 5.0
    source: str = "(built-in)"
    # Fingertips no drone serves by default (drone ""), e.g. thumb, little, palm: a drone of crazyflies.yaml
    # (`finger`, `hand`) may serve them (dandelion.haptics.hands). Not part of `fingers` until then.
    extra_fingers: Tuple[Finger, ...] = ()

    def position_m(self, name: str) -> Optional[Tuple[float, float, float]]:
        """The hand-frame position of any finger the config places (fingers or extra_fingers); None if unknown."""
        for f in self.fingers + self.extra_fingers:
            if f.name == name:
                return f.position_m
        return None

    @property
    def finger_names(self) -> Tuple[str, ...]:
        return tuple(f.name for f in self.fingers)

    def finger(self, name: str) -> Finger:
        for f in self.fingers:
            if f.name == name:
                return f
        raise Refused(f"unknown finger {name!r} (known: {', '.join(self.finger_names)})")

    def texture_for_surface(self, surface) -> Texture:
        """Surface name or numeric id (text) -> texture; texture names map to themselves."""
        key = str(surface).strip()
        if key in self.surfaces:
            return self.surfaces[key]
        if key.lower() in self.surfaces:
            return self.surfaces[key.lower()]
        for t in Texture:
            if t.value == key.lower():
                return t
        raise Refused(f"unknown surface {surface!r} (not in {self.source} surfaces, not a texture name)")

    def with_drones(self, finger_to_drone: Dict[str, str], source: str = "mapping") -> "HapticsConfig":
        """The same config with some fingers served by other drones (e.g. from crazyflies.yaml)."""
        names = set(self.finger_names)
        for finger, drone in finger_to_drone.items():
            if finger not in names:
                raise ConfigError(source, str(finger),
                                  f"unknown finger (known: {', '.join(self.finger_names)})")
            _check_drone(source, str(finger), drone)
        fingers = tuple(replace(f, drone=str(finger_to_drone.get(f.name, f.drone))) for f in self.fingers)
        _check_unique(source, "fingers.drone", [f.drone for f in fingers])
        return replace(self, fingers=fingers)

    def pattern_period_s(self, texture: Texture, n_ranks: Optional[int] = None) -> float:
        """One sweep's period with all fingers: last onset + pulse + gap (s)."""
        p = self.textures[texture]
        if n_ranks is None:
            n_ranks = max(len(rank_groups(self, d)) for d in MOVING_DIRECTIONS)
        return (n_ranks - 1) * p.delay_s + p.pulse_s + p.gap_s


@dataclass(frozen=True)
class FingerOnset:
    finger: str
    drone: str
    rank: int
    onset_s: float           # after the contact began


@dataclass(frozen=True)
class PatternPlan:
    """The schedule for one contact: per-finger onsets of the first sweep; the sweep repeats with
    `period_s` while the contact lasts if `params.repeat`."""
    pattern: Pattern
    params: TextureParams
    onsets: Tuple[FingerOnset, ...]
    period_s: float
    surface: str = ""

    @property
    def name(self) -> str:
        return self.pattern.name

    @property
    def freq_hz(self) -> float:
        return self.params.freq_hz


# ---------------------------------------------------------------------------------------------
# Planning (onset = rank of the projection on d x the texture's delay)

def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def rank_groups(cfg: HapticsConfig, direction: Direction,
                fingers: Optional[Sequence[Finger]] = None) -> list:
    """Fingers grouped by rank along `direction`: a list of lists, first group starts first.

    Fingers are sorted by the projection of their hand-frame position on the direction's unit vector
    (smallest first, so the sensation travels along the direction); projections within
    `tie_tolerance_m` of the group's first finger share a rank. NONE: one group, all together."""
    fingers = list(cfg.fingers if fingers is None else fingers)
    if direction == Direction.NONE:
        return [fingers] if fingers else []
    d = cfg.directions[direction]
    proj = sorted(((_dot(f.position_m, d), i, f) for i, f in enumerate(fingers)), key=lambda x: (x[0], x[1]))
    groups, start = [], None
    for p, _, f in proj:
        if start is None or p - start > cfg.tie_tolerance_m:
            groups.append([f])
            start = p
        else:
            groups[-1].append(f)
    return groups


def plan_pattern(cfg: HapticsConfig, texture, direction, fingers: Optional[Iterable[str]] = None,
                 surface: str = "") -> PatternPlan:
    """The per-finger schedule of one pattern. `fingers`: names in contact (None/empty = all); ranks
    are computed among them, so the first finger in contact starts at 0. Raises Refused."""
    texture, direction = parse_texture(texture), parse_direction(direction)
    names = list(fingers or [])
    chosen = [cfg.finger(n) for n in dict.fromkeys(names)] if names else list(cfg.fingers)
    params = cfg.textures[texture]
    groups = rank_groups(cfg, direction, chosen)
    by_name = {}
    for rank, group in enumerate(groups):
        for f in group:
            by_name[f.name] = FingerOnset(f.name, f.drone, rank, rank * params.delay_s)
    onsets = tuple(by_name[f.name] for f in chosen)          # config order, not onset order
    period_s = (len(groups) - 1) * params.delay_s + params.pulse_s + params.gap_s
    return PatternPlan(Pattern(texture, direction), params, onsets, period_s, surface)


# ---------------------------------------------------------------------------------------------
# Loading and validation: validated once, errors naming file and key

_DRONE_RE = re.compile(r"^cf[0-9]+$")


def _check_drone(source, key, drone):
    if not isinstance(drone, str) or not _DRONE_RE.match(drone):
        raise ConfigError(source, key, f"drone must be a Crazyswarm name cf<id>, got {drone!r}")


def _check_unique(source, key, values):
    seen = set()
    for v in values:
        if v in seen:
            raise ConfigError(source, key, f"{v!r} appears more than once")
        seen.add(v)


def _parse_finger(source, key, f, with_drone: bool) -> Finger:
    """One entry of `fingers` ({name, position_m, drone}) or of `extra_fingers` ({name, position_m}: drone "")."""
    keys = ("name", "position_m", "drone") if with_drone else ("name", "position_m")
    if not isinstance(f, dict):
        raise ConfigError(source, key, "must be a mapping {" + ", ".join(keys) + "}")
    unknown_keys(source, key, f, keys)
    for k in keys:
        if k not in f:
            raise ConfigError(source, f"{key}.{k}", "missing")
    if not isinstance(f["name"], str) or not f["name"].strip():
        raise ConfigError(source, f"{key}.name", f"must be a non-empty string, got {f['name']!r}")
    if with_drone:
        _check_drone(source, f"{key}.drone", f["drone"])
    return Finger(f["name"].strip(), vector3(source, f"{key}.position_m", f["position_m"]),
                  f["drone"] if with_drone else "")


DEFAULT_DIRECTIONS = {Direction.FORWARD: (1.0, 0.0, 0.0), Direction.BACKWARD: (-1.0, 0.0, 0.0),
                      Direction.RIGHT: (0.0, -1.0, 0.0), Direction.LEFT: (0.0, 1.0, 0.0)}
_TEXTURE_PARSERS = {f.name: f.metadata["parse"] for f in fields(TextureParams) if "parse" in f.metadata}
_TOP_KEYS = ("textures", "directions", "fingers", "extra_fingers", "surfaces", "direction_from_velocity",
             "tie_tolerance_m", "max_contact_s", "actuator")


def parse_config(data: dict, source: str = "(dict)") -> HapticsConfig:
    """Validate a haptics.yaml mapping into a HapticsConfig; raises ConfigError naming the key."""
    if not isinstance(data, dict):
        raise ConfigError(source, "(top level)", "must be a mapping")
    unknown_keys(source, "", data, _TOP_KEYS)

    tex_data = data.get("textures")
    if not isinstance(tex_data, dict):
        raise ConfigError(source, "textures", "must be a mapping texture -> parameters")
    textures = {}
    for name, p in tex_data.items():
        key = f"textures.{name}"
        try:
            t = parse_texture(name)
        except Refused:
            raise ConfigError(source, key, f"unknown texture (known: {', '.join(t.value for t in Texture)})") \
                from None
        if not isinstance(p, dict):
            raise ConfigError(source, key, "must be a mapping of " + ", ".join(_TEXTURE_PARSERS))
        unknown_keys(source, key, p, _TEXTURE_PARSERS)
        for k in _TEXTURE_PARSERS:
            if k not in p:
                raise ConfigError(source, f"{key}.{k}", "missing")
        textures[t] = TextureParams(t, **{k: parse(source, f"{key}.{k}", p[k])
                                          for k, parse in _TEXTURE_PARSERS.items()})
    for t in Texture:
        if t not in textures:
            raise ConfigError(source, f"textures.{t.value}", "missing (all of soft, elastic, rigid are needed)")

    dir_data = data.get("directions", {})
    if not isinstance(dir_data, dict):
        raise ConfigError(source, "directions", "must be a mapping direction -> [x, y, z] in the hand frame")
    directions = dict(DEFAULT_DIRECTIONS)
    for name, vec in dir_data.items():
        key = f"directions.{name}"
        try:
            d = parse_direction(name)
        except Refused:
            d = None
        if d is None or d == Direction.NONE:
            raise ConfigError(source, key, "unknown direction (known: forward, backward, right, left)")
        v = vector3(source, key, vec)
        n = math.sqrt(_dot(v, v))
        if n < 1e-9:
            raise ConfigError(source, key, "must not be the zero vector")
        directions[d] = tuple(c / n for c in v)

    fing_data = data.get("fingers")
    if not isinstance(fing_data, list) or not fing_data:
        raise ConfigError(source, "fingers", "must be a non-empty list of {name, position_m, drone}")
    fingers = [_parse_finger(source, f"fingers[{i}]", f, with_drone=True) for i, f in enumerate(fing_data)]
    _check_unique(source, "fingers.name", [f.name for f in fingers])
    _check_unique(source, "fingers.drone", [f.drone for f in fingers])

    extra_data = data.get("extra_fingers", []) or []
    if not isinstance(extra_data, list):
        raise ConfigError(source, "extra_fingers", "must be a list of {name, position_m}")
    extra = [_parse_finger(source, f"extra_fingers[{i}]", f, with_drone=False) for i, f in enumerate(extra_data)]
    _check_unique(source, "extra_fingers.name", [f.name for f in extra])
    # A place also listed in `fingers` (with its drone) is that finger: the fingers entry wins.
    extra = [f for f in extra if f.name not in {g.name for g in fingers}]

    surf_data = data.get("surfaces", {}) or {}
    if not isinstance(surf_data, dict):
        raise ConfigError(source, "surfaces", "must be a mapping surface name or id -> texture")
    surfaces = {}
    for name, tex in surf_data.items():
        try:
            surfaces[str(name).strip()] = parse_texture(tex)
        except Refused:
            raise ConfigError(source, f"surfaces.{name}",
                              f"unknown texture {tex!r} (known: {', '.join(t.value for t in Texture)})") from None

    dv = data.get("direction_from_velocity", {}) or {}
    if not isinstance(dv, dict):
        raise ConfigError(source, "direction_from_velocity", "must be a mapping")
    unknown_keys(source, "direction_from_velocity", dv, ("threshold_m_s",))
    act = data.get("actuator", {}) or {}
    if not isinstance(act, dict):
        raise ConfigError(source, "actuator", "must be a mapping")
    unknown_keys(source, "actuator", act, ("firmware_min_freq_hz",))

    return HapticsConfig(
        textures=textures, directions=directions, fingers=tuple(fingers), surfaces=surfaces,
        velocity_threshold_m_s=number(source, "direction_from_velocity.threshold_m_s",
                                      dv.get("threshold_m_s", 0.05), nonneg=True),
        tie_tolerance_m=number(source, "tie_tolerance_m", data.get("tie_tolerance_m", 0.002), nonneg=True),
        max_contact_s=number(source, "max_contact_s", data.get("max_contact_s", 10.0), positive=True),
        firmware_min_freq_hz=number(source, "actuator.firmware_min_freq_hz",
                                    act.get("firmware_min_freq_hz", 5.0), nonneg=True),
        source=source, extra_fingers=tuple(extra))


def load_config(path: str) -> HapticsConfig:
    """Load and validate config/haptics.yaml."""
    return parse_config(load_yaml(path), source=path)


def served_from_crazyflies(data, source: str = "crazyflies.yaml") -> Tuple[ServedFinger, ...]:
    """The ServedFingers of a crazyflies.yaml mapping: every drone with a `finger` key (and optional `hand`);
    drones without one serve no finger. Raises ConfigError naming the key of a malformed entry."""
    cfs = data.get("crazyflies") if isinstance(data, dict) else None
    if not isinstance(cfs, list):
        raise ConfigError(source, "crazyflies", "must be a list of drones")
    out = []
    for i, cf in enumerate(cfs):
        if not isinstance(cf, dict) or "finger" not in cf:
            continue
        key = f"crazyflies[{i}]"
        cid = cf.get("id")
        if isinstance(cid, bool) or not isinstance(cid, int):
            raise ConfigError(source, f"{key}.id", f"must be an integer, got {cid!r}")
        finger, hand = cf["finger"], cf.get("hand", "")
        if not isinstance(finger, str) or not finger:
            raise ConfigError(source, f"{key}.finger", f"must be a finger name, got {finger!r}")
        if not isinstance(hand, str):
            raise ConfigError(source, f"{key}.hand", f"must be a hand name, got {hand!r}")
        out.append(ServedFinger(hand.strip(), finger.strip(), f"cf{cid}", key))
    return tuple(out)
