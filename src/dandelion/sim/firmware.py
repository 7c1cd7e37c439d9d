"""One simulated Crazyflie's firmware: CRTP dispatch, streamed setpoints, localization, supervisor,
battery and the commander's output. Ports with their own module: params (params.py), logging
(log_port.py), memory (memory.py), high-level commander (hl_commander.py, trajectory.py), platform and
console (platform.py).

Pure and time-injected: ``handle(datagram, now)`` returns the reply datagrams, ``control(now, ...)``
gives the setpoint the onboard controller tracks (in the estimate frame), ``due_log_packets(now)``
the log data due. The server (dandelion.sim.server) owns sockets, clocks and the vectorized dynamics.

Rules kept from crazyflie-firmware (docs/crtp.md):
- Setpoint priority (commander.c): streamed setpoints (ports 3 and 7) have priority CRTP and stop the
  high-level planner; high-level commands only steer when the stream is not active, i.e. after
  notify-setpoint-stop (7:1) or after the stream timed out.
- Watchdog on the streamed setpoint: older than 0.5 s → level out (no horizontal thrust, zero yaw rate,
  keep the height loop); older than 2 s → motors off, and if the drone was flying it is locked until
  reboot (supervisor "locked"). Both are recorded in ``events`` with the setpoint's age.
- notify-setpoint-stop sets the last setpoint's age to 2 s − remain, as the firmware does.
- High-level commander: takeoff, land, go_to, trajectories, stop (hl_commander.py, planner.py); when a
  land ends the motors stop.
- Supervisor: bitfield, arm/disarm, crash recovery, emergency stop (and its 1 s watchdog).
- Buzzer deck params drive the vibromotor model (buzzer.py). Firmware "dandelion" (the paper's modified
  firmware) adds the vibro.freq / vibro.duty params, applied when the write is handled (buzzer.py).
- Battery: drains, sags under load; pm.state 0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown.
Units: m, m/s, m/s², degrees where the CRTP field is in degrees (position setpoint yaw), rad for the
high-level commander's yaw; time in s (monotonic).
"""
from dataclasses import dataclass
import logging
import math
import struct
import zlib

import numpy as np

from . import protocol as P
from .vibromotor import DEFAULT_FELT_THRESHOLD, DriveSignal, ErmMotor, MotorType
from .buzzer import FIRMWARES, BuzzerDeck, MotorOutput, N_EFFECTS, VIBRO_DUTY_DEFAULT, VibroDrive
from .hl_commander import HighLevelCommander
from .log_port import LogPort
from .memory import MemoryPort
from .params import ParamPort, PersistentStore, stock_entries
from .platform import PlatformPort, boot_text, console_packets
from .planner import Planner, PlannerState
from . import stock_toc
from dandelion.compressed_quaternion import decompress_quaternion

log = logging.getLogger(__name__)

G = 9.81
STABILIZE_TIMEOUT_S = 0.5     # COMMANDER_WDT_TIMEOUT_STABILIZE
SHUTDOWN_TIMEOUT_S = 2.0      # COMMANDER_WDT_TIMEOUT_SHUTDOWN
# The sim keeps a relaxed stream setpoint valid at least this long, so an HL command sent right after
# notify-setpoint-stop(0) is not lost to host thread scheduling (the firmware: exactly remain ms).
MIN_RELAX_REMAIN_S = 0.1
ESTOP_WATCHDOG_S = 1.0
HOVER_THRUST = 38000.0        # legacy RPYT thrust (0..65535) that holds a ~30 g Crazyflie in hover

PRIO_DISABLE, PRIO_HIGHLEVEL, PRIO_CRTP = 0, 1, 2

# Axis modes of a setpoint, per axis (x, y, z).
MODE_POS, MODE_VEL, MODE_ACC = 0, 1, 2

# Supervisor bits (cflib supervisor.py).
BIT_CAN_BE_ARMED, BIT_IS_ARMED, BIT_AUTO_ARMED, BIT_CAN_FLY, BIT_FLYING, BIT_TUMBLED, BIT_LOCKED, \
    BIT_CRASHED, BIT_HL_ACTIVE, BIT_HL_FINISHED, BIT_HL_DISABLED = range(11)

PM_BATTERY, PM_CHARGING, PM_CHARGED, PM_LOW_POWER, PM_SHUTDOWN = range(5)


# ---------------------------------------------------------------------------------------- the TOCs
def _e(group, name, t, ro=False):
    return P.TocEntry(group, name, t, ro)


# The stock Crazyflie 2.1 TOCs (stock_toc.py, generated from crazyflie-firmware; params.py).
LOG_ENTRIES = [_e(g, n, t) for g, n, t, _by_function in stock_toc.LOGS]

