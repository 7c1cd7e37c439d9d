"""CRTP port 5 (logging) of the software Crazyflie: the log TOC, log blocks (create/append V1 and V2,
start with a period in 10 ms, stop, delete, reset) and their data packets, as log.c answers them.

Errors: ENOENT (unknown block or variable), EEXIST (block id in use), ENOMEM (more than 16 blocks),
E2BIG (more than 26 value bytes). Data ``[block, 24-bit ms since boot, values]`` on a per-block deadline
grid; values come from the firmware's model (``fw.log_values``), integers clamped to their type.
"""
from dataclasses import dataclass
import struct

from . import protocol as P

LOG_MAX_BLOCKS = 16
LOG_MAX_PAYLOAD = 26


@dataclass
class LogBlock:
    block_id: int
    items: list            # (toc index, fetch type code)
    period_s: float = 0.0
    started: bool = False
    next_due: float = 0.0

    def size(self) -> int:
        return sum(struct.calcsize(P.LOG_TYPES[t]) for _, t in self.items)


class LogPort:
    """Port 5 of one drone."""

    def __init__(self, fw):
        self.fw = fw
        self.blocks = {}

    def handle(self, ch, p, now):
        if ch == 0:
            return self.fw._toc(self.fw.log_toc, P.PORT_LOGGING, p)
        if ch != 1:
            return []
        cmd = p[0]

        def reply(block, err):
            return [P.packet(P.PORT_LOGGING, 1, bytes([cmd, block & 0xFF, err]))]

        if cmd == 5:                                   # reset
            self.blocks.clear()
            return [P.packet(P.PORT_LOGGING, 1, bytes([5, 0, 0]))]
        block = p[1]
        if cmd in (6, 7, 0, 1):                        # create / append (V2: u16 ids; V1: u8 ids)
            v2 = cmd in (6, 7)
            step = 3 if v2 else 2
            raw = p[2:]
            if len(raw) % step:
                return reply(block, P.E2BIG)
            items = []
            for k in range(0, len(raw), step):
                t = raw[k] & 0x0F
                vid = struct.unpack_from("<H", raw, k + 1)[0] if v2 else raw[k + 1]
                if vid >= len(self.fw.log_toc) or t not in P.LOG_TYPES:
                    return reply(block, P.ENOENT)
                items.append((vid, t))
            if cmd in (6, 0):
                if block in self.blocks:
                    return reply(block, P.EEXIST)
                if len(self.blocks) >= LOG_MAX_BLOCKS:
                    return reply(block, P.ENOMEM)
                b = LogBlock(block, items)
                if b.size() > LOG_MAX_PAYLOAD:
                    return reply(block, P.E2BIG)
                self.blocks[block] = b
                return reply(block, 0)
            b = self.blocks.get(block)
            if b is None:
                return reply(block, P.ENOENT)
            if LogBlock(block, b.items + items).size() > LOG_MAX_PAYLOAD:
                return reply(block, P.E2BIG)
            b.items.extend(items)
            return reply(block, 0)
        b = self.blocks.get(block)
        if cmd == 3:                                   # start [03, block, period in 10 ms]
            if b is None:
                return reply(block, P.ENOENT)
            period = p[2] if len(p) > 2 else 0
            b.period_s = max(1, period) * 0.010
            b.started = True
            b.next_due = now + b.period_s
            return reply(block, 0)
        if cmd == 4:                                   # stop
            if b is None:
                return reply(block, P.ENOENT)
            b.started = False
            return reply(block, 0)
        if cmd == 2:                                   # delete
            if b is None:
                return reply(block, P.ENOENT)
            del self.blocks[block]
            return reply(block, 0)
        self.fw._warn(("logcmd", cmd), "unsupported log command %d", cmd)
        return []

    def due_packets(self, now: float):
        """Log data packets due at ``now``: [block, 24-bit ms timestamp, values...] on 5:2."""
        out = []
        for b in self.blocks.values():
            if not b.started or now < b.next_due:
                continue
            # Deadline scheduled on the block's own grid; if far behind, skip ahead instead of bursting.
            b.next_due += b.period_s
            if b.next_due < now - b.period_s:
                b.next_due = now + b.period_s
            vals = self.fw.log_values([vid for vid, _ in b.items])
            ts = int((now - self.fw.boot_time_s) * 1000) & 0xFFFFFF
            body = bytearray((b.block_id, ts & 0xFF, (ts >> 8) & 0xFF, (ts >> 16) & 0xFF))
            for (vid, t), v in zip(b.items, vals):
                fmt = P.LOG_TYPES[t]
                if fmt not in ("<f", "<e"):
                    v = int(v)
                    bits = 8 * struct.calcsize(fmt)
                    v = max(-(1 << (bits - 1)), min((1 << (bits - 1)) - 1, v)) if fmt.islower() else \
                        max(0, min((1 << bits) - 1, v))
                try:
                    body += struct.pack(fmt, v)
                except (OverflowError, struct.error):
                    body += struct.pack(fmt, 0)
            out.append(P.packet(P.PORT_LOGGING, 2, bytes(body)))
        return out
