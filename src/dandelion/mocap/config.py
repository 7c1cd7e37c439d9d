"""The mocap node's parameters, validated once; errors are dandelion.config.ConfigError naming the key.

``MocapConfig.from_params(d)`` takes the node's private parameters as a dict (keys without the ``~``):
type (required), hostname, options, rate, frame_id, frame_timeout_s, connect_timeout_s, backoff_s,
backoff_max_s, direct_write. ``options`` is handed to motioncapture.connect as a dict of strings: numbers become their
decimal text, booleans "true"/"false"; nested values are refused. ``hostname`` goes in as
options["hostname"] (libmotioncapture's key) unless options already holds one.
"""
import re
from dataclasses import dataclass, field

from dandelion.config import ConfigError, number, unknown_keys

# What the motioncapture 1.1 wheel on PyPI is built with; other names are refused by the library itself.
KNOWN_TYPES = ("vicon", "optitrack", "qualisys", "vrpn", "mock")
KEYS = ("type", "hostname", "options", "rate", "frame_id", "frame_timeout_s", "connect_timeout_s",
        "backoff_s", "backoff_max_s", "direct_write")


def _option_text(source, key, v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (str, int, float)):
        return str(v)
    raise ConfigError(source, key, f"must be a string, number or boolean, got {type(v).__name__} {v!r}")


def mock_rigid_bodies(text: str) -> str:
    """The mock backend's rigid_bodies list with ';' between bodies, as libmotioncapture 1.1 parses it
    ("name(x,y,z,qw,qx,qy,qz);name(...)"); bodies separated by spaces or commas are accepted too (the
    library would silently keep only the first)."""
    return re.sub(r"\)\s*[;,]?\s*(?=[^\s;,)])", ");", text.strip())


@dataclass(frozen=True)
class MocapConfig:
    type: str
    hostname: str = "localhost"
    options: dict = field(default_factory=dict)
    rate_hz: float = 0.0             # 0: every frame the system sends
    frame_id: str = "world"
    frame_timeout_s: float = 1.0     # no frame for this long: the connection counts as lost
    connect_timeout_s: float = 10.0  # connect() that has not finished by then is given up
    backoff_s: float = 0.5           # first wait before reconnecting; doubles up to backoff_max_s
    backoff_max_s: float = 8.0
    direct_write: bool = True        # publish writes to the subscribers' sockets itself (no writer threads)

    @property
    def connect_options(self) -> dict:
        """The dict handed to motioncapture.connect."""
        opts = dict(self.options)
        opts.setdefault("hostname", self.hostname)
        return opts

    @property
    def description(self) -> str:
        return "mock" if self.type == "mock" else f"{self.type} at {self.connect_options['hostname']}"

    @classmethod
    def from_params(cls, d: dict, source: str = "mocap node params"):
        if not isinstance(d, dict):
            raise ConfigError(source, "(params)", f"must be a mapping, got {type(d).__name__}")
        unknown_keys(source, "", d, KEYS)
        kind = d.get("type")
        if not isinstance(kind, str) or not kind.strip():
            raise ConfigError(source, "type", f"is required: one of {', '.join(KNOWN_TYPES)} (got {kind!r})")
        kind = kind.strip().lower()
        if kind not in KNOWN_TYPES:
            raise ConfigError(source, "type", f"unknown motion capture type {kind!r}; "
                                              f"motioncapture 1.1 knows {', '.join(KNOWN_TYPES)}")
        hostname = d.get("hostname", "localhost")
        if not isinstance(hostname, str) or not hostname.strip():
            raise ConfigError(source, "hostname", f"must be a non-empty string, got {hostname!r}")
        options = d.get("options", {})
        if options is None or options == "":
            options = {}
        if not isinstance(options, dict):
            raise ConfigError(source, "options", f"must be a mapping (a dict for motioncapture.connect), "
                                                 f"got {type(options).__name__} {options!r}")
        opts = {str(k): _option_text(source, f"options.{k}", v) for k, v in options.items()}
        if kind == "mock" and "rigid_bodies" in opts:
            opts["rigid_bodies"] = mock_rigid_bodies(opts["rigid_bodies"])
        frame_id = d.get("frame_id", "world")
        if not isinstance(frame_id, str) or not frame_id:
            raise ConfigError(source, "frame_id", f"must be a non-empty string, got {frame_id!r}")
        nums = {k: number(source, k, d[k], positive=True) for k in
                ("frame_timeout_s", "connect_timeout_s", "backoff_s", "backoff_max_s") if k in d}
        rate = number(source, "rate", d.get("rate", 0.0), nonneg=True)
        direct = d.get("direct_write", True)
        if not isinstance(direct, bool):
            raise ConfigError(source, "direct_write", f"must be true or false, got {direct!r}")
        cfg = cls(type=kind, hostname=hostname.strip(), options=opts, rate_hz=rate, frame_id=frame_id,
                  direct_write=direct, **nums)
        if cfg.backoff_max_s < cfg.backoff_s:
            raise ConfigError(source, "backoff_max_s", f"must be >= backoff_s ({cfg.backoff_s}), "
                                                       f"got {cfg.backoff_max_s}")
        return cfg