# (entry, value after boot); STOCK_DEFAULTS: the static defaults the firmware answers for them.
PARAM_ENTRIES, STOCK_DEFAULTS = stock_entries(N_EFFECTS)


# The dandelion firmware's vibromotor params (PARAM_ADD_WITH_CALLBACK: applied at once, buzzer.py).
VIBRO_PARAM_ENTRIES = [
    (_e("vibro", "freq", P.P_FLOAT), 0.0),
    (_e("vibro", "duty", P.P_UINT8), VIBRO_DUTY_DEFAULT),
    # Drive shaping (vibromotor.py): at onset the motor is driven continuously at its maximum operating
    # voltage for vibro.kick ms (overdrive); at offset the bridge reverses it for vibro.brake ms. 0 = off.
    (_e("vibro", "kick", P.P_UINT16), 0),
    (_e("vibro", "brake", P.P_UINT16), 0),
]
VIBRO_SHAPE_MAX_MS = 1000


def check_firmware(firmware: str) -> str:
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
    return firmware


def build_tocs(extra_log=(), extra_params=(), firmware: str = "stock"):
    """The log TOC and param TOC (and param defaults) every simulated drone carries.
    ``extra_*`` add entries (a changed TOC gets a new CRC); firmware "dandelion" adds the vibro group
    (so its param TOC, and CRC, differ from the stock one)."""
    log_toc = P.Toc("log", list(LOG_ENTRIES) + list(extra_log))
    pe = list(PARAM_ENTRIES) + (VIBRO_PARAM_ENTRIES if check_firmware(firmware) == "dandelion" else []) \
        + list(extra_params)
    param_toc = P.Toc("param", [e for e, _ in pe])
    P.distinct_crcs(log_toc, param_toc)
    return log_toc, param_toc, [d for _, d in pe]


def yaw_from_quaternion_deg(qx, qy, qz, qw) -> float:
    return math.degrees(math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))


def _zero(fw, s):
    return 0.0


def _tgt(i):
    return lambda fw, s: (fw._target().pos[i] if fw._target() is not None else s.est_pos[i])


def _tgv(i):
    def f(fw, s):
        t = fw._target()
        return t.vel[i] if (t is not None and t.vel is not None) else 0.0
    return f


def _ext(i):
    return lambda fw, s: fw.extpos[i] if fw.extpos is not None else 0.0


def _quat(i):
    def f(fw, s):
        half = math.radians(fw.yaw_deg) / 2
        return (0.0, 0.0, math.sin(half), math.cos(half))[i]
    return f


def compress_quaternion(q) -> int:
    """(x, y, z, w) -> the firmware's 32-bit stateEstimateZ.quat (quatcompress): the index of the largest
    component, then the other three as sign bit + 9-bit magnitude scaled by 1/sqrt(2), the largest made positive."""
    largest = max(range(4), key=lambda i: abs(q[i]))
    negate = q[largest] < 0
    comp = largest
    for i in range(4):
        if i != largest:
            negbit = (q[i] < 0) ^ negate
            mag = int(((1 << 9) - 1) * (abs(q[i]) / math.sqrt(0.5)) + 0.5)
            comp = (comp << 10) | (int(negbit) << 9) | mag
    return comp


_LOG_GETTERS = {}
for _i, _ax in enumerate("xyz"):
    _LOG_GETTERS[f"stateEstimate.{_ax}"] = (lambda i: lambda fw, s: s.est_pos[i])(_i)
    _LOG_GETTERS[f"stateEstimate.v{_ax}"] = (lambda i: lambda fw, s: s.est_vel[i])(_i)
    _LOG_GETTERS[f"stateEstimate.a{_ax}"] = (lambda i: lambda fw, s: s.acc[i])(_i)
    _LOG_GETTERS[f"kalman.state{_ax.upper()}"] = (lambda i: lambda fw, s: s.est_pos[i])(_i)
    _LOG_GETTERS[f"kalman.varP{_ax.upper()}"] = lambda fw, s: s.var_p
    _LOG_GETTERS[f"locSrv.{_ax}"] = _ext(_i)
    _LOG_GETTERS[f"ctrltarget.{_ax}"] = _tgt(_i)
    _LOG_GETTERS[f"ctrltarget.v{_ax}"] = _tgv(_i)
for _i, _q in enumerate(("qx", "qy", "qz", "qw")):
    _LOG_GETTERS[f"stateEstimate.{_q}"] = _quat(_i)
for _g in ("stateEstimate", "stabilizer"):
    _LOG_GETTERS[f"{_g}.roll"] = lambda fw, s: s.roll_deg
    _LOG_GETTERS[f"{_g}.pitch"] = lambda fw, s: s.pitch_deg
    _LOG_GETTERS[f"{_g}.yaw"] = lambda fw, s: fw.yaw_deg
