"""CRTP as the software Crazyflie speaks it (docs/crtp.md; firmware protocol version 12).

Pure helpers, no I/O: packet header packing, the log and param TOCs with their CRCs, value types.
One CRTP packet per UDP datagram: byte 0 = ``(port << 4) | 0x0C | channel``, payload <= 30 bytes,
little-endian throughout.
"""
from dataclasses import dataclass
import struct
import zlib

PROTOCOL_VERSION = 12
MAX_PAYLOAD = 30

# Ports (cflib.crtp.crtpstack.CRTPPort).
PORT_CONSOLE = 0
PORT_PARAM = 2
PORT_COMMANDER = 3
PORT_MEM = 4
PORT_LOGGING = 5
PORT_LOCALIZATION = 6
PORT_COMMANDER_GENERIC = 7
PORT_SETPOINT_HL = 8
PORT_SUPERVISOR = 9
PORT_PLATFORM = 13
PORT_LINKCTRL = 15

# Log/param TOC channel commands (V2: 16-bit ids).
TOC_CMD_ITEM_V2 = 2
TOC_CMD_INFO_V2 = 3

# errno values the firmware answers with.
ENOENT = 2
E2BIG = 7
ENOMEM = 12
EEXIST = 17

# Log variable types (cflib LogTocElement.types): code -> struct format.
LOG_TYPES = {1: "<B", 2: "<H", 3: "<I", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}
LOG_UINT8, LOG_UINT16, LOG_UINT32, LOG_INT8, LOG_INT16, LOG_INT32, LOG_FLOAT, LOG_FP16 = range(1, 9)

# Param types (cflib ParamTocElement.types); the TOC byte adds PARAM_RO (read-only), PARAM_CORE and
# PARAM_EXTENDED (the extended type, fetched with MISC_GET_EXTENDED_TYPE, says "persistent").
PARAM_TYPES = {0x08: "<B", 0x09: "<H", 0x0A: "<I", 0x00: "<b", 0x01: "<h", 0x02: "<i", 0x06: "<f"}
P_UINT8, P_UINT16, P_UINT32, P_INT8, P_INT16, P_INT32, P_FLOAT = 0x08, 0x09, 0x0A, 0x00, 0x01, 0x02, 0x06
PARAM_EXTENDED = 0x10
PARAM_CORE = 0x20
PARAM_RO = 0x40
EXTENDED_PERSISTENT = 0x01
EINVAL = 22
EACCES = 13

LINK_SOURCE = b"Bitcraze Crazyflie"
SCAN_PROBE = b"\xff"


def header(port: int, channel: int) -> int:
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(h: int):
    """(port, channel) of a header byte (the link bits 2-3 are ignored, as the firmware does)."""
    return (h >> 4) & 0x0F, h & 0x03


def packet(port: int, channel: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"CRTP payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return bytes((header(port, channel),)) + bytes(payload)


@dataclass(frozen=True)
class TocEntry:
    """One log variable or parameter: ``group.name``, its type code and (params) whether read-only,
    core (PARAM_CORE) and persistent (extended type PERSISTENT)."""
    group: str
    name: str
    type_code: int
    read_only: bool = False
    core: bool = False
    persistent: bool = False

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


class Toc:
    """An ordered TOC with stable ids (index), item payloads and a CRC over its content.

    ``kind`` is 'log' or 'param'; it salts the CRC so the two TOCs never share one (cflib caches TOCs
    by CRC in a single namespace and hangs on a collision, docs/crtp.md).
    """

    def __init__(self, kind: str, entries):
        if kind not in ("log", "param"):
            raise ValueError(f"TOC kind must be 'log' or 'param', got {kind!r}")
        self.kind = kind
        self.entries = list(entries)
        self.index = {}
        for i, e in enumerate(self.entries):
            if e.full_name in self.index:
                raise ValueError(f"{kind} TOC: duplicate entry {e.full_name}")
            if len(e.group) + len(e.name) > MAX_PAYLOAD - 6:
                raise ValueError(f"{kind} TOC: name {e.full_name} too long for one CRTP packet")
            types = LOG_TYPES if kind == "log" else PARAM_TYPES
            if e.type_code not in types:
                raise ValueError(f"{kind} TOC: {e.full_name} has unknown type code {e.type_code:#x}")
            self.index[e.full_name] = i
        self._items = [self._item_payload(i, e) for i, e in enumerate(self.entries)]
        self.crc = zlib.crc32(kind.encode() + b"".join(self._items)) & 0xFFFFFFFF

    def _item_payload(self, i: int, e: TocEntry) -> bytes:
        t = e.type_code
        if self.kind == "param":
            t |= (PARAM_RO if e.read_only else 0) | (PARAM_CORE if e.core else 0) | \
                (PARAM_EXTENDED if e.persistent else 0)
        return struct.pack("<BHB", TOC_CMD_ITEM_V2, i, t) + e.group.encode() + b"\0" + e.name.encode() + b"\0"

    def __len__(self):
        return len(self.entries)

    def item(self, i: int) -> bytes:
        return self._items[i]

    def info(self) -> bytes:
        if self.kind == "log":
            # [03, u16 count, u32 crc, u8 max blocks 16, u8 max ops 128]
            return struct.pack("<BHIBB", TOC_CMD_INFO_V2, len(self), self.crc, 16, 128)
        return struct.pack("<BHI", TOC_CMD_INFO_V2, len(self), self.crc)

    def fmt(self, i: int) -> str:
        types = LOG_TYPES if self.kind == "log" else PARAM_TYPES
        return types[self.entries[i].type_code]


def distinct_crcs(log_toc: Toc, param_toc: Toc) -> None:
    if log_toc.crc == param_toc.crc:  # astronomically unlikely with the salt, but cflib would hang
        raise ValueError("log and param TOC CRCs collide; change either TOC")
