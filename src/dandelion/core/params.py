"""Typed control parameters (impedance, APF, safety, formation, topologies), validated once.

``ControlParams.from_dict({})`` gives the defaults of docs/control.md "The model" (the paper's values
where it gives them).
YAML sections accepted (docs/control.md lists every key): ``impedance``, ``apf``, ``safety``, ``formation``,
``graphs``, ``follow``. Errors are dandelion.config.ConfigError naming the file and the key; unknown keys are
refused (a typo is an error, not a silent default).
"""
from dataclasses import dataclass, field, fields, replace

from dandelion.config import ConfigError, number, unknown_keys, vector3
from dandelion.core.setpoint import SetpointMode
from dandelion.core.tick_schedule import parse_trigger

SECTIONS = ("impedance", "apf", "safety", "formation", "graphs", "follow")


def _mapping(source, section, d, what="a mapping"):
    """d itself, {} for None (an empty YAML section); anything but a mapping is a ConfigError at section."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise ConfigError(source, section, f"must be {what}, got {type(d).__name__}")
    return d


def _num(**rules):
    """Parser of a finite number with dandelion.config.number's range rules (positive, nonneg, lo, hi)."""
    return lambda source, key, v: number(source, key, v, **rules)


def _param(default, parse=None, **rules):
    """A params field: its default and how a configured value is validated, stated together.
    parse(source, key, value) -> value; without it, a number checked by ``rules`` (see _num)."""
    return field(default=default, metadata={"parse": parse or _num(**rules)})


def _section(cls, source, section, d):
    """Build params dataclass ``cls`` from mapping d. Every field is optional (absent: its default); a given
    value goes through the field's parser, with key "section.name" for the error; other keys are refused."""
    d = _mapping(source, section, d)
    parsers = {f.name: f.metadata["parse"] for f in fields(cls)}
    unknown_keys(source, section, d, parsers)
    return cls(**{k: parsers[k](source, f"{section}.{k}", v) for k, v in d.items()})


def _setpoint_mode(source, key, v):
    try:
        return SetpointMode.parse(v)
    except ValueError as exc:
        raise ConfigError(source, key, str(exc)) from None


TRACKING_MODES = ("paper", "steady", "feedforward")


def _tracking(source, key, v):
    """How the impedance links' reference follows the hand: paper | steady | feedforward."""
    k = str(v).strip().lower().replace("-", "_").replace("_", "")
    for m in TRACKING_MODES:
        if m == k:
            return m
    raise ConfigError(source, key, f"unknown tracking mode {v!r}: expected one of {list(TRACKING_MODES)}")


def _offsets(source, key, offs):
    """Formation offsets: a non-empty list of [x, y] or [x, y, z] (m)."""
    if not isinstance(offs, (list, tuple)) or not offs:
        raise ConfigError(source, key, f"must be a non-empty list of [x, y] or [x, y, z], got {offs!r}")
    out = []
    for i, o in enumerate(offs):
        k = f"{key}[{i}]"
        if not isinstance(o, (list, tuple)) or len(o) not in (2, 3):
            raise ConfigError(source, k, f"must be [x, y] or [x, y, z], got {o!r}")
        out.append(tuple(number(source, f"{k}[{j}]", v) for j, v in enumerate(o)))
    return tuple(out)


@dataclass(frozen=True)
class ImpedanceParams:
    """One impedance link per axis, M Δẍ + D Δẋ + K Δx = F (docs/control.md "Impedance link"). SI units.

    force_sign: F = force_sign · velocity_gain · v_parent. −1 (default) makes the drone lag the hand by
    velocity_gain / stiffness seconds in steady motion (the paper's eq. 2 prints +).
    period_tolerance: a period this close (relative) to one met before reuses its ZOH matrices."""
    mass_kg: float = _param(1.9, positive=True)
    damping_ns_m: float = _param(12.6, nonneg=True)
    stiffness_n_m: float = _param(20.88, positive=True)
    velocity_gain_ns_m: float = _param(12.6, nonneg=True)
    force_sign: float = _param(-1.0)
    period_tolerance: float = _param(0.02, positive=True, hi=1.0)

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", section="impedance"):
        p = _section(cls, source, section, d)
        if p.force_sign not in (-1.0, 1.0):
            raise ConfigError(source, f"{section}.force_sign", f"must be -1 or +1, got {p.force_sign!r}")
        return p


@dataclass(frozen=True)
class ApfParams:
    """Artificial potential field: v = k_att (goal − p) + Σ k_rep (1/d² − 1/R²)(p − p_obs)/d, |v| ≤ v_max.

    leash_m: the integrated setpoint is kept within this distance of the drone's measured position, so a
    drone that cannot follow (blocked, wind) does not leave its setpoint running away."""
    k_att_1_s: float = _param(0.5, nonneg=True)
    k_rep: float = _param(0.005, nonneg=True)
    radius_m: float = _param(0.3, positive=True)
    v_max_m_s: float = _param(0.45, positive=True)
    leash_m: float = _param(0.5, positive=True)

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", section="apf"):
        return _section(cls, source, section, d)


