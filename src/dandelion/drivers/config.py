"""crazyflies.yaml (Crazyswarm's keys plus `uri`, `finger` and `hand`) and the driver's settings, as typed dataclasses.

Loaded once and validated once (docs/design.md "Configuration"): every error is a dandelion.config.ConfigError
that names the file and the key, e.g. ``crazyflies.yaml: crazyflies[1].channel: must be <= 125, got 130``.
"""
import re
import string
from dataclasses import dataclass, replace
from typing import Dict, List, Optional, Tuple

from dandelion.config import ConfigError, load_yaml, number, unknown_keys, vector3
from dandelion.core.params import _param, _section

# Crazyswarm builds radio URIs from the channel and the id (pycrazyswarm: "radio://0/{channel}/2M/E7E7E7E7{id:02X}").
# With several channels, Crazyswarm gives each channel its own Crazyradio: {radio} is the channel's rank among the
# file's distinct channels in order of first appearance (0 for a single-channel swarm).
RADIO_URI_TEMPLATE = "radio://{radio}/{channel}/2M/E7E7E7E7{id:02X}"
# The software Crazyflies listen on one UDP port per drone, from cflib's scan base (docs/crtp.md "Transport").
SIM_URI_TEMPLATE = "udp://127.0.0.1:{port}"
SIM_BASE_PORT = 19850
# base_port 0: the software Crazyflies bind free UDP ports, and only the sim node knows which (its ~uris).
FREE_PORTS = 0
URI_SCHEMES = ("radio", "udp", "usb", "serial", "tcp")
TEMPLATE_FIELDS = {"id", "channel", "index", "port", "radio"}
DRONE_KEYS = ("id", "channel", "initialPosition", "type", "finger", "hand", "uri")
TOP_KEYS = ("crazyflies", "uri_template", "base_port", "crazyflieTypes")
VIBRATION_ACTUATORS = ("auto", "stock", "modified")


@dataclass(frozen=True)
class CrazyflieConfig:
    """One drone. initial_position_m is in the world frame (m); uri is the resolved cflib URI.

    hand: the hand (config/hands.yaml) whose `finger` this drone serves; "" = the first (default) hand.
    radio: the Crazyradio the drone shares with the others of its channel (0, 1, ... by first appearance)."""
    id: int
    channel: int
    initial_position_m: Tuple[float, float, float]
    type: str
    finger: str
    uri: str
    hand: str = ""
    radio: int = 0

    @property
    def name(self) -> str:
        """Crazyswarm's name, cf<id> (also the vicon subject and the ROS namespace)."""
        return f"cf{self.id}"


@dataclass(frozen=True)
class SwarmConfig:
    source: str
    crazyflies: Tuple[CrazyflieConfig, ...]
    uri_template: str
    base_port: int

    @property
    def names(self) -> List[str]:
        return [c.name for c in self.crazyflies]

    @property
    def uris(self) -> List[str]:
        return [c.uri for c in self.crazyflies]

    def by_name(self) -> Dict[str, CrazyflieConfig]:
        return {c.name: c for c in self.crazyflies}

    @property
    def radios(self) -> Tuple[int, ...]:
        """The radios the drones use, in order (0 .. number of distinct channels - 1)."""
        return tuple(sorted({c.radio for c in self.crazyflies}))

    def on_radio(self, radio: int) -> "SwarmConfig":
        """The same file restricted to the drones of one radio (one crazyflie node process per radio)."""
        drones = tuple(c for c in self.crazyflies if c.radio == radio)
        if not drones:
            raise ConfigError(self.source, "radio", f"no drone uses radio {radio} (radios: "
                                                    f"{', '.join(map(str, self.radios))})")
        return replace(self, crazyflies=drones)


