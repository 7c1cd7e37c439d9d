"""Helpers for tests that drive a software Crazyflie: CRTP datagrams as cflib builds them, and a
thread-safe collector for cflib log callbacks. No cflib import here (the datagram layouts follow
cflib 0.1.34's commander, high_level_commander, localization, log and param modules byte for byte)."""
import struct
import threading
import time

from . import protocol as P


def position_setpoint(x, y, z, yaw_deg=0.0) -> bytes:
    return P.packet(P.PORT_COMMANDER_GENERIC, 0, struct.pack("<Bffff", 7, x, y, z, yaw_deg))


def velocity_setpoint(vx, vy, vz, yawrate=0.0) -> bytes:
    return P.packet(P.PORT_COMMANDER_GENERIC, 0, struct.pack("<Bffff", 8, vx, vy, vz, yawrate))


def hover_setpoint(vx, vy, yawrate, z) -> bytes:
    return P.packet(P.PORT_COMMANDER_GENERIC, 0, struct.pack("<Bffff", 10, vx, vy, yawrate, z))


def stop_setpoint() -> bytes:
    return P.packet(P.PORT_COMMANDER_GENERIC, 0, b"\x00")


def notify_setpoint_stop(remain_ms=0) -> bytes:
    return P.packet(P.PORT_COMMANDER_GENERIC, 1, struct.pack("<BI", 0, remain_ms))


def rpyt(roll, pitch, yawrate, thrust) -> bytes:
    return P.packet(P.PORT_COMMANDER, 0, struct.pack("<fffH", roll, -pitch, yawrate, thrust))


def extpos(x, y, z) -> bytes:
    return P.packet(P.PORT_LOCALIZATION, 0, struct.pack("<fff", x, y, z))


def takeoff(height_m, duration_s, yaw=0.0, use_current_yaw=True, group=0) -> bytes:
    return P.packet(P.PORT_SETPOINT_HL, 0, struct.pack("<BBff?f", 7, group, height_m, yaw, use_current_yaw,
                                                       duration_s))


def land(height_m, duration_s, yaw=0.0, use_current_yaw=True, group=0) -> bytes:
    return P.packet(P.PORT_SETPOINT_HL, 0, struct.pack("<BBff?f", 8, group, height_m, yaw, use_current_yaw,
                                                       duration_s))


def go_to(x, y, z, yaw, duration_s, relative=False, linear=False, group=0) -> bytes:
    return P.packet(P.PORT_SETPOINT_HL, 0, struct.pack("<BBBBfffff", 12, group, relative, linear, x, y, z, yaw,
                                                       duration_s))


def hl_stop(group=0) -> bytes:
    return P.packet(P.PORT_SETPOINT_HL, 0, struct.pack("<BB", 3, group))


def param_write(toc: P.Toc, name: str, value) -> bytes:
    i = toc.index[name]
    return P.packet(P.PORT_PARAM, 2, struct.pack("<H", i) + struct.pack(toc.fmt(i), value))


def param_read(toc: P.Toc, name: str) -> bytes:
    return P.packet(P.PORT_PARAM, 1, struct.pack("<H", toc.index[name]))


def log_create(toc: P.Toc, block: int, names) -> bytes:
    body = b"".join(struct.pack("<BH", toc.entries[toc.index[n]].type_code, toc.index[n]) for n in names)
    return P.packet(P.PORT_LOGGING, 1, bytes([6, block]) + body)


def log_start(block: int, period_ms: int) -> bytes:
    return P.packet(P.PORT_LOGGING, 1, bytes([3, block, period_ms // 10]))


def supervisor_bits_request() -> bytes:
    return P.packet(P.PORT_SUPERVISOR, 0, b"\x0c")


def emergency_stop() -> bytes:
    return P.packet(P.PORT_SUPERVISOR, 1, b"\x03")


def unpack_log(toc: P.Toc, names, datagram: bytes):
    """(block, timestamp_ms, {name: value}) of a 5:2 log data datagram made of ``names``."""
    block = datagram[1]
    ts = datagram[2] | datagram[3] << 8 | datagram[4] << 16
    off = 5
    vals = {}
    for n in names:
        fmt = toc.fmt(toc.index[n])
        vals[n] = struct.unpack_from(fmt, datagram, off)[0]
        off += struct.calcsize(fmt)
    return block, ts, vals


class LogCollector:
    """Collects cflib log callbacks (timestamp, data) from cflib's thread; wait for counts safely."""

    def __init__(self):
        self._cv = threading.Condition()
        self.entries = []

    def __call__(self, timestamp, data, logconf):
        with self._cv:
            self.entries.append((time.monotonic(), timestamp, dict(data)))
            self._cv.notify_all()

    def count(self) -> int:
        with self._cv:
            return len(self.entries)

    def last(self):
        with self._cv:
            return self.entries[-1] if self.entries else None

    def since(self, t_mono):
        with self._cv:
            return [e for e in self.entries if e[0] >= t_mono]

    def wait_for(self, n, timeout_s=10.0) -> bool:
        end = time.monotonic() + timeout_s
        with self._cv:
            while len(self.entries) < n:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            return True


def wait_until(pred, timeout_s=10.0, step_s=0.02) -> bool:
    """Poll pred() until it is true or timeout_s passes (for tests against a running sim); its last value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())
