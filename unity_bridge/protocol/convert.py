"""ROS message <-> JSON conversion for the rosbridge v2 protocol (docs/rosbridge-protocol.md "Message conversion").

Works on genpy message classes through their ``__slots__`` and ``_slot_types`` only, so it needs no rospy
(genpy is ROS's pure-Python message runtime). One converter pair is generated per message type and cached:
the per-frame path is a single call into straight-line generated code, no type-string parsing.

Rules (as rosbridge_library does, plus range checks, errors that name the field, and the choices of
docs/bridge.md "Non-finite floats"):
- ``time``/``duration`` <-> ``{"secs": int, "nsecs": int}`` (ROS 2's ``sec``/``nanosec`` and ``"now"`` are
  accepted inbound).
- ``uint8[]``, ``uint8[N]``, ``char[]`` (and ``char[N]``) -> base64 text; inbound base64 text or a list of
  ints 0..255.
- other arrays <-> lists; a fixed-size array must have exactly N elements.
- a non-finite float (NaN, +-Inf) outbound, by the variant's ``nonfinite`` choice: ``null`` (the default,
  as rosbridge; JSON has no NaN), ``finite`` (NaN -> 0, +-Inf -> the largest finite value of the field's
  type: every JSON reader, ROS#'s two serializers included, takes it) or ``literal`` (the float itself,
  for an encoder that writes ``NaN``/``Infinity`` tokens); the caller is told through ``on_nonfinite``.
  Inbound ``null`` for a float field -> NaN.
- ``time``/``duration`` outbound as ``{"secs", "nsecs"}`` or, in the ``ros2`` variant (a client that names
  types ``pkg/msg/Type``, as ROS#'s ROS 2 build does), ``{"sec", "nanosec"}``.
- ints are accepted for float fields, floats are not accepted for int fields; ints are range-checked.
- an unknown field or a wrong JSON type raises ConversionError naming the field path; missing fields keep
  their defaults; a ``std_msgs/Header`` whose stamp is omitted (or that is omitted) gets ``now()``.
"""
import base64
import binascii
import math
import threading

import genpy

INT_RANGES = {
    "int8": (-2 ** 7, 2 ** 7 - 1), "uint8": (0, 2 ** 8 - 1), "byte": (-2 ** 7, 2 ** 7 - 1),
    "char": (0, 2 ** 8 - 1), "int16": (-2 ** 15, 2 ** 15 - 1), "uint16": (0, 2 ** 16 - 1),
    "int32": (-2 ** 31, 2 ** 31 - 1), "uint32": (0, 2 ** 32 - 1),
    "int64": (-2 ** 63, 2 ** 63 - 1), "uint64": (0, 2 ** 64 - 1),
}
FLOAT_TYPES = {"float32", "float64"}
BYTE_ARRAY_BASES = {"uint8", "char"}
HEADER_TYPES = {"std_msgs/Header", "Header", "roslib/Header"}
NONFINITE_CHOICES = ("null", "finite", "literal")
STAMP_FORMS = ("ros1", "ros2")
DEFAULT_VARIANT = ("ros1", "null")   # (stamp form, nonfinite choice)
FLOAT_MAX = {"float32": 3.4028234663852886e38, "float64": 1.7976931348623157e308}


class ConversionError(ValueError):
    """A JSON value does not fit the message field; the text names the field path and the problem."""


def parse_slot_type(slot_type):
    """'float64[36]' -> ('float64', True, 36); 'geometry_msgs/Point[]' -> (..., True, None); 'bool' ->
    ('bool', False, None)."""
    if slot_type.endswith("]"):
        base, _, n = slot_type[:-1].partition("[")
        return base, True, (int(n) if n else None)
    return slot_type, False, None


def _json_kind(v):
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


