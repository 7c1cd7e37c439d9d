"""Frame decoding/encoding and the protocol-level ``fragment`` op (docs/rosbridge-protocol.md "Frames", "Ops").

No I/O: bytes or text in, dicts out; dicts out, text out.
"""
import json
import math

_dumps = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode
# For a client that asked for nonfinite=literal: NaN, Infinity, -Infinity tokens (Newtonsoft.Json and
# Python's json read them; strict JSON readers such as JSON.parse do not).
encode_literal = json.JSONEncoder(separators=(",", ":"), ensure_ascii=True, allow_nan=True).encode


class FrameError(ValueError):
    """A frame that cannot be used; ``id`` is the frame's id when it could be read."""

    def __init__(self, msg, frame_id=None):
        super().__init__(msg)
        self.id = frame_id


def encode(obj):
    """A frame dict -> JSON text. ASCII only (ROS# decodes incoming frames as ASCII), never NaN/Infinity
    (the converters already replace them as the client chose; anything else echoed back, e.g. an id a
    Python client wrote as [NaN], becomes null here)."""
    try:
        return _dumps(obj)
    except ValueError:
        return _dumps(_finite(obj))


def _finite(v):
    if isinstance(v, float):
        return v if v - v == 0.0 else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def decode(data, max_bytes):
    """A websocket message (text, or binary ASCII/UTF-8 JSON as ROS# sends) -> a frame dict with an 'op'.
    Raises FrameError with a message the client can act on."""
    if len(data) > max_bytes:
        raise FrameError(f"frame of {len(data)} bytes exceeds the maximum of {max_bytes} bytes")
    if isinstance(data, (bytes, bytearray, memoryview)):
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as e:
            raise FrameError(f"binary frame is not UTF-8/ASCII JSON ({e}); CBOR/BSON are not supported") \
                from None
    try:
        obj = json.loads(data)
    except ValueError as e:
        raise FrameError(f"invalid JSON: {e}") from None
    if not isinstance(obj, dict):
        raise FrameError(f"a frame must be a JSON object, got {type(obj).__name__}")
    op = obj.get("op")
    if not isinstance(op, str) or not op:
        raise FrameError("frame has no 'op' field" if op is None else f"'op' must be a string, got {op!r}",
                         _id_of(obj))
    return obj


def _id_of(obj):
    i = obj.get("id")
    return i if isinstance(i, (str, int)) and not isinstance(i, bool) else None


def status(level, msg, frame_id=None):
    f = {"op": "status", "level": level, "msg": msg}
    if frame_id is not None:
        f["id"] = frame_id
    return f


def split(text, fragment_size, frame_id):
    """Outgoing protocol fragmentation: JSON text -> fragment frames (texts), or [text] when it fits.
    ``total`` is an integer and ``id`` is never empty (rosbridge sends a float total and id 0 for id-less
    messages, which roslibjs drops)."""
    if fragment_size is None or fragment_size <= 0 or len(text) <= fragment_size:
        return [text]
    total = int(math.ceil(len(text) / fragment_size))
    return [encode({"op": "fragment", "id": frame_id, "data": text[i * fragment_size:(i + 1) * fragment_size],
                    "num": i, "total": total}) for i in range(total)]


class Reassembler:
    """Incoming ``fragment`` frames of one client, per id, ordered by ``num``. Bounded: at most
    ``max_messages`` messages in flight and ``max_bytes`` per message (the maximum frame size)."""

    def __init__(self, max_bytes, max_messages=32):
        self.max_bytes = max_bytes
        self.max_messages = max_messages
        self._pending = {}  # id -> [total, {num: data}, bytes]

    def add(self, frame):
        """Returns the reassembled JSON text when this fragment completes a message, else None.
        Raises FrameError for a malformed fragment (and forgets that id)."""
        fid = frame.get("id")
        num, total, data = frame.get("num"), frame.get("total"), frame.get("data")
        if isinstance(total, float) and total.is_integer():
            total = int(total)  # rosbridge_suite sends total as a float
        if fid is None or fid == "" or isinstance(fid, (bool, dict, list)):
            raise FrameError("fragment needs a non-empty 'id'")
        if not isinstance(total, int) or isinstance(total, bool) or total < 1:
            self._pending.pop(fid, None)
            raise FrameError(f"fragment 'total' must be a positive integer, got {total!r}", fid)
        if not isinstance(num, int) or isinstance(num, bool) or not 0 <= num < total:
            self._pending.pop(fid, None)
            raise FrameError(f"fragment 'num' must be an integer in [0, {total}), got {num!r}", fid)
        if not isinstance(data, str):
            self._pending.pop(fid, None)
            raise FrameError("fragment 'data' must be a string", fid)
        entry = self._pending.get(fid)
        if entry is None:
            if len(self._pending) >= self.max_messages:
                raise FrameError(f"more than {self.max_messages} fragmented messages in flight", fid)
            entry = self._pending[fid] = [total, {}, 0]
        if entry[0] != total:
            del self._pending[fid]
            raise FrameError(f"fragment 'total' changed from {entry[0]} to {total}", fid)
        if num not in entry[1]:
            entry[2] += len(data)
        entry[1][num] = data
        if entry[2] > self.max_bytes:
            del self._pending[fid]
            raise FrameError(f"fragmented message exceeds the maximum of {self.max_bytes} bytes", fid)
        if len(entry[1]) < total:
            return None
        del self._pending[fid]
        return "".join(entry[1][i] for i in range(total))

    def __len__(self):
        return len(self._pending)
