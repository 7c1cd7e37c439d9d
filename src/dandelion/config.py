"""YAML configuration: loaded once, validated once, errors that name the file and the key."""
import math
import os
import warnings

import yaml


class ConfigError(ValueError):
    """A configuration problem; the message names the file and the key."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}")


def load_yaml(path: str) -> dict:
    """Read a YAML mapping; a missing file, a syntax error or a non-mapping raises ConfigError."""
    if not os.path.exists(path):
        raise ConfigError(path, "(file)", "does not exist")
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except yaml.YAMLError as exc:
        raise ConfigError(path, "(file)", f"is not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, "(top level)", f"must be a mapping, got {type(data).__name__}")
    return data


def number(source: str, key: str, value, *, positive=False, nonneg=False, lo=None, hi=None) -> float:
    """A finite float from config, with range checks that name the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(source, key, f"must be finite, got {value!r}")
    if positive and v <= 0:
        raise ConfigError(source, key, f"must be > 0, got {value!r}")
    if nonneg and v < 0:
        raise ConfigError(source, key, f"must be >= 0, got {value!r}")
    if lo is not None and v < lo:
        raise ConfigError(source, key, f"must be >= {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise ConfigError(source, key, f"must be <= {hi}, got {value!r}")
    return v


def vector3(source: str, key: str, value) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(source, key, f"must be a list of 3 numbers, got {value!r}")
    return tuple(number(source, f"{key}[{i}]", v) for i, v in enumerate(value))


def unknown_keys(source: str, section: str, data: dict, allowed) -> None:
    """Refuse typos: a key nobody reads is an error, not a silent default."""
    extra = sorted(set(data) - set(allowed))
    if extra:
        raise ConfigError(source, f"{section}.{extra[0]}" if section else extra[0],
                          f"unknown key (known: {', '.join(sorted(allowed))})")


def renamed_keys(source: str, section: str, data: dict, renames: dict) -> dict:
    """data with each old key of ``renames`` (old -> new) under its new name: a lab's file written with the
    old spelling keeps working, with a DeprecationWarning naming the new key; both spellings is an error."""
    out = dict(data)
    for old, new in renames.items():
        if old not in out:
            continue
        where = f"{section}.{{}}" if section else "{}"
        if new in out:
            raise ConfigError(source, where.format(old), f"is the old spelling of {where.format(new)}, which is "
                                                         "also given; keep only the new one")
        warnings.warn(f"{source}: {where.format(old)} is deprecated, use {where.format(new)}", DeprecationWarning,
                      stacklevel=2)
        out[new] = out.pop(old)
    return out
