"""CRTP port 9 of a simulated Crazyflie (supervisor.c): the supervisor bitfield, arm/disarm, crash recovery,
the emergency stop and its watchdog keep-alive. The state (armed, locked, crashed) is the firmware's."""
import struct

from . import protocol as P
from .commander import PRIO_HIGHLEVEL

# Supervisor bits (cflib supervisor.py).
BIT_CAN_BE_ARMED, BIT_IS_ARMED, BIT_AUTO_ARMED, BIT_CAN_FLY, BIT_FLYING, BIT_TUMBLED, BIT_LOCKED, \
    BIT_CRASHED, BIT_HL_ACTIVE, BIT_HL_FINISHED, BIT_HL_DISABLED = range(11)


class SupervisorPort:
    def __init__(self, fw):
        self.fw = fw

    def bits(self) -> int:
        """supervisor.info: the bitfield cflib's supervisor.py reads."""
        fw = self.fw
        bits = 0
        hl_active = fw.priority == PRIO_HIGHLEVEL and not fw.planner.is_idle()
        for bit, on in ((BIT_CAN_BE_ARMED, not fw.locked), (BIT_IS_ARMED, fw.armed),
                        (BIT_AUTO_ARMED, fw.auto_arm), (BIT_CAN_FLY, fw.can_fly),
                        (BIT_FLYING, fw.motors_on), (BIT_LOCKED, fw.locked), (BIT_CRASHED, fw.crashed),
                        (BIT_HL_ACTIVE, hl_active), (BIT_HL_FINISHED, fw._hl_finished),
                        (BIT_HL_DISABLED, not hl_active)):
            if on:
                bits |= 1 << bit
        return bits

    def handle(self, ch, p, now):
        fw = self.fw
        cmd = p[0]
        if ch == 0 and cmd == 0x0C:
            return [P.packet(P.PORT_SUPERVISOR, 0, struct.pack("<BH", 0x8C, self.bits()))]
        if ch == 1:
            if cmd == 0x01:
                ok = self.arm(bool(p[1]) if len(p) > 1 else True)
                return [P.packet(P.PORT_SUPERVISOR, 1, bytes([0x81, int(ok), int(fw.armed)]))]
            if cmd == 0x02:
                ok = self.recover()
                return [P.packet(P.PORT_SUPERVISOR, 1, bytes([0x82, int(ok), int(not fw.crashed)]))]
            if cmd == 0x03:
                fw.emergency_stop("emergency stop (supervisor)")
                return []
            if cmd == 0x04:
                fw.estop_watchdog_t = now
                return []
        return []

    def arm(self, do_arm: bool) -> bool:
        fw = self.fw
        if fw.locked:
            return False
        fw.armed = do_arm
        if not do_arm:
            fw._kill_motors("disarmed")
        return True

    def recover(self) -> bool:
        fw = self.fw
        if fw.locked or not fw.crashed:
            return not fw.locked
        if fw.motors_on:
            return False
        fw.crashed = False
        return True
