"""CRTP port 6 of a simulated Crazyflie (localization): external position and pose from the mocap, and the
emergency stop and its watchdog keep-alive sent on this port. A non-finite position is ignored with a warning."""
import math
import struct


class LocalizationPort:
    def __init__(self, fw):
        self.fw = fw

    def handle(self, ch, p, now):
        fw = self.fw
        if ch == 0:
            x, y, z = struct.unpack_from("<fff", p, 0)
            self._extpos((x, y, z), now)
            return []
        t = p[0]
        if t == 8:                             # ext pose x, y, z, qx, qy, qz, qw
            x, y, z, qx, qy, qz, qw = struct.unpack_from("<fffffff", p, 1)
            self._extpos((x, y, z), now)
        elif t == 3:
            fw.emergency_stop("emergency stop (localization port)")
        elif t == 4:
            fw.estop_watchdog_t = now
        return []

    def _extpos(self, pos, now):
        fw = self.fw
        if not all(map(math.isfinite, pos)):
            fw._warn("extnan", "non-finite external position ignored")
            return
        fw.extpos = pos
        fw.extpos_t = now
        fw.extpos_count += 1