_LOG_GETTERS["stateEstimateZ.quat"] = lambda fw, s: compress_quaternion([_quat(i)(fw, s) for i in range(4)])
_LOG_GETTERS.update({
    "ctrltarget.yaw": lambda fw, s: fw.yaw_deg,
    "stabilizer.thrust": lambda fw, s: fw._thrust(s),
    "pm.vbat": lambda fw, s: fw.battery.vbat,
    "pm.state": lambda fw, s: fw.battery.state,
    "pm.batteryLevel": lambda fw, s: fw.battery.level_pct,
    "supervisor.info": lambda fw, s: fw.supervisor_bits(),
    "sys.canfly": lambda fw, s: int(fw.can_fly),
    "sys.isFlying": lambda fw, s: int(fw.motors_on),
    "sys.isTumbled": _zero,
})
for _m in ("m1", "m2", "m3", "m4"):
    _LOG_GETTERS[f"motor.{_m}"] = (lambda m: lambda fw, s: (
        fw.param(f"motorPowerSet.{m}") if fw.param("motorPowerSet.enable") == 1 else
        fw.param("motorPowerSet.m1") if fw.param("motorPowerSet.enable") in (2, 3) else fw._thrust(s)))(_m)


# ---------------------------------------------------------------------------------------- battery
_OCV = np.array([[0.0, 3.00], [0.05, 3.30], [0.10, 3.50], [0.20, 3.65], [0.50, 3.80], [0.80, 4.00],
                 [1.00, 4.20]])


class Battery:
    """A 250 mAh LiPo: open-circuit voltage from the state of charge, sag under load.

    Flying at hover load empties a full battery in ``flight_time_s`` (7 min); idle drain is 1/40 of that.
    Low power: vbat < 3.2 V for 5 s (firmware PM_BAT_LOW_VOLTAGE, LOWPOWER_TIME); shutdown < 3.0 V."""

    def __init__(self, soc=1.0, flight_time_s=420.0, sag_v=0.30):
        self.soc = float(soc)
        self.flight_time_s = flight_time_s
        self.sag_v = sag_v
        self.vbat = self.ocv()
        self.charging = False
        self.state = PM_BATTERY
        self._low_since = None
        self._crit_since = None

    def ocv(self) -> float:
        return float(np.interp(self.soc, _OCV[:, 0], _OCV[:, 1]))

    def update(self, now, dt, load):
        """load: thrust / hover thrust (0 when the motors are off). vbat is low-passed (τ 0.5 s) as the
        firmware's filtered battery voltage; shutdown needs 1 s below 3.0 V."""
        drain = (load if load > 0 else 0.025) * dt / self.flight_time_s
        if self.charging:
            self.soc = min(1.0, self.soc + dt / 3600.0)
        else:
            self.soc = max(0.0, self.soc - drain)
        target = self.ocv() - self.sag_v * load
        self.vbat += (target - self.vbat) * min(1.0, dt / 0.5)
        if self.state == PM_SHUTDOWN:
            return
        if self.charging:
            self.state = PM_CHARGED if self.soc >= 1.0 else PM_CHARGING
            self._low_since = self._crit_since = None
            return
        if self.vbat < 3.0:
            self._crit_since = now if self._crit_since is None else self._crit_since
            if now - self._crit_since >= 1.0:
                self.state = PM_SHUTDOWN
                return
        else:
            self._crit_since = None
        if self.vbat < 3.2:
            self._low_since = now if self._low_since is None else self._low_since
            if now - self._low_since >= 5.0:
                self.state = PM_LOW_POWER
        else:
            self._low_since = None
            if self.state != PM_LOW_POWER:
                self.state = PM_BATTERY

    @property
    def level_pct(self) -> int:
        return int(max(0.0, min(100.0, (self.vbat - 3.0) / 1.2 * 100.0)))


# ---------------------------------------------------------------------------------------- setpoints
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


