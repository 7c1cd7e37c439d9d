"""The commander of a simulated Crazyflie (commander.c): streamed setpoints on CRTP ports 3 (legacy roll,
pitch, yaw rate, thrust) and 7 (the generic commander: position, velocity, hover, z distance, full state,
manual; notify-setpoint-stop), their priority over the high-level planner, and the setpoint watchdog.

Rules (docs/crtp.md): a streamed setpoint has priority CRTP and stops the high-level planner; high-level
commands steer only when the stream is not active (after notify-setpoint-stop or a stream timeout). A
setpoint older than 0.5 s levels out (no horizontal thrust, zero yaw rate, the height loop stays); older than
2 s the motors stop and a flying drone is locked until reboot. notify-setpoint-stop ages the last setpoint to
2 s - remain. The state (stream, stream_t, priority, ...) is the firmware's (firmware.DroneFirmware).
"""
from dataclasses import dataclass
import math
import struct

import numpy as np

from .planner import PlannerState
from dandelion.compressed_quaternion import decompress_quaternion

G = 9.81
STABILIZE_TIMEOUT_S = 0.5     # COMMANDER_WDT_TIMEOUT_STABILIZE
SHUTDOWN_TIMEOUT_S = 2.0      # COMMANDER_WDT_TIMEOUT_SHUTDOWN
MIN_RELAX_REMAIN_S = 0.1
HOVER_THRUST = 38000.0        # legacy RPYT thrust (0..65535) that holds a ~30 g Crazyflie in hover

PRIO_DISABLE, PRIO_HIGHLEVEL, PRIO_CRTP = 0, 1, 2

# Axis modes of a setpoint, per axis (x, y, z).
MODE_POS, MODE_VEL, MODE_ACC = 0, 1, 2


def yaw_from_quaternion_deg(qx, qy, qz, qw) -> float:
    return math.degrees(math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))


@dataclass
class StreamSetpoint:
    """A streamed setpoint in the estimate frame: per-axis mode, position (m), velocity (m/s),
    acceleration (m/s²), yaw (deg) or yaw rate (deg/s), and whether it asks for thrust at all."""
    mode: tuple = (MODE_POS, MODE_POS, MODE_POS)
    pos: tuple = (0.0, 0.0, 0.0)
    vel: tuple = (0.0, 0.0, 0.0)
    acc: tuple = (0.0, 0.0, 0.0)
    yaw_deg: float = None
    yaw_rate_dps: float = 0.0
    thrust: bool = True
    body_vel: bool = False   # hover: vx, vy given in the body frame


@dataclass
class ControlOut:
    """What the onboard controller tracks this tick (estimate frame), per axis mode as StreamSetpoint."""
    motors_on: bool
    mode: tuple = (MODE_POS, MODE_POS, MODE_POS)
    pos: np.ndarray = None
    vel: np.ndarray = None
    acc: np.ndarray = None


