"""One simulated Crazyflie's firmware: its state, CRTP dispatch, param callbacks, the vibromotor pin, the lock
and the output of each physics tick. Each CRTP port has its own module: link control and console here,
params (params.py), logging (log_port.py), memory (memory.py), commander ports 3 and 7 and the setpoint
watchdog (commander.py), localization (localization.py), high-level commander (hl_commander.py,
planner.py, trajectory.py), supervisor (supervisor.py), platform (platform.py); the TOCs (tocs.py) and the
battery (battery.py) too.

Pure and time-injected: ``handle(datagram, now)`` returns the reply datagrams, ``control(now)`` gives the
setpoint the onboard controller tracks (in the estimate frame), ``due_log_packets(now)`` the log data due.
The server (dandelion.sim.server) owns sockets, clocks and the vectorized dynamics. Rules kept from
crazyflie-firmware: docs/crtp.md, and each port's module.
- Buzzer deck params drive the vibromotor model (buzzer.py). Firmware "dandelion" (the paper's modified
  firmware) adds the vibro.freq / vibro.duty params, applied when the write is handled (buzzer.py).
- A lock (emergency stop, setpoint watchdog in flight, battery shutdown) stops the motors until reboot.
Units: m, m/s, m/s², degrees where the CRTP field is in degrees (position setpoint yaw), rad for the
high-level commander's yaw; time in s (monotonic).
"""
import logging
import math
import struct
import zlib

from . import protocol as P
from .battery import PM_SHUTDOWN, Battery
from .buzzer import BuzzerDeck, MotorOutput, VibroDrive
from .commander import HOVER_THRUST, PRIO_CRTP, PRIO_DISABLE, PRIO_HIGHLEVEL, CommanderPort, ControlOut
from .hl_commander import HighLevelCommander
from .localization import LocalizationPort
from .log_port import LogPort
from .memory import MemoryPort
from .params import ParamPort, PersistentStore
from .planner import Planner
from .platform import PlatformPort, boot_text, console_packets
from .supervisor import SupervisorPort
from .tocs import STOCK_DEFAULTS, VIBRO_SHAPE_MAX_MS, check_firmware, log_getters
from .vibromotor import DEFAULT_FELT_THRESHOLD, DriveSignal, ErmMotor, MotorType

log = logging.getLogger(__name__)

ESTOP_WATCHDOG_S = 1.0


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
        self.commander = CommanderPort(self)
        self.localization = LocalizationPort(self)
        self.supervisor = SupervisorPort(self)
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
            self._getters = log_getters(self.log_toc)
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

    # ---- the lock: motors off until reboot (supervisor.py reports it)
    @property
    def can_fly(self) -> bool:
        return self.armed and not self.locked and not self.crashed and self.battery.state != PM_SHUTDOWN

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
        out = self.commander.select(now)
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
        P.PORT_LOGGING: _logging, P.PORT_SETPOINT_HL: _hl,
        P.PORT_COMMANDER: lambda self, ch, p, now: self.commander.legacy(ch, p, now),
        P.PORT_COMMANDER_GENERIC: lambda self, ch, p, now: self.commander.generic(ch, p, now),
        P.PORT_LOCALIZATION: lambda self, ch, p, now: self.localization.handle(ch, p, now),
        P.PORT_SUPERVISOR: lambda self, ch, p, now: self.supervisor.handle(ch, p, now),
        P.PORT_CONSOLE: lambda self, ch, p, now: [],
    }