class DroneFirmware:
    """The firmware of one software Crazyflie. ``sensors()`` (set by the server) returns a
    ``Sensors`` snapshot of the body for log values and the HL commander's start point."""

    def __init__(self, name: str, boot_time_s: float, log_toc: P.Toc, param_toc: P.Toc, param_defaults,
                 auto_arm: bool = True, sound_tick_s: float = 0.010, firmware: str = "stock",
                 motor_type: MotorType = None, felt_threshold: float = DEFAULT_FELT_THRESHOLD,
                 persistent: PersistentStore = None):
        self.name = name
        self.firmware = check_firmware(firmware)
        self.boot_time_s = float(boot_time_s)
        self.log_toc, self.param_toc = log_toc, param_toc
        self.params = list(param_defaults)
        self.sensors = None
        self.buzzer = BuzzerDeck(name, tick_s=sound_tick_s, boot_time_s=boot_time_s)
        self.vibro = VibroDrive() if firmware == "dandelion" else None
        self.motor = MotorOutput(name)
        self.edges_out = []         # motor edges not yet collected by the server (take_edges)
        # The vibromotor itself (vibromotor.py): its speed follows the pin; None = not modelled.
        self.erm = ErmMotor(motor_type, felt_threshold, t0=boot_time_s, drone=name) if motor_type else None
        self.drive = DriveSignal()
        self.felt_out = []          # FeltEdges not yet collected (take_felt)
        self.kick_ms = 0
        self.brake_ms = 0
        self.battery = Battery()
        self.planner = Planner()
        self.log_port = LogPort(self)
        self.priority = PRIO_DISABLE
        self.stream = None
        self.stream_t = -math.inf
        self.stream_relaxed = False
        self.auto_arm = bool(auto_arm)
        self.armed = bool(auto_arm)
        self.locked = False
        self.lock_reason = ""
        self.crashed = False
        self.motors_on = False
        self.yaw_deg = 0.0
        self.extpos = None
        self.extpos_t = -math.inf
        self.extpos_count = 0
        self.setpoint_count = 0      # streamed setpoints received (ports 3 and 7), since boot
        self.estop_watchdog_t = None
        self.last_goal = None       # the last ControlOut with motors on (for ctrltarget.* and level-out)
        self.pending_param_pushes = []
        self.events = []            # (time, text): what the firmware did on its own (lock, land end ...)
        self._levelled_stream_t = None   # stream_t of the setpoint whose level-out was reported
        self.reset_estimation_requested = False
        self._last_control_t = None
        self._hl_finished = False
        self._warned = set()
        self._fused_count = 0
        self._getters = None
        self.toc_item_requests = 0   # how many TOC items a client fetched (a cached connect fetches none)
        self.led_bitmask = 0         # led.bitmask: bits 0-6 force the LEDs off/on from the host, bit 7 enables
        self.param_port = ParamPort(self, STOCK_DEFAULTS, persistent if persistent is not None
                                    else PersistentStore(name))
        self.param_port.load_stored()
        self.memory = MemoryPort(self)
        self.hl = HighLevelCommander(self)
        self.platform = PlatformPort(self)
        cpu = [zlib.crc32(name.encode()) & 0xFFFFFFFF, 0x33385103, 0x00320042]     # the MCU's unique id
        for k in range(3):
            if f"cpu.id{k}" in param_toc.index:
                self.params[param_toc.index[f"cpu.id{k}"]] = cpu[k]
        # The boot text waits in the console queue until a client talks to the drone.
        self.console_out = console_packets(boot_text(name, (cpu[2] << 64) | (cpu[1] << 32) | cpu[0]))
        self.pending_param_pushes = []

    # ---- params
    def param(self, full_name: str):
        return self.params[self.param_toc.index[full_name]]

    def set_param(self, full_name: str, value, push: bool = True, now=None):
        """Change a param from the firmware side; pushed to the client as 2:3 [01, id, value]."""
        i = self.param_toc.index[full_name]
        self._apply_param(i, value, now)
        if push:
            self.pending_param_pushes.append(i)

    def _param_bytes(self, i: int) -> bytes:
        return struct.pack(self.param_toc.fmt(i), self.params[i])

    def _apply_param(self, i: int, value, now=None):
        e = self.param_toc.entries[i]
        fmt = self.param_toc.fmt(i)
        if fmt == "<f":
            value = float(value)
        else:
            value = int(value)
        self.params[i] = value
        name = e.full_name
        if name == "sound.effect":
            self.buzzer.set_params(effect=value, now=now)
        elif name == "sound.freq":
            self.buzzer.set_params(freq=value, now=now)
        elif name in ("vibro.freq", "vibro.duty") and self.vibro is not None:
            self._vibro_param(i, name, value, now)
        elif name in ("vibro.kick", "vibro.brake") and self.vibro is not None:
            c = min(max(int(value), 0), VIBRO_SHAPE_MAX_MS)
            if c != value:
                log.warning("%s: %s=%r outside 0..%d ms: clamped to %d ms", self.name, name, value,
                            VIBRO_SHAPE_MAX_MS, c)
                self.params[i] = c
                self.pending_param_pushes.append(i)
            if name == "vibro.kick":
                self.kick_ms = c
            else:
                self.brake_ms = c
        elif name == "kalman.resetEstimation" and value:
            self.reset_estimation_requested = True
            self.params[i] = 0        # the estimator clears the flag once it has reset
            self.pending_param_pushes.append(i)
        elif name == "stabilizer.stop" and value:
            self._kill_motors("stabilizer.stop set")
        elif name == "led.bitmask":
            self.led_bitmask = value & 0xFF
        elif name == "stabilizer.estimator" and value not in (0, 1, 2, 3, 4, 5):
            log.warning("%s: stabilizer.estimator=%d is not an estimator; keeping the complementary one",
                        self.name, value)

    # ---- the vibromotor pin
    def _vibro_param(self, i, name, value, now):
        """The dandelion firmware's vibro.* callback: drive the PWM now. A refused or clamped value is
        written back and pushed (2:3), so cflib's cached value is the one in force."""
        applied, problem = (self.vibro.set_freq if name == "vibro.freq" else self.vibro.set_duty)(value)
        if problem:
            log.warning("%s: %s=%r %s", self.name, name, value, problem)
        if applied != value or problem:
            self.params[i] = applied
            self.pending_param_pushes.append(i)
        t = now if now is not None else (self._last_control_t if self._last_control_t is not None
                                         else self.boot_time_s)
        self._show_motor(t)

    def _show_motor(self, t):
        """The pin: the vibro drive while vibro.freq > 0, else the sound task's output."""
        v, b = self.vibro, self.buzzer
        if v is not None and v.freq_hz > 0:
            e = self.motor.show(t, True, v.freq_hz, v.duty_pct / 100.0, v.freq_hz, -1, "vibro")
        else:
            e = self.motor.show(t, b.on, b.freq_hz, 0.5, b.freq, b.effect, "sound")
        if e is not None:
            self.edges_out.append(e)
            if self.erm is not None:
                # The motor runs on the old drive up to the pin change. Kick and brake are the modified
                # firmware's (vibro.kick / vibro.brake); the stock firmware only switches the tone.
                self.vibromotor_run(e.time_s)
                shaped = v is not None
                self.drive.set(e.time_s, e.on, e.freq_hz, e.duty,
                               kick_s=(self.kick_ms / 1000.0 if shaped else 0.0), kick_u=self.erm.type.overdrive_ratio,
                               brake_s=(self.brake_ms / 1000.0 if shaped else 0.0), brake_u=1.0)

    def vibromotor_run(self, t: float):
        """Advance the motor's speed to t (no-op if not modelled or t is not later); felt edges queue up."""
        erm = self.erm
        if erm is not None and t > erm.t:
            if erm.speed == 0.0 and self.drive.idle(erm.t):
                erm.t = t           # at rest and undriven: nothing to integrate
            else:
                self.felt_out.extend(erm.run(t, self.drive))
                if self.drive.idle(t) and abs(erm.speed) < 1e-4:
                    erm.speed = 0.0     # stopped (the exponential's tail is below anything felt)

    def take_felt(self):
        """The felt onset/offset edges (vibromotor.FeltEdge) since the last call, in time order."""
        out, self.felt_out = self.felt_out, []
        return out

    def sound_tick(self, now: float):
        """The sound task's 10 ms timer (buzzer.py); its output reaches the motor unless vibro owns it."""
        for e in self.buzzer.update(now):
            self._show_motor(e.time_s)

    def take_edges(self):
        """The motor edges made since the last call (VibrationEdge, in time order)."""
        out, self.edges_out = self.edges_out, []
        return out

    @property
    def kalman_active(self) -> bool:
        return self.param("stabilizer.estimator") == 2

    def pushes(self):
        out = [P.packet(P.PORT_PARAM, 3, struct.pack("<BH", 1, i) + self._param_bytes(i))
               for i in self.pending_param_pushes]
        self.pending_param_pushes = []
        return out

    # ---- packet dispatch
    def handle(self, data: bytes, now: float):
        """Process one datagram from the client; returns the list of reply datagrams."""
        if not data:
            return []
        if data == P.SCAN_PROBE:
            return [P.SCAN_PROBE]
        port, ch = P.split_header(data[0])
        p = data[1:]
        try:
            fn = self._dispatch.get(port)
            out = fn(self, ch, p, now) if fn else self._unknown(port, ch, p)
        except (struct.error, IndexError, ValueError) as exc:
            self._warn(("bad", port, ch), "malformed packet on port %d channel %d (%d bytes): %s",
                       port, ch, len(p), exc)
            out = []
        return (out or []) + self.pushes()

    def take_console(self):
        """Console packets waiting for a connected client (the boot text), once."""
        out, self.console_out = self.console_out, []
        return out

    def _warn(self, key, msg, *args):
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s: " + msg, self.name, *args)

    def _unknown(self, port, ch, p):
        self._warn(("port", port, ch), "ignoring packet on unsupported port %d channel %d", port, ch)
        return []

    def _linkctrl(self, ch, p, now):
        if ch == 0:       # echo (cflib's 10 Hz ping): unchanged
            return [P.packet(P.PORT_LINKCTRL, 0, p)]
        if ch == 1:       # link source
            return [P.packet(P.PORT_LINKCTRL, 1, P.LINK_SOURCE.ljust(P.MAX_PAYLOAD, b"\0"))]
        return []         # 2: sink

    def _platform(self, ch, p, now):     # port 13 (platform.py)
        return self.platform.handle(ch, p, now)

    def _mem(self, ch, p, now):          # port 4 (memory.py)
        return self.memory.handle(ch, p, now)

    # ---- TOCs
    def _toc(self, toc: P.Toc, port: int, p):
        cmd = p[0]
        if cmd == P.TOC_CMD_INFO_V2:
            return [P.packet(port, 0, toc.info())]
        if cmd == P.TOC_CMD_ITEM_V2:
            (i,) = struct.unpack_from("<H", p, 1)
            self.toc_item_requests += 1
            if i < len(toc):
                return [P.packet(port, 0, toc.item(i))]
            self._warn(("toc", port, i), "TOC item %d requested on port %d, TOC has %d", i, port, len(toc))
            return []
        self._warn(("toccmd", port, cmd), "unsupported TOC command %d on port %d (protocol v1?)", cmd, port)
        return []

    LED_NAMES = ("blue_l", "green_l", "red_l", "green_r", "red_r", "blue_r")

    @property
    def leds(self):
        """{led: on} while led.bitmask overrides the LED sequencer (bit 7 set), else None (led.c)."""
        if not self.led_bitmask & 0x80:
            return None
        return {n: bool(self.led_bitmask & (1 << i)) for i, n in enumerate(self.LED_NAMES)}

    # ---- params (params.py)
    def _param(self, ch, p, now):
        return self.param_port.handle(ch, p, now)

    # ---- logging (log_port.py)
    def _logging(self, ch, p, now):
        return self.log_port.handle(ch, p, now)

    @property
    def log_blocks(self):
        return self.log_port.blocks

    def due_log_packets(self, now: float):
        """Log data packets due at ``now``: [block, 24-bit ms timestamp, values...] on 5:2."""
        return self.log_port.due_packets(now)

    def log_values(self, vids=None):
        """Current values of log TOC variables (all, or the TOC indices ``vids``), in that order."""
        if self._getters is None:
            self._getters = [_LOG_GETTERS.get(e.full_name, _zero) for e in self.log_toc.entries]
        s = self.sensors()
        g = self._getters
        if vids is None:
            vids = range(len(g))
        return [g[i](self, s) for i in vids]

    def _target(self):
        goal = self.last_goal
        return goal if goal is not None and goal.pos is not None else None

    def _thrust(self, s):
        return s.thrust_ratio * HOVER_THRUST if self.motors_on else 0.0

    # ---- streamed setpoints
    def _stream_set(self, sp: StreamSetpoint, now):
        self.setpoint_count += 1
        if self.locked:
            return
        self.stream = sp
        self.stream_t = now
        self.stream_relaxed = False
        self.priority = PRIO_CRTP
        if not self.planner.is_idle():
            self.planner.stop()       # commanderSetSetpoint at CRTP priority stops the HL planner

    def _commander(self, ch, p, now):       # port 3: legacy roll, pitch, yaw rate, thrust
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

    def _generic(self, ch, p, now):          # port 7
        if ch == 1:                          # meta: notify setpoint stop [00, u32 remain ms]
            if p[0] == 0:
                remain_s = struct.unpack_from("<I", p, 1)[0] / 1000.0 if len(p) >= 5 else 0.0
                remain_s = max(remain_s, MIN_RELAX_REMAIN_S)
                if self.stream is not None:
                    self.stream_t = min(self.stream_t, now - max(0.0, SHUTDOWN_TIMEOUT_S - remain_s))
                self.stream_relaxed = True
                if self.priority == PRIO_CRTP:
                    self.priority = PRIO_HIGHLEVEL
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
            self._warn(("sp", t), "unsupported setpoint type %d ignored", t)
            return []
        vals = [*sp.pos, *sp.vel, *sp.acc, sp.yaw_deg or 0.0, sp.yaw_rate_dps]
        if not all(map(math.isfinite, vals)):
            self._warn(("spnan", t), "non-finite setpoint (type %d) ignored", t)
            return []
        self._stream_set(sp, now)
        return []

    # ---- localization
    def _localization(self, ch, p, now):
        if ch == 0:
            x, y, z = struct.unpack_from("<fff", p, 0)
            self._extpos((x, y, z), now)
            return []
        t = p[0]
        if t == 8:                             # ext pose x, y, z, qx, qy, qz, qw
            x, y, z, qx, qy, qz, qw = struct.unpack_from("<fffffff", p, 1)
            self._extpos((x, y, z), now)
        elif t == 3:
            self.emergency_stop("emergency stop (localization port)")
        elif t == 4:
            self.estop_watchdog_t = now
        return []

    def _extpos(self, pos, now):
        if not all(map(math.isfinite, pos)):
            self._warn("extnan", "non-finite external position ignored")
            return
        self.extpos = pos
        self.extpos_t = now
        self.extpos_count += 1

    # ---- high-level commander (hl_commander.py)
    def _hl(self, ch, p, now):
        return self.hl.handle(ch, p, now)

    @property
    def group_mask(self) -> int:
        return self.hl.group_mask

    def hl_stop(self):
        """HL stop: the planner idles; if it was steering, the motors stop."""
        self.planner.stop()
        if self.priority == PRIO_HIGHLEVEL:
            self._kill_motors("high-level stop")

    def hl_started(self):
        """A plan was started: the HL commander steers unless a streamed setpoint holds priority."""
        self._hl_finished = False
        if self.priority != PRIO_CRTP:
            self.priority = PRIO_HIGHLEVEL

    # ---- supervisor
    @property
    def can_fly(self) -> bool:
        return self.armed and not self.locked and not self.crashed and self.battery.state != PM_SHUTDOWN

    def supervisor_bits(self) -> int:
        bits = 0
        hl_active = self.priority == PRIO_HIGHLEVEL and not self.planner.is_idle()
        for bit, on in ((BIT_CAN_BE_ARMED, not self.locked), (BIT_IS_ARMED, self.armed),
                        (BIT_AUTO_ARMED, self.auto_arm), (BIT_CAN_FLY, self.can_fly),
                        (BIT_FLYING, self.motors_on), (BIT_LOCKED, self.locked), (BIT_CRASHED, self.crashed),
                        (BIT_HL_ACTIVE, hl_active), (BIT_HL_FINISHED, self._hl_finished),
                        (BIT_HL_DISABLED, not hl_active)):
            if on:
                bits |= 1 << bit
        return bits

    def _supervisor(self, ch, p, now):
        cmd = p[0]
        if ch == 0 and cmd == 0x0C:
            return [P.packet(P.PORT_SUPERVISOR, 0, struct.pack("<BH", 0x8C, self.supervisor_bits()))]
        if ch == 1:
            if cmd == 0x01:
                ok = self._arm(bool(p[1]) if len(p) > 1 else True)
                return [P.packet(P.PORT_SUPERVISOR, 1, bytes([0x81, int(ok), int(self.armed)]))]
            if cmd == 0x02:
                ok = self._recover()
                return [P.packet(P.PORT_SUPERVISOR, 1, bytes([0x82, int(ok), int(not self.crashed)]))]
            if cmd == 0x03:
                self.emergency_stop("emergency stop (supervisor)")
                return []
            if cmd == 0x04:
                self.estop_watchdog_t = now
                return []
        return []

    def _arm(self, do_arm: bool) -> bool:
        if self.locked:
            return False
        self.armed = do_arm
        if not do_arm:
            self._kill_motors("disarmed")
        return True

    def _recover(self) -> bool:
        if self.locked or not self.crashed:
            return not self.locked
        if self.motors_on:
            return False
        self.crashed = False
        return True

    def emergency_stop(self, why: str):
        self._lock(why)

    def _lock(self, why: str):
        if not self.locked:
            self.events.append((self._last_control_t, f"locked: {why}"))
            log.info("%s: %s -> motors off, locked until reboot", self.name, why)
        self.locked = True
        self.lock_reason = why
        self._kill_motors(why)

    def _kill_motors(self, why: str):
        self.planner.stop()
        self.motors_on = False
        self.priority = PRIO_DISABLE
        self.stream = None

    def crash(self, why: str):
        """Called by the server on a collision: motors off, crashed until recovered on the ground."""
        if not self.crashed:
            self.events.append((self._last_control_t, f"crashed: {why}"))
        self.crashed = True
        self._kill_motors(why)

    # ---- the commander's output, every physics tick
    def control(self, now: float) -> ControlOut:
        dt = 0.0 if self._last_control_t is None else max(0.0, now - self._last_control_t)
        self._last_control_t = now
        if self.estop_watchdog_t is not None and now - self.estop_watchdog_t > ESTOP_WATCHDOG_S:
            self.estop_watchdog_t = None
            self.emergency_stop("emergency-stop watchdog expired")
        if self.battery.state == PM_SHUTDOWN and (self.motors_on or not self.locked):
            self._lock("battery shutdown (vbat < 3.0 V)")
        out = self._select(now)
        if out.motors_on and not self.can_fly:
            out = ControlOut(False)
        self.motors_on = out.motors_on
        if out.motors_on:
            self.last_goal = out
            self._update_yaw(dt)
        return out

    def motor_power_override(self):
        """The mean PWM (0..65535) forced by motorPowerSet.enable 1 (m1..m4) or 2 (all m1), else None
        (motors.c). The model has one thrust: the mean of the four drives it, no torque."""
        if "motorPowerSet.enable" not in self.param_toc.index:
            return None
        mode = self.param("motorPowerSet.enable")
        if mode == 1:
            return sum(self.param(f"motorPowerSet.m{i}") for i in range(1, 5)) / 4.0
        if mode in (2, 3):
            return float(self.param("motorPowerSet.m1"))
        return None

    def _select(self, now) -> ControlOut:
        pwm = self.motor_power_override()
        if pwm is not None:          # open loop: the thrust of the forced PWM, no attitude (level)
            if pwm <= 0:
                return ControlOut(False)
            return ControlOut(True, (MODE_ACC,) * 3, None, None, np.array([0.0, 0.0, G * pwm / HOVER_THRUST - G]))
        sp = self.stream
        # The HL commander steers once the stream is relaxed (or gone) and it has a plan.
        if self.priority != PRIO_CRTP and not self.planner.is_idle():
            self.priority = PRIO_HIGHLEVEL
            g = self.planner.evaluate(now)
            if self.planner.finished(now):
                self._hl_finished = True
                if self.planner.state is PlannerState.LANDING:
                    self.planner.stop()
                    self.motors_on = False
                    self.priority = PRIO_DISABLE
                    self.stream = None
                    self.events.append((now, "landed: motors off"))
                    return ControlOut(False)
            self._yaw_target, self._yaw_rate = math.degrees(g.yaw), None
            return ControlOut(True, (MODE_POS,) * 3, g.pos, g.vel, g.acc)
        if sp is None:
            return ControlOut(False)
        age = now - self.stream_t
        if age > SHUTDOWN_TIMEOUT_S:
            if self.motors_on:
                self._lock(f"setpoint watchdog: no setpoint for {age:.3f} s (> {SHUTDOWN_TIMEOUT_S:g} s)")
            self.stream = None
            self.priority = PRIO_DISABLE
            return ControlOut(False)
        if not sp.thrust:
            return ControlOut(False)
        mode = list(sp.mode)
        pos = np.array(sp.pos, float)
        vel = np.array(sp.vel, float)
        acc = np.array(sp.acc, float)
        c, sn = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        if sp.body_vel:
            vel[:2] = (c * vel[0] - sn * vel[1], sn * vel[0] + c * vel[1])
            acc[:2] = (c * acc[0] - sn * acc[1], sn * acc[0] + c * acc[1])
        if sp.yaw_deg is not None:
            self._yaw_target, self._yaw_rate = sp.yaw_deg, None
        else:
            self._yaw_target, self._yaw_rate = None, sp.yaw_rate_dps
        if age > STABILIZE_TIMEOUT_S:
            # Level out: no horizontal thrust (light drag only), zero yaw rate; the height loop stays.
            if self._levelled_stream_t != self.stream_t:
                self._levelled_stream_t = self.stream_t
                self.events.append((now, f"setpoint watchdog: level out, no setpoint for {age:.3f} s "
                                         f"(> {STABILIZE_TIMEOUT_S:g} s)"))
            mode[0] = mode[1] = MODE_ACC
            s = self.sensors()
            acc[:2] = (-0.3 * s.est_vel[0], -0.3 * s.est_vel[1])
            self._yaw_target, self._yaw_rate = None, 0.0
        return ControlOut(True, tuple(mode), pos, vel, acc)

    def _update_yaw(self, dt):
        tgt, rate = getattr(self, "_yaw_target", None), getattr(self, "_yaw_rate", None)
        if tgt is not None:
            err = (tgt - self.yaw_deg + 180.0) % 360.0 - 180.0
            self.yaw_deg += err * min(1.0, dt / 0.15)        # ~150 ms yaw loop
        elif rate:
            self.yaw_deg += rate * dt
        self.yaw_deg = (self.yaw_deg + 180.0) % 360.0 - 180.0

    _dispatch = {
        P.PORT_LINKCTRL: _linkctrl, P.PORT_PLATFORM: _platform, P.PORT_MEM: _mem, P.PORT_PARAM: _param,
        P.PORT_LOGGING: _logging, P.PORT_COMMANDER: _commander, P.PORT_COMMANDER_GENERIC: _generic,
        P.PORT_LOCALIZATION: _localization, P.PORT_SETPOINT_HL: _hl, P.PORT_SUPERVISOR: _supervisor,
        P.PORT_CONSOLE: lambda self, ch, p, now: [],
    }