class CommanderPort:
    """Ports 3 and 7 and the commander's choice of what to track, for one firmware ``fw``."""

    def __init__(self, fw):
        self.fw = fw

    def _stream_set(self, sp: StreamSetpoint, now):
        fw = self.fw
        fw.setpoint_count += 1
        if fw.locked:
            return
        fw.stream = sp
        fw.stream_t = now
        fw.stream_relaxed = False
        fw.priority = PRIO_CRTP
        if not fw.planner.is_idle():
            fw.planner.stop()       # commanderSetSetpoint at CRTP priority stops the HL planner

    def legacy(self, ch, p, now):       # port 3: legacy roll, pitch, yaw rate, thrust
        roll, pitch, yawrate, thrust = struct.unpack_from("<fffH", p, 0)
        self._stream_set(self._attitude_setpoint(roll, -pitch, yawrate, thrust / HOVER_THRUST), now)
        return []

    def _attitude_setpoint(self, roll_deg, pitch_deg, yawrate, thrust_ratio):
        if thrust_ratio <= 0 or not all(map(math.isfinite, (roll_deg, pitch_deg, yawrate, thrust_ratio))):
            return StreamSetpoint(thrust=False)
        ax = G * math.tan(math.radians(max(-30.0, min(30.0, pitch_deg))))
        ay = -G * math.tan(math.radians(max(-30.0, min(30.0, roll_deg))))
        az = G * thrust_ratio - G
        return StreamSetpoint(mode=(MODE_ACC, MODE_ACC, MODE_ACC), acc=(ax, ay, az), yaw_rate_dps=yawrate,
                              body_vel=True)

    def generic(self, ch, p, now):          # port 7
        fw = self.fw
        if ch == 1:                          # meta: notify setpoint stop [00, u32 remain ms]
            if p[0] == 0:
                remain_s = struct.unpack_from("<I", p, 1)[0] / 1000.0 if len(p) >= 5 else 0.0
                remain_s = max(remain_s, MIN_RELAX_REMAIN_S)
                if fw.stream is not None:
                    fw.stream_t = min(fw.stream_t, now - max(0.0, SHUTDOWN_TIMEOUT_S - remain_s))
                fw.stream_relaxed = True
                if fw.priority == PRIO_CRTP:
                    fw.priority = PRIO_HIGHLEVEL
            return []
        t = p[0]
        f = lambda: struct.unpack_from("<ffff", p, 1)  # noqa: E731
        if t == 0:
            sp = StreamSetpoint(thrust=False)
        elif t == 7:                          # position x, y, z, yaw (deg)
            x, y, z, yaw = f()
            sp = StreamSetpoint(pos=(x, y, z), yaw_deg=yaw)
        elif t in (8, 1):                     # velocity world vx, vy, vz, yaw rate
            vx, vy, vz, yr = f()
            sp = StreamSetpoint(mode=(MODE_VEL,) * 3, vel=(vx, vy, vz), yaw_rate_dps=yr)
        elif t in (10, 5):                    # hover: vx, vy (body), yaw rate, z distance
            vx, vy, yr, z = f()
            sp = StreamSetpoint(mode=(MODE_VEL, MODE_VEL, MODE_POS), vel=(vx, vy, 0.0), pos=(0.0, 0.0, z),
                                yaw_rate_dps=yr, body_vel=True)
        elif t in (9, 2):                     # z distance: roll, pitch, yaw rate, z
            roll, pitch, yr, z = f()
            a = self._attitude_setpoint(roll, pitch, yr, 1.0)
            sp = StreamSetpoint(mode=(MODE_ACC, MODE_ACC, MODE_POS), acc=(a.acc[0], a.acc[1], 0.0),
                                pos=(0.0, 0.0, z), yaw_rate_dps=yr, body_vel=True)
        elif t == 6:                          # full state, int16 mm, mm/s, mm/s², compressed quaternion
            v = struct.unpack_from("<hhhhhhhhhIhhh", p, 1)
            q = decompress_quaternion(v[9])
            sp = StreamSetpoint(pos=tuple(x / 1000.0 for x in v[0:3]), vel=tuple(x / 1000.0 for x in v[3:6]),
                                acc=tuple(x / 1000.0 for x in v[6:9]), yaw_deg=yaw_from_quaternion_deg(*q))
        elif t == 11:                         # manual: roll, pitch, yaw rate, thrust %, rate mode
            roll, pitch, yr, thrust = struct.unpack_from("<fffH", p, 1)
            sp = self._attitude_setpoint(roll, -pitch, yr, thrust / HOVER_THRUST)
        else:
            fw._warn(("sp", t), "unsupported setpoint type %d ignored", t)
            return []
        vals = [*sp.pos, *sp.vel, *sp.acc, sp.yaw_deg or 0.0, sp.yaw_rate_dps]
        if not all(map(math.isfinite, vals)):
            fw._warn(("spnan", t), "non-finite setpoint (type %d) ignored", t)
            return []
        self._stream_set(sp, now)
        return []

    def select(self, now) -> ControlOut:
        """What the onboard controller tracks now: a forced motor PWM, else the HL planner once the stream is
        relaxed or gone, else the stream (levelled out after STABILIZE_TIMEOUT_S, off after SHUTDOWN_TIMEOUT_S)."""
        fw = self.fw
        pwm = fw.motor_power_override()
        if pwm is not None:          # open loop: the thrust of the forced PWM, no attitude (level)
            if pwm <= 0:
                return ControlOut(False)
            return ControlOut(True, (MODE_ACC,) * 3, None, None, np.array([0.0, 0.0, G * pwm / HOVER_THRUST - G]))
        sp = fw.stream
        # The HL commander steers once the stream is relaxed (or gone) and it has a plan.
        if fw.priority != PRIO_CRTP and not fw.planner.is_idle():
            fw.priority = PRIO_HIGHLEVEL
            g = fw.planner.evaluate(now)
            if fw.planner.finished(now):
                fw._hl_finished = True
                if fw.planner.state is PlannerState.LANDING:
                    fw.planner.stop()
                    fw.motors_on = False
                    fw.priority = PRIO_DISABLE
                    fw.stream = None
                    fw.events.append((now, "landed: motors off"))
                    return ControlOut(False)
            fw._yaw_target, fw._yaw_rate = math.degrees(g.yaw), None
            return ControlOut(True, (MODE_POS,) * 3, g.pos, g.vel, g.acc)
        if sp is None:
            return ControlOut(False)
        age = now - fw.stream_t
        if age > SHUTDOWN_TIMEOUT_S:
            if fw.motors_on:
                fw._lock(f"setpoint watchdog: no setpoint for {age:.3f} s (> {SHUTDOWN_TIMEOUT_S:g} s)")
            fw.stream = None
            fw.priority = PRIO_DISABLE
            return ControlOut(False)
        if not sp.thrust:
            return ControlOut(False)
        mode = list(sp.mode)
        pos = np.array(sp.pos, float)
        vel = np.array(sp.vel, float)
        acc = np.array(sp.acc, float)
        c, sn = math.cos(math.radians(fw.yaw_deg)), math.sin(math.radians(fw.yaw_deg))
        if sp.body_vel:
            vel[:2] = (c * vel[0] - sn * vel[1], sn * vel[0] + c * vel[1])
            acc[:2] = (c * acc[0] - sn * acc[1], sn * acc[0] + c * acc[1])
        if sp.yaw_deg is not None:
            fw._yaw_target, fw._yaw_rate = sp.yaw_deg, None
        else:
            fw._yaw_target, fw._yaw_rate = None, sp.yaw_rate_dps
        if age > STABILIZE_TIMEOUT_S:
            # Level out: no horizontal thrust (light drag only), zero yaw rate; the height loop stays.
            if fw._levelled_stream_t != fw.stream_t:
                fw._levelled_stream_t = fw.stream_t
                fw.events.append((now, f"setpoint watchdog: level out, no setpoint for {age:.3f} s "
                                         f"(> {STABILIZE_TIMEOUT_S:g} s)"))
            mode[0] = mode[1] = MODE_ACC
            s = fw.sensors()
            acc[:2] = (-0.3 * s.est_vel[0], -0.3 * s.est_vel[1])
            fw._yaw_target, fw._yaw_rate = None, 0.0
        return ControlOut(True, tuple(mode), pos, vel, acc)
