"""The ROS-TCP-Connector wire format, both ways, without I/O.

A frame is a little-endian u32 length and that many bytes of UTF-8 *destination* (a topic, a service, or a
system command starting with ``__``), then a u32 length and that many bytes of *payload*: a ROS 1 serialized
message, or UTF-8 JSON for a system command. Eight zero bytes (empty destination, empty payload) are a
keepalive. The connector may end a destination with NUL bytes; they are not part of the name.
"""
import json
import struct

KEEPALIVE = b"\x00" * 8
MAX_DESTINATION_BYTES = 4096  # ROS names are far shorter; a longer length is garbage, not a name
_U32 = struct.Struct("<I")


class FrameError(Exception):
    """The byte stream cannot be read on (a length over the limit): the connection must be closed."""


def encode(destination, payload):
    """One frame: ``destination`` (str) and ``payload`` (bytes)."""
    dest = destination.encode()
    return b"".join((_U32.pack(len(dest)), dest, _U32.pack(len(payload)), payload))


def command(name, params):
    """A system command frame: ``name`` (``__log``, ``__request``, ...) with ``params`` (a dict) as JSON."""
    return encode(name, json.dumps(params, separators=(",", ":")).encode())


def parse_command(payload):
    """A system command's JSON payload -> dict. ValueError naming the problem. An empty payload is {}."""
    if not payload:
        return {}
    try:
        params = json.loads(payload.decode())
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"payload is not UTF-8 JSON ({e})") from None
    if not isinstance(params, dict):
        raise ValueError(f"payload must be a JSON object, got {type(params).__name__}")
    return params


class Decoder:
    """Bytes in as they arrive, whole frames out. ``feed(data)`` -> [(destination, payload)]; a destination
    that is not UTF-8 comes out as None (the frame is skippable: its lengths were sound). Raises FrameError
    for a destination longer than MAX_DESTINATION_BYTES or a payload longer than ``max_payload_bytes``;
    after that the stream is out of step and nothing more can be read."""

    def __init__(self, max_payload_bytes):
        self.max_payload_bytes = max_payload_bytes
        self._buf = bytearray()
        self.failed = None

    def buffered(self):
        return len(self._buf)

    def feed(self, data):
        if self.failed:
            raise FrameError(self.failed)
        buf = self._buf
        buf += data
        out = []
        pos = 0
        n = len(buf)
        while n - pos >= 4:
            (dlen,) = _U32.unpack_from(buf, pos)
            if dlen > MAX_DESTINATION_BYTES:
                self.failed = (f"destination length {dlen} exceeds {MAX_DESTINATION_BYTES} bytes "
                               "(not a ROS-TCP-Connector frame?)")
                break
            if n - pos < 8 + dlen:
                break
            (plen,) = _U32.unpack_from(buf, pos + 4 + dlen)
            if plen > self.max_payload_bytes:
                self.failed = (f"payload length {plen} exceeds max_frame_bytes ({self.max_payload_bytes})")
                break
            end = pos + 8 + dlen + plen
            if n < end:
                break
            raw = bytes(buf[pos + 4:pos + 4 + dlen])
            try:
                dest = raw.decode().rstrip("\x00")
            except UnicodeDecodeError:
                dest = None
            out.append((dest, bytes(buf[pos + 8 + dlen:end])))
            pos = end
        del buf[:pos]
        if self.failed:
            buf.clear()
            if not out:
                raise FrameError(self.failed)
        return out
