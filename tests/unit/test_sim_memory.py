"""Port 4 of the software Crazyflie byte by byte (stepped, no sockets): count, info, reads and writes,
and the answers to requests for memories or ranges that do not exist."""
import struct

from dandelion.sim import memory as M
from dandelion.sim import protocol as P
from dandelion.sim.server import SimServer


def test_count_info_and_bad_requests():
    s = SimServer(1, base_port=0)
    assert s.inject(1, P.packet(4, 0, b"\x01")) == [P.packet(4, 0, bytes([1, 5]))]
    (info,) = s.inject(1, P.packet(4, 0, bytes([2, 1])))
    assert struct.unpack_from("<BBBI", info, 1) == (2, 1, M.MEM_TYPE_TRAJ, 4096) and len(info) == 1 + 15
    assert s.inject(1, P.packet(4, 0, bytes([2, 9]))) == [P.packet(4, 0, bytes([2, 9]))]
    (r,) = s.inject(1, P.packet(4, 1, struct.pack("<BIB", 9, 0, 4)))
    assert r == P.packet(4, 1, struct.pack("<BIB", 9, 0, M.EIO)), "no such memory: EIO, not a crash"
    (r,) = s.inject(1, P.packet(4, 2, struct.pack("<BI", 1, 4095) + b"ab"))
    assert r == P.packet(4, 2, struct.pack("<BIB", 1, 4095, M.EIO))
    (r,) = s.inject(1, P.packet(4, 2, struct.pack("<BI", 1, 4094) + b"ab"))
    assert r == P.packet(4, 2, struct.pack("<BIB", 1, 4094, 0))
    (r,) = s.inject(1, P.packet(4, 1, struct.pack("<BIB", 1, 4094, 2)))
    assert r == P.packet(4, 1, struct.pack("<BIB", 1, 4094, 0) + b"ab")
    (r,) = s.inject(1, P.packet(4, 1, struct.pack("<BIB", 0, 0, 21)))
    assert r[7:] == M.config_block() and sum(r[7:-1]) & 0xFF == r[-1]
    (r,) = s.inject(1, P.packet(4, 1, struct.pack("<BIB", 3, 0, 4)))
    assert r[7:] == bytes([1, 0, 0, 0]), "deck memory info: version 1, no decks"
    s.reboot(1)
    (r,) = s.inject(1, P.packet(4, 1, struct.pack("<BIB", 1, 4094, 2)))
    assert r[7:] == b"\0\0", "the trajectory memory is RAM: empty after a reboot"