@dataclass(frozen=True)
class SafetyParams:
    """Limits the safety filter enforces on every setpoint (world frame, m, m/s, m/s²)."""
    geofence_min_m: tuple = _param((-2.0, -2.0, 0.05), vector3)
    geofence_max_m: tuple = _param((2.0, 2.0, 2.5), vector3)
    min_drone_separation_m: float = _param(0.15, positive=True)
    min_hand_separation_m: float = _param(0.20, positive=True)
    v_max_m_s: float = _param(1.0, positive=True)
    a_max_m_s2: float = _param(5.0, positive=True)
    # Near a hand the setpoints' speed toward it is held to what the drone stops from before the keep-out
    # sphere at this deceleration: v <= sqrt(2 a d), d the drone's (or setpoint's, the nearer) distance to it.
    hand_brake_m_s2: float = _param(0.5, positive=True)
    # A hand coming at a setpoint held on its keep-out sphere moves the sphere, and a drone lags a moving
    # setpoint (in position mode by speed × 2ζ/ω ≈ 0.5 s × speed): the sphere is grown, for a row the hand comes
    # at, by the hand's speed toward it (less the row's own speed away) times this. 0: off. Not for rows built
    # on the hand (the follow formation moves with it).
    hand_lead_s: float = _param(0.5, nonneg=True, hi=2.0)

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", section="safety"):
        p = _section(cls, source, section, d)
        for i, (lo, hi) in enumerate(zip(p.geofence_min_m, p.geofence_max_m)):
            if not lo < hi:
                raise ConfigError(source, f"{section}.geofence_max_m[{i}]",
                                  f"must be > geofence_min_m[{i}] ({lo}), got {hi}")
        return p


@dataclass(frozen=True)
class FormationParams:
    """Formation offsets from the hand (hand frame ≈ world: x forward, y left).

    offsets_m: one (x, y) or (x, y, z) per drone; a 2-vector gets z = height_m."""
    offsets_m: tuple = _param(((0.10, 0.30), (0.20, 0.00), (0.10, -0.30)), _offsets)
    height_m: float = _param(0.30)

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", section="formation"):
        return _section(cls, source, section, d)


def _loop_trigger(source, key, v):
    try:
        return parse_trigger(v)
    except ValueError as exc:
        raise ConfigError(source, key, str(exc)) from None


@dataclass(frozen=True)
class FollowParams:
    """How the follow controllers run. setpoint_mode: position | full_state (full state goes beyond the paper).
    velocity_window_s: hand velocity from the mocap poses over this window (about 0.1 s in the paper's setup).
    hand_accel_tau_s: low-pass time constant of the hand acceleration estimate used as feed-forward.
    loop_rate_hz: nominal control rate (the impedance links use the measured period).
    tracking: paper (the links alone: each lags K_v/K), steady (the links' steady lag added back to the
    reference) or feedforward (the links' whole response to the hand's motion added back; docs/control.md).
    predict_s: outside paper mode, the hand is predicted this far ahead (its estimated velocity and
    acceleration) to make up for the pipeline's delay.
    loop_trigger: timer (a tick every period, the paper's loop) or hand (a tick as soon as every live hand has
    a new sample, within 0.8-1.25 periods; dandelion.core.tick_schedule)."""
    setpoint_mode: SetpointMode = _param(SetpointMode.POSITION, _setpoint_mode)
    velocity_window_s: float = _param(0.1, positive=True)
    hand_accel_tau_s: float = _param(0.1, positive=True)
    loop_rate_hz: float = _param(100.0, positive=True)
    tracking: str = _param("paper", _tracking)
    predict_s: float = _param(0.0, nonneg=True, hi=0.5)
    loop_trigger: str = _param("timer", _loop_trigger)

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", section="follow"):
        return _section(cls, source, section, d)


def _graphs(d, source, section="graphs"):
    """graphs: {name: [[a, b], ...]} with node names H (the hand) and D1..DN. Structure checked here;
    connectivity and node names are checked against the drone count by dandelion.core.topology."""
    out = {}
    for name, edges in _mapping(source, section, d, "a mapping of name -> list of edges").items():
        key = f"{section}.{name}"
        if not isinstance(name, str) or not name:
            raise ConfigError(source, key, "graph names must be non-empty strings")
        if not isinstance(edges, (list, tuple)) or not edges:
            raise ConfigError(source, key, f"must be a non-empty list of [node, node] edges, got {edges!r}")
        es = []
        for i, e in enumerate(edges):
            if not isinstance(e, (list, tuple)) or len(e) != 2 or not all(isinstance(x, str) for x in e):
                raise ConfigError(source, f"{key}[{i}]", f"must be a pair of node names like [H, D1], got {e!r}")
            es.append((e[0], e[1]))
        out[name] = tuple(es)
    return out


@dataclass(frozen=True)
class ControlParams:
    impedance: ImpedanceParams = field(default_factory=ImpedanceParams)
    apf: ApfParams = field(default_factory=ApfParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    formation: FormationParams = field(default_factory=FormationParams)
    graphs: dict = field(default_factory=dict)
    follow: FollowParams = field(default_factory=FollowParams)
    source: str = "defaults"

    @classmethod
    def from_dict(cls, d, source="swarm.yaml", ignore_unknown_sections=False):
        """Parse the control sections of a config mapping. With ignore_unknown_sections, other top-level
        keys (other parts' sections of swarm.yaml) are left alone; otherwise they are refused."""
        d = _mapping(source, "(top level)", d)
        if not ignore_unknown_sections:
            unknown_keys(source, "", d, SECTIONS)
        p = cls(impedance=ImpedanceParams.from_dict(d.get("impedance"), source),
                apf=ApfParams.from_dict(d.get("apf"), source),
                safety=SafetyParams.from_dict(d.get("safety"), source),
                formation=FormationParams.from_dict(d.get("formation"), source),
                graphs=_graphs(d.get("graphs"), source),
                follow=FollowParams.from_dict(d.get("follow"), source),
                source=source)
        from dandelion.core.topology import BUILTIN  # late: topology imports params for nothing, keep one way
        for name in p.graphs:
            if name in BUILTIN or name in ("apf", "rigid"):
                raise ConfigError(source, f"graphs.{name}", "clashes with a built-in controller name "
                                  f"({', '.join(sorted(BUILTIN) + ['apf', 'rigid'])})")
        return p

    def with_(self, **kw) -> "ControlParams":
        return replace(self, **kw)