class Converters:
    """Per-type cached converters. ``resolve(type_name) -> genpy message class`` finds nested types;
    ``now() -> genpy.Time`` stamps headers; ``on_nonfinite(type_name, field_path)`` is told about every
    NaN/Inf turned into null (ROS# cannot read null doubles, so the bridge logs it)."""

    def __init__(self, resolve, now=None, on_nonfinite=None):
        self._resolve = resolve
        self._now = now or (lambda: genpy.Time(0, 0))
        self._on_nonfinite = on_nonfinite or (lambda type_name, path: None)
        self._to_json = {}                       # the default variant's converters, by class
        self._variants = {DEFAULT_VARIANT: self._to_json}
        self._from_json = {}
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ ROS -> JSON
    def to_json(self, msg, variant=DEFAULT_VARIANT):
        """A genpy message -> a JSON-ready dict; ``variant`` = (stamp form, nonfinite choice). Only the
        ``literal`` choice leaves NaN/Inf in it."""
        cache = self._to_json if variant is DEFAULT_VARIANT else self._variants.get(variant)
        f = cache.get(type(msg)) if cache is not None else None
        if f is None:
            f = self._compile_to_json(type(msg), variant)
        return f(msg)

    def _compile_to_json(self, cls, variant=DEFAULT_VARIANT):
        with self._lock:
            stamps, nonfinite = variant
            if stamps not in STAMP_FORMS or nonfinite not in NONFINITE_CHOICES:
                raise ValueError(f"unknown conversion variant {variant!r} (stamps: {STAMP_FORMS}, "
                                 f"nonfinite: {NONFINITE_CHOICES})")
            cache = self._variants.setdefault(variant, {})
            f = cache.get(cls)
            if f is not None:
                return f
            ns = {"_b64": _b64_out, "_t": _time_out_ros2 if stamps == "ros2" else _time_out,
                  "_str": _str_out, "_strs": _str_list_out, "_type": cls._type}
            for base in FLOAT_TYPES:
                ns[f"_flt_{base}"], ns[f"_fl_{base}"] = self._float_writers(nonfinite, FLOAT_MAX[base])
            lines = ["def to_json(m):", "    return {"]
            for i, (slot, st) in enumerate(zip(cls.__slots__, cls._slot_types)):
                base, is_array, _ = parse_slot_type(st)
                acc = f"m.{slot}"
                if is_array and base in BYTE_ARRAY_BASES:
                    expr = f"_b64({acc})"
                elif base in FLOAT_TYPES:
                    expr = (f"_fl_{base}({acc}, _type, {slot!r})" if is_array else
                            f"_flt_{base}({acc}, _type, {slot!r})")
                elif base in INT_RANGES:
                    expr = f"list({acc})" if is_array else acc
                elif base == "bool":
                    expr = f"[bool(x) for x in {acc}]" if is_array else f"bool({acc})"
                elif base == "string":
                    expr = f"_strs({acc})" if is_array else f"_str({acc})"
                elif base in ("time", "duration"):
                    expr = f"[_t(x) for x in {acc}]" if is_array else f"_t({acc})"
                else:
                    sub = self._resolve(base)
                    # Compile nested converters now so the generated code calls them directly.
                    subf = cache.get(sub) or self._compile_to_json(sub, variant)
                    ns[f"_c{i}"] = subf
                    expr = f"[_c{i}(x) for x in {acc}]" if is_array else f"_c{i}({acc})"
                lines.append(f"        {slot!r}: {expr},")
            lines.append("    }")
            exec("\n".join(lines), ns)  # noqa: S102 -- code generated from the message definition only
            f = ns["to_json"]
            cache[cls] = f
            return f

    def _float_writers(self, nonfinite, biggest):
        """(scalar, list) writers of a float field for one nonfinite choice."""
        told = self._on_nonfinite

        def replace(x):
            if nonfinite == "null":
                return None
            if nonfinite == "literal":
                return x
            return 0.0 if x != x else (biggest if x > 0 else -biggest)

        def scalar(x, type_name, slot):
            if x - x == 0.0:  # finite (NaN - NaN and inf - inf are NaN)
                return x
            told(type_name, slot)
            return replace(x)

        def array(xs, type_name, slot):
            out = list(xs)
            for i, x in enumerate(out):
                if not (x - x == 0.0):
                    out[i] = replace(x)
                    told(type_name, f"{slot}[{i}]")
            return out
        return scalar, array

    # ------------------------------------------------------------------ JSON -> ROS
    def from_json(self, cls, obj, path=""):
        """A JSON object -> a new instance of ``cls``; raises ConversionError naming the bad field."""
        f = self._from_json.get(cls)
        if f is None:
            f = self._compile_from_json(cls)
        return f(obj, path)

    def _compile_from_json(self, cls):
        fields = []
        for slot, st in zip(cls.__slots__, cls._slot_types):
            fields.append((slot, self._field_reader(st, cls._type)))
        field_map = dict(fields)
        names = ", ".join(cls.__slots__) or "(none)"
        header_slots = [s for s, st in zip(cls.__slots__, cls._slot_types) if st in HEADER_TYPES]
        is_header = cls._type in HEADER_TYPES
        now = self._now
        type_name = cls._type

        def from_json(obj, path):
            if not isinstance(obj, dict):
                raise ConversionError(f"{path or type_name}: expected an object for {type_name}, "
                                      f"got {_json_kind(obj)}")
            m = cls()
            for k, v in obj.items():
                rd = field_map.get(k)
                if rd is None:
                    raise ConversionError(f"{path + '.' if path else ''}{k}: unknown field of {type_name} "
                                          f"(fields: {names})")
                setattr(m, k, rd(v, f"{path}.{k}" if path else k))
            if is_header and "stamp" not in obj:
                m.stamp = now()
            for s in header_slots:
                if s not in obj:
                    getattr(m, s).stamp = now()
            return m

        self._from_json[cls] = from_json
        return from_json

    def _field_reader(self, slot_type, owner):
        base, is_array, n = parse_slot_type(slot_type)
        if is_array and base in BYTE_ARRAY_BASES:
            return _bytes_reader(n)
        elem = self._scalar_reader(base)
        if not is_array:
            return elem

        def read_array(v, path):
            if not isinstance(v, list):
                raise ConversionError(f"{path}: expected an array of {base}, got {_json_kind(v)}")
            if n is not None and len(v) != n:
                raise ConversionError(f"{path}: expected exactly {n} elements ({base}[{n}]), got {len(v)}")
            return [elem(x, f"{path}[{i}]") for i, x in enumerate(v)]
        return read_array

    def _scalar_reader(self, base):
        if base in FLOAT_TYPES:
            def read_float(v, path):
                if isinstance(v, float):
                    return v
                if isinstance(v, int) and not isinstance(v, bool):
                    return float(v)
                if v is None:
                    return math.nan  # the inverse of NaN -> null
                raise ConversionError(f"{path}: expected a number ({base}), got {_json_kind(v)}")
            return read_float
        if base in INT_RANGES:
            lo, hi = INT_RANGES[base]

            def read_int(v, path):
                if not isinstance(v, int) or isinstance(v, bool):
                    raise ConversionError(f"{path}: expected an integer ({base}), got {_json_kind(v)}")
                if not lo <= v <= hi:
                    raise ConversionError(f"{path}: {v} is out of range for {base} [{lo}, {hi}]")
                return v
            return read_int
        if base == "bool":
            def read_bool(v, path):
                if isinstance(v, bool):
                    return v
                if isinstance(v, int) and v in (0, 1):
                    return bool(v)
                raise ConversionError(f"{path}: expected a boolean, got {_json_kind(v)}")
            return read_bool
        if base == "string":
            def read_str(v, path):
                if isinstance(v, str):
                    return v
                raise ConversionError(f"{path}: expected a string, got {_json_kind(v)}")
            return read_str
        if base in ("time", "duration"):
            kind = genpy.Time if base == "time" else genpy.Duration
            now = self._now

            def read_time(v, path):
                if v == "now" and base == "time":
                    return now()
                if not isinstance(v, dict):
                    raise ConversionError(f"{path}: expected an object {{secs, nsecs}} ({base}), got "
                                          f"{_json_kind(v)}")
                unknown = set(v) - {"secs", "nsecs", "sec", "nanosec"}
                if unknown:
                    raise ConversionError(f"{path}: unknown field(s) {sorted(unknown)} of {base} "
                                          "(fields: secs, nsecs)")
                secs = v.get("secs", v.get("sec", 0))
                nsecs = v.get("nsecs", v.get("nanosec", 0))
                for name, x in (("secs", secs), ("nsecs", nsecs)):
                    if not isinstance(x, int) or isinstance(x, bool):
                        raise ConversionError(f"{path}.{name}: expected an integer, got {_json_kind(x)}")
                lo = 0 if base == "time" else -2 ** 31
                if not lo <= secs < 2 ** 32 or not -2 ** 31 <= nsecs < 2 ** 32:
                    raise ConversionError(f"{path}: {secs}.{nsecs} is out of range for {base}")
                t = kind(secs, nsecs)  # genpy normalises nsecs >= 1e9 into secs
                return t
            return read_time
        cls = self._resolve(base)  # nested message; raises LookupError for an unknown type

        def read_msg(v, path):
            return self.from_json(cls, v, path)
        return read_msg


