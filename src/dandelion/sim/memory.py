"""CRTP port 4 (memory) of the software Crazyflie: the memory TOC of a bare Crazyflie 2.1 and the
firmware's read/write answers (crtp_mem.c, mem.c).

Memories in the order the firmware registers them at boot (no deck fitted):
  0  I2C EEPROM (type 0x00, 0x1FFF bytes, eeprom.c) holding the config block at address 0
  1  trajectory memory (0x12, 4096 bytes, crtp_commander_high_level.c), read by define_trajectory
  2  memory tester (0x15, 4096 bytes, mem.c): reads give addr & 0xFF, writes are checked against it
  3  deck memory (0x19, 0x10000000 * (DECK_MAX_COUNT + 1)): section 0 is the info block, version 1
     and no decks; any other section fails
  4  deck-controller DFU memory (0x20, 0x18000): status bytes read 0, the DFU area fails (no deck
     controller answers)
There is no LED memory: on a stock build the LED-ring deck registers it, and only when fitted.

Packets: settings channel 0: [1] -> [1, count]; [2, id] -> [2, id, type, u32 size, 8-byte serial];
read channel 1: [id, u32 addr, len] -> [id, u32 addr, status, data] (status 0 or EIO, no data on EIO);
write channel 2: [id, u32 addr, data] -> [id, u32 addr, status]. A write or read past a memory's end
fails with EIO and changes nothing, as the handlers check ``addr + len <= size``.
"""
import struct

from . import protocol as P

EIO = 5
MEM_TYPE_EEPROM, MEM_TYPE_TRAJ, MEM_TYPE_TESTER, MEM_TYPE_DECK_MEM, MEM_TYPE_DECKCTRL_DFU = \
    0x00, 0x12, 0x15, 0x19, 0x20
EEPROM_SIZE = 0x1FFF
TRAJECTORY_MEMORY_SIZE = 4096
MEM_TESTER_SIZE = 0x1000
DECK_MAX_COUNT = 4
DECK_MEM_SECTION = 0x10000000
DFU_OFFSET, DFU_SIZE = 0x10000, 0x8000

CONFIG_MAGIC = 0x43427830
RADIO_CHANNEL, RADIO_RATE_2M, RADIO_ADDRESS = 80, 2, 0xE7E7E7E7E7


def config_block(channel=RADIO_CHANNEL, speed=RADIO_RATE_2M, pitch_trim=0.0, roll_trim=0.0,
                 address=RADIO_ADDRESS) -> bytes:
    """The EEPROM config block v1 (configblockeeprom.c): magic, version, radio channel/speed,
    pitch/roll trim, radio address, modulo-256 checksum."""
    body = struct.pack("<IBBBffBI", CONFIG_MAGIC, 1, channel, speed, pitch_trim, roll_trim,
                       (address >> 32) & 0xFF, address & 0xFFFFFFFF)
    return body + bytes([sum(body) & 0xFF])


class Memory:
    """One memory: ``read(addr, n)`` -> bytes or None (EIO); ``write(addr, data)`` -> bool."""

    def __init__(self, mem_type: int, size: int):
        self.type = mem_type
        self.size = size

    def fits(self, addr, n):
        return addr + n <= self.size

    def read(self, addr, n):
        return None

    def write(self, addr, data):
        return False


class ByteMemory(Memory):
    """A plain byte array (the EEPROM, the trajectory memory)."""

    def __init__(self, mem_type, size, fill=0, init=b""):
        super().__init__(mem_type, size)
        self.data = bytearray([fill]) * size
        self.data[:len(init)] = init
        self.written = bytearray(size)      # 1 where a client (or the factory config block) wrote
        self.written[:len(init)] = b"\1" * len(init)
        self.writes = 0

    def was_written(self, start, end) -> bool:
        return all(self.written[max(0, start):min(end, self.size)])

    def read(self, addr, n):
        return bytes(self.data[addr:addr + n]) if self.fits(addr, n) else None

    def write(self, addr, data):
        if not self.fits(addr, len(data)):
            return False
        self.data[addr:addr + len(data)] = data
        self.written[addr:addr + len(data)] = b"\1" * len(data)
        self.writes += 1
        return True