def _integer(source, key, value, lo=None, hi=None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(source, key, f"must be an integer, got {value!r}")
    number(source, key, value, lo=lo, hi=hi)
    return int(value)


def _text(source, key, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(source, key, f"must be a non-empty string, got {value!r}")
    return value.strip()


def check_uri(source: str, key: str, uri: str) -> str:
    """A cflib URI with a known scheme; udp:// needs host:port (cflib's UdpDriver parses exactly that)."""
    uri = _text(source, key, uri)
    m = re.match(r"^([a-z]+)://(.+)$", uri)
    if not m or m.group(1) not in URI_SCHEMES:
        raise ConfigError(source, key, f"bad URI {uri!r}: expected one of "
                                       f"{', '.join(s + '://' for s in URI_SCHEMES)}")
    if m.group(1) == "udp" and not re.match(r"^[^:/]+:\d{1,5}$", m.group(2)):
        raise ConfigError(source, key, f"bad URI {uri!r}: udp URIs are udp://<host>:<port>")
    if m.group(1) == "radio" and not re.match(r"^\d+/\d+(/(250K|1M|2M)(/[0-9A-Fa-f]{10})?)?(\?.*)?$",
                                              m.group(2)):
        raise ConfigError(source, key, f"bad URI {uri!r}: radio URIs are radio://<dongle>/<channel>/<rate>/<address>")
    return uri


def check_template(source: str, key: str, template: str) -> str:
    template = _text(source, key, template)
    try:
        used = {f for _, f, _, _ in string.Formatter().parse(template) if f}
    except ValueError as exc:
        raise ConfigError(source, key, f"bad template {template!r}: {exc}") from None
    extra = used - TEMPLATE_FIELDS
    if extra:
        raise ConfigError(source, key, f"unknown field {{{sorted(extra)[0]}}} in {template!r} "
                                       f"(known: {', '.join(sorted(TEMPLATE_FIELDS))})")
    return template


def load_crazyflies(path: str, uri_template: Optional[str] = None, base_port: Optional[int] = None,
                    data: Optional[dict] = None) -> SwarmConfig:
    """Load and validate crazyflies.yaml.

    uri_template/base_port override the file's (the simulation launch passes SIM_URI_TEMPLATE); a drone's
    own `uri` wins over any template. `data` may be given instead of reading `path` (path is then only named
    in errors).
    """
    src = path
    if data is None:
        data = load_yaml(path)
    unknown_keys(src, "", data, TOP_KEYS)
    if "crazyflies" not in data:
        raise ConfigError(src, "crazyflies", "missing key")
    items = data["crazyflies"]
    if not isinstance(items, list) or not items:
        raise ConfigError(src, "crazyflies", f"must be a non-empty list of drones, got {items!r}")
    tmpl = check_template(src, "uri_template",
                          uri_template if uri_template is not None else data.get("uri_template", RADIO_URI_TEMPLATE))
    port0 = _integer(src, "base_port", base_port if base_port is not None else data.get("base_port", SIM_BASE_PORT),
                     lo=1, hi=65535)
    drones, seen_ids, seen_uris, radios = [], {}, {}, {}
    for i, item in enumerate(items):
        k = f"crazyflies[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(src, k, f"must be a mapping, got {item!r}")
        unknown_keys(src, k, item, DRONE_KEYS)
        for req in ("id", "channel", "initialPosition"):
            if req not in item:
                raise ConfigError(src, f"{k}.{req}", "missing key")
        # Crazyswarm's radio address ends in the id as two hex digits, hence 0..255.
        cf_id = _integer(src, f"{k}.id", item["id"], lo=0, hi=255)
        if cf_id in seen_ids:
            raise ConfigError(src, f"{k}.id", f"duplicate id {cf_id} (also crazyflies[{seen_ids[cf_id]}])")
        seen_ids[cf_id] = i
        channel = _integer(src, f"{k}.channel", item["channel"], lo=0, hi=125)
        pos = vector3(src, f"{k}.initialPosition", item["initialPosition"])
        typ = _text(src, f"{k}.type", item.get("type", "default"))
        finger = _text(src, f"{k}.finger", item.get("finger", f"cf{cf_id}"))
        hand = _text(src, f"{k}.hand", item["hand"]) if "hand" in item else ""
        radio = radios.setdefault(channel, len(radios))
        if "uri" in item:
            uri = check_uri(src, f"{k}.uri", item["uri"])
        else:
            try:
                uri = tmpl.format(id=cf_id, channel=channel, index=i, port=port0 + i, radio=radio)
            except (ValueError, IndexError, KeyError) as exc:
                raise ConfigError(src, "uri_template", f"cannot format {tmpl!r}: {exc}") from None
            uri = check_uri(src, f"{k}.uri (from uri_template)", uri)
        if uri in seen_uris:
            raise ConfigError(src, f"{k}.uri", f"duplicate URI {uri} (also crazyflies[{seen_uris[uri]}])")
        seen_uris[uri] = i
        drones.append(CrazyflieConfig(cf_id, channel, pos, typ, finger, uri, hand, radio))
    return SwarmConfig(src, tuple(drones), tmpl, port0)


def radio_channels(cfg: SwarmConfig) -> Dict[int, int]:
    """Each radio's channel ({radio: channel}), in radio order."""
    return {c.radio: c.channel for c in sorted(cfg.crazyflies, key=lambda c: c.radio)}


def select_radio(cfg: SwarmConfig, radio, n_radios=None, source: str = "") -> SwarmConfig:
    """The drones one process serves: all of cfg (radio None or ""), else those of radio k (an integer).
    n_radios (optional): how many per-radio processes the launch starts; it must be the number of radios
    the file's channels make, so no drone is left without a process. ConfigError names `source`."""
    source = source or cfg.source
    if radio is None or radio == "":
        return cfg
    if isinstance(radio, bool) or not isinstance(radio, int) or radio < 0:
        raise ConfigError(source, "radio", f"must be an integer >= 0 (or unset: every drone), got {radio!r}")
    chans = radio_channels(cfg)
    if n_radios is not None and n_radios != "":
        if isinstance(n_radios, bool) or not isinstance(n_radios, int) or n_radios < 1:
            raise ConfigError(source, "n_radios", f"must be an integer >= 1, got {n_radios!r}")
        if n_radios != len(chans):
            raise ConfigError(source, "n_radios", f"{n_radios} processes started, but {cfg.source} puts its drones "
                                                  f"on {len(chans)} radio(s) (channels "
                                                  f"{', '.join(map(str, chans.values()))}): set n_radios:={len(chans)}")
    if radio not in chans:
        raise ConfigError(source, "radio", f"no drone of {cfg.source} uses radio {radio} (radios "
                                           f"{', '.join(f'{k} = channel {ch}' for k, ch in chans.items())})")
    return cfg.on_radio(radio)


def driver_base_port(base_port: Optional[int], uris_from: str, source: str) -> Optional[int]:
    """The base_port the crazyflie node builds `{port}` URIs from. FREE_PORTS (0) means the sim picks free
    ports: only the sim knows them, so `uris_from` (the sim node's namespace) must be set, and the file's
    base (None here) only fills the URIs until with_uris replaces every one. ConfigError names `source`."""
    if base_port is None or base_port != FREE_PORTS:
        return base_port
    if not uris_from:
        raise ConfigError(source, "base_port", "0 (free ports) needs uris_from: only the sim knows the ports "
                                               "it bound")
    return None


def with_uris(cfg: SwarmConfig, uris: Dict[str, str], source: str) -> SwarmConfig:
    """The same swarm with the URIs of the named drones replaced (e.g. the ports a sim picked at start-up).
    Every drone of cfg must be named; unknown names and bad URIs raise ConfigError naming `source`."""
    known = {c.name for c in cfg.crazyflies}
    extra = sorted(set(uris) - known)
    if extra:
        raise ConfigError(source, extra[0], f"no such drone in {cfg.source} (have {', '.join(sorted(known))})")
    missing = sorted(known - set(uris))
    if missing:
        raise ConfigError(source, missing[0], "no URI given for this drone")
    drones = tuple(replace(c, uri=check_uri(source, c.name, uris[c.name])) for c in cfg.crazyflies)
    return replace(cfg, crazyflies=drones)


def _boolean(source, key, v) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(source, key, f"must be true or false, got {v!r}")
    return v


def _text(source, key, v) -> str:
    if not isinstance(v, str):
        raise ConfigError(source, key, f"must be a string, got {v!r}")
    return v


def _non_negative_int(source, key, v) -> int:
    return _integer(source, key, v, lo=0)


@dataclass(frozen=True)
class DriverSettings:
    """Rates (Hz), timeouts and thresholds of the cflib driver; defaults are what the lab uses.

    Every timeout bounds a blocking cflib call or a watchdog (docs/driver.md lists what each one guards).
    """
    # re-send the latest setpoint at least this often (firmware watchdog)
    setpoint_rate_hz: float = _param(100.0, positive=True)
    extpos_rate_hz: float = _param(100.0, positive=True)  # forward mocap poses to a drone at most this often
    pose_log_period_s: float = _param(0.02, positive=True)  # log block: estimated pose
    status_log_period_s: float = _param(0.1, positive=True)  # log block: battery, pm.state, supervisor.info
    connect_timeout_s: float = _param(10.0, positive=True)  # link + TOCs (uncached radio TOCs: ~5 s per drone)
    params_timeout_s: float = _param(10.0, positive=True)  # all param values downloaded after connect
    param_set_timeout_s: float = _param(2.0, positive=True)  # one confirmed param write at connect
    link_timeout_s: float = _param(0.5, positive=True)  # no packet for this long: the link is dead (watchdog)
    # no new setpoint while streaming: hold position via the HL commander
    setpoint_timeout_s: float = _param(0.5, positive=True)
    hold_land_timeout_s: float = _param(5.0, positive=True)  # still no setpoint this long after the hold: land
    # landing used by the driver itself (timeouts, battery critical)
    land_duration_s: float = _param(3.0, positive=True)
    # A stream takes a drone back from a retakable land only when issued more than this after the land
    # arrived, and never when issued more than this ahead of the driver's clock: it covers how far the
    # streaming host's clock may run ahead of this one (docs/driver.md "Taking a drone back from its land").
    land_take_back_margin_s: float = _param(0.1, nonneg=True)
    # one upload_trajectory: the memory write confirmed (31 pieces ~ 70 packets)
    trajectory_upload_timeout_s: float = _param(5.0, positive=True)
    battery_low_v: float = _param(3.4, positive=True)
    battery_critical_v: float = _param(3.1, positive=True)
    land_on_battery_critical: bool = _param(True, _boolean)
    # A drone on a stream when its battery goes critical: its streamer (the swarm node moves it out of the
    # hand's column, then lands it) has this long to land it before the driver's own land; 0: land at once.
    battery_land_defer_s: float = _param(4.0, nonneg=True)
    # lowest frequency the buzzer deck renders itself (docs/crtp.md)
    vibration_min_firmware_hz: float = _param(5.0, positive=True)
    # sound.freq while a gated pulse is on (firmware default)
    vibration_gate_carrier_hz: int = _param(4000, _non_negative_int)
    # sound.effect of the constant tone (docs/crtp.md: 12, not 11)
    vibration_effect: int = _param(12, _non_negative_int)
    # Which vibromotor interface to use (docs/crtp.md "The buzzer deck"; the driver reports which one a
    # drone uses): auto = the modified firmware's vibro.freq when the drone's param TOC has it, else the
    # stock buzzer deck; stock = always sound.* (+ host gating); modified = vibro.freq or no vibration (an
    # event says why).
    vibration_actuator: str = _param("auto", _text)
    # vibro.freq range of the dandelion firmware (docs/sim.md)
    vibration_modified_min_hz: float = _param(0.5, positive=True)
    vibration_modified_max_hz: float = _param(500.0, positive=True)
    # The modified firmware's drive shaping, written at connect (docs/haptics.md "The vibromotor"): overdrive for
    # this long at each onset, reverse drive for this long at each offset; 0 = off. 40 ms each suit the default
    # motor (PMD 305-000): the kick takes it from rest to the 100 Hz texture's steady speed (felt at 38 ms), the
    # brake from rated speed to ~0.2 of it without spinning it backwards.
    vibration_kick_ms: int = _param(40, _non_negative_int)
    vibration_brake_ms: int = _param(40, _non_negative_int)
    toc_cache_dir: str = _param("", _text)  # empty: no TOC cache
    estimator: int = _param(2, _non_negative_int)  # stabilizer.estimator: 2 = Kalman, needed for extpos
    watchdog_period_s: float = _param(0.05, positive=True)

    @classmethod
    def from_dict(cls, source: str, data: dict, section: str = "driver") -> "DriverSettings":
        """Settings from a mapping (ROS params or YAML); unknown keys and bad values raise ConfigError."""
        s = _section(cls, source, section, dict(data or {}))
        if s.battery_critical_v >= s.battery_low_v:
            raise ConfigError(source, f"{section}.battery_critical_v",
                              f"must be below battery_low_v ({s.battery_low_v}), got {s.battery_critical_v}")
        if s.vibration_actuator not in VIBRATION_ACTUATORS:
            raise ConfigError(source, f"{section}.vibration_actuator",
                              f"must be one of {', '.join(VIBRATION_ACTUATORS)}, got {s.vibration_actuator!r}")
        if s.vibration_modified_min_hz >= s.vibration_modified_max_hz:
            raise ConfigError(source, f"{section}.vibration_modified_min_hz",
                              f"must be below vibration_modified_max_hz ({s.vibration_modified_max_hz}), "
                              f"got {s.vibration_modified_min_hz}")
        for name in ("vibration_kick_ms", "vibration_brake_ms"):
            if getattr(s, name) > 1000:
                raise ConfigError(source, f"{section}.{name}", f"must be 0..1000 ms (the firmware's range), "
                                                               f"got {getattr(s, name)}")
        for name in ("pose_log_period_s", "status_log_period_s"):
            v = getattr(s, name)
            if not 0.01 <= v <= 2.54:  # docs/crtp.md "Log blocks": periods 10 ms .. 2.54 s
                raise ConfigError(source, f"{section}.{name}", f"must be within 0.01..2.54 s, got {v}")
        return s