def _bytes_reader(n):
    def read_bytes(v, path):
        if isinstance(v, str):
            try:
                b = base64.b64decode(v, validate=True)
            except (binascii.Error, ValueError) as e:
                raise ConversionError(f"{path}: expected base64 text or an array of 0..255, "
                                      f"got a string that is not base64 ({e})") from None
        elif isinstance(v, list):
            for i, x in enumerate(v):
                if not isinstance(x, int) or isinstance(x, bool) or not 0 <= x <= 255:
                    raise ConversionError(f"{path}[{i}]: expected an integer 0..255, got "
                                          f"{x!r}" if not isinstance(x, (dict, list)) else
                                          f"{path}[{i}]: expected an integer 0..255, got {_json_kind(x)}")
            b = bytes(v)
        else:
            raise ConversionError(f"{path}: expected base64 text or an array of 0..255, got {_json_kind(v)}")
        if n is not None and len(b) != n:
            raise ConversionError(f"{path}: expected exactly {n} bytes, got {len(b)}")
        return b
    return read_bytes


def _b64_out(v):
    if isinstance(v, str):  # genpy may hold char[] as latin-1 text
        v = v.encode("latin-1")
    elif not isinstance(v, (bytes, bytearray)):
        v = bytes(v)
    return base64.b64encode(v).decode("ascii")


def _time_out(t):
    return {"secs": t.secs, "nsecs": t.nsecs}


def _time_out_ros2(t):
    return {"sec": t.secs, "nanosec": t.nsecs}


def _str_out(s):
    if isinstance(s, bytes):  # genpy leaves undecodable strings as bytes
        return s.decode("utf-8", "replace")
    return s


def _str_list_out(xs):
    return [_str_out(s) for s in xs]