class TesterMemory(Memory):
    def __init__(self):
        super().__init__(MEM_TYPE_TESTER, MEM_TESTER_SIZE)
        self.write_errors = 0

    def read(self, addr, n):
        return bytes((addr + i) & 0xFF for i in range(n))

    def write(self, addr, data):
        self.write_errors += sum(1 for i, b in enumerate(data) if b != (addr + i) & 0xFF)
        return True


class DeckMemory(Memory):
    """The deck memory with no deck: the info section is version 1 then zeros."""

    def __init__(self):
        super().__init__(MEM_TYPE_DECK_MEM, DECK_MEM_SECTION * (DECK_MAX_COUNT + 1))

    def read(self, addr, n):
        if addr // DECK_MEM_SECTION != 0:
            return None
        return bytes(1 if addr + i == 0 else 0 for i in range(n))

    def write(self, addr, data):
        return False


class DfuMemory(Memory):
    def __init__(self):
        super().__init__(MEM_TYPE_DECKCTRL_DFU, DFU_OFFSET + DFU_SIZE)

    def read(self, addr, n):
        return bytes(n) if addr < DFU_OFFSET else None

    def write(self, addr, data):
        return addr < DFU_OFFSET


class MemoryPort:
    """Port 4 of one drone; ``trajectory`` is the trajectory memory the HL commander reads."""

    def __init__(self, fw):
        self.fw = fw
        self.eeprom = ByteMemory(MEM_TYPE_EEPROM, EEPROM_SIZE, fill=0xFF, init=config_block())
        self.trajectory = ByteMemory(MEM_TYPE_TRAJ, TRAJECTORY_MEMORY_SIZE)
        self.mems = [self.eeprom, self.trajectory, TesterMemory(), DeckMemory(), DfuMemory()]

    def handle(self, ch, p, now):
        if ch == 0:
            if p[0] == 1:
                return [P.packet(P.PORT_MEM, 0, bytes([1, len(self.mems)]))]
            if p[0] == 2 and len(p) >= 2:
                i = p[1]
                if i >= len(self.mems):      # the firmware asserts here; the sim answers "no such memory"
                    self.fw._warn(("memid", i), "memory info for id %d requested, %d memories", i, len(self.mems))
                    return [P.packet(P.PORT_MEM, 0, bytes([2, i]))]
                m = self.mems[i]
                return [P.packet(P.PORT_MEM, 0, struct.pack("<BBBI", 2, i, m.type, m.size) + bytes(8))]
            return []
        if ch == 1:
            i, addr, n = struct.unpack_from("<BIB", p, 0)
            data = self._mem(i).read(addr, n) if self._mem(i) and n <= P.MAX_PAYLOAD - 6 else None
            if data is None:
                self._refused("read", i, addr, n)
                return [P.packet(P.PORT_MEM, 1, struct.pack("<BIB", i, addr, EIO))]
            return [P.packet(P.PORT_MEM, 1, struct.pack("<BIB", i, addr, 0) + data)]
        if ch == 2:
            i, addr = struct.unpack_from("<BI", p, 0)
            data = bytes(p[5:])
            ok = self._mem(i) is not None and self._mem(i).write(addr, data)
            if not ok:
                self._refused("write", i, addr, len(data))
            return [P.packet(P.PORT_MEM, 2, struct.pack("<BIB", i, addr, 0 if ok else EIO))]
        return []

    def _mem(self, i):
        return self.mems[i] if i < len(self.mems) else None

    def _refused(self, what, i, addr, n):
        m = self._mem(i)
        size = f"of {m.size} bytes" if m else "that does not exist"
        self.fw._warn(("mem" + what, i), "memory %s of %d bytes at %#x in memory %d (%s) refused: EIO",
                      what, n, addr, i, size)
