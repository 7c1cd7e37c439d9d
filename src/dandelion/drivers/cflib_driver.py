"""The cflib driver: one cflib link per drone, radio:// in the lab and udp:// to the software Crazyflies.

Built on cflib 0.1.34's own classes: Crazyflie (with its TocCache), Swarm (parallel connect), Commander
(streamed position / full-state setpoints, notify-setpoint-stop), HighLevelCommander (takeoff, land, go_to,
stop), Extpos (mocap poses), Param, Log/LogConfig and Supervisor (emergency stop). Written by hand only what
cflib lacks: timeouts on every wait (SyncCrazyflie.open_link and Param waits have none or 60 s), a link
watchdog (cflib never notices a hung UDP peer, specs/crtp.md "Link loss"), the setpoint keep-alive and
timeout, and the vibromotor (specs/haptics.md "The actuator"): on the modified (dandelion) firmware, found
at connect by its vibro.freq param, every frequency is one param write; on stock firmware the buzzer
deck's tone (sound.effect 12 + sound.freq) from 5 Hz, host-side gating below.

Threads: cflib's receive thread runs the log/param/link callbacks; they only record data and emit events
(Param.set_value is never called from them, crtp.md). One scheduler thread (monotonic clock) serves every
drone: the 100 Hz tick (setpoint keep-alive, extpos flush, watchdogs) and the vibration gate edges.
"""
import logging
import math
import os
import queue
import threading
import time
from collections import deque
from typing import Callable, Dict, List, Optional, Sequence

from dandelion.core.setpoint import SetpointMode
from dandelion.drivers.base import (BatteryState, DroneHealth, DroneLink, DronePose, DroneSwarm, EventKind,
                                    FlightMode, HealthEvent, LinkState)
from dandelion.drivers.config import CrazyflieConfig, DriverSettings, SwarmConfig
from dandelion.drivers.health import HealthMonitor
from dandelion.drivers.scheduler import GatePlan, SchedulerThread
from dandelion.warning_filters import import_cflib

log = logging.getLogger(__name__)

_crtp_ready = False
_crtp_lock = threading.Lock()


def init_cflib():
    """cflib.crtp.init_drivers() once per process (it scans nothing; it only registers the drivers)."""
    global _crtp_ready
    with _crtp_lock:
        if not _crtp_ready:
            import_cflib("cflib.crtp").init_drivers()
            _crtp_ready = True


POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")
VIBRO_FREQ_PARAM = "vibro.freq"     # the dandelion firmware's vibromotor frequency (float32 Hz, 0 = off)
VIBRO_KICK_PARAM = "vibro.kick"     # its overdrive at onset (uint16 ms, 0 = off)
VIBRO_BRAKE_PARAM = "vibro.brake"   # its reverse-drive brake at offset (uint16 ms, 0 = off)
QUAT_VARS = ("stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz", "stateEstimate.qw")
STATUS_VARS = ("pm.vbat", "pm.state", "supervisor.info")
HL_HOLD_GOTO_S = 1.0        # go_to duration used to hold at the last setpoint (HOLD)


def _toc_has(toc, name: str) -> bool:
    """Whether a cflib Toc holds group.name (Toc.get_element_by_complete_name logs a warning when not)."""
    group, _, var = name.partition(".")
    return toc is not None and var in toc.toc.get(group, {})


def _finite(values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def decompress_quaternion(comp: int):
    """Inverse of cflib.utils.encoding.compress_quaternion (firmware quatdecompress): (x, y, z, w)."""
    mask = (1 << 9) - 1
    i_largest = comp >> 30
    sum_squares = 0.0
    q = [0.0] * 4
    for i in range(3, -1, -1):
        if i != i_largest:
            mag = comp & mask
            negbit = (comp >> 9) & 0x1
            comp >>= 10
            q[i] = (mag / mask) / math.sqrt(2)
            if negbit:
                q[i] = -q[i]
            sum_squares += q[i] * q[i]
    q[i_largest] = math.sqrt(max(0.0, 1.0 - sum_squares))
    return tuple(q)


class CflibDrone(DroneLink):
    """One Crazyflie over cflib. Thread-safe; no public method raises because of the link or its input."""

    def __init__(self, cfg: CrazyflieConfig, settings: DriverSettings, scheduler: SchedulerThread,
                 emit: Callable[[HealthEvent], None], clock: Callable[[], float] = time.monotonic):
        init_cflib()
        self.cfg, self.settings, self.sched, self._emit_cb, self.clock = cfg, settings, scheduler, emit, clock
        self.name, self.uri = cfg.name, cfg.uri
        cache = os.path.expanduser(settings.toc_cache_dir) if settings.toc_cache_dir else None
        if cache:
            os.makedirs(cache, exist_ok=True)
        self.cf = _crazyflie_class()(ro_cache=None, rw_cache=cache)
        self.monitor = HealthMonitor(settings.link_timeout_s, settings.battery_low_v, settings.battery_critical_v)
        self._lock = threading.RLock()
        self._connected_ev = threading.Event()
        self._fully_ev = threading.Event()
        self._failed_msg: Optional[str] = None
        self.mode = FlightMode.IDLE
        self._mode_job = None
        self._setpoint = None              # (kind, args) of the latest streamed setpoint
        self._setpoint_rx_s = None         # when the latest setpoint was given to us
        self._setpoint_tx_s = None         # when a setpoint last left for the drone
        self._hold_since_s = None
        self._extpos_pending = None
        self._extpos_tx_s = None
        self._extpos_rx_s = None
        self._extpos_tokens, self._extpos_tokens_t = 2.0, None
        self._pose: Optional[DronePose] = None
        self._pose_quat = (0.0, 0.0, 0.0, 1.0)
        self._params_ok = set()
        self._log_configs = []
        self._last_event = ""
        # Vibration: mode, frequency, the gate's generation (a new command cancels the old gate's jobs).
        self.vibration_mode = "off"
        self.vibration_freq_hz = 0.0
        self.vibration_actuator = ""      # modified | stock | none, decided at connect (_pick_actuator)
        self._vib_gen = 0
        self._vib_jobs = []
        self.vibration_sent = deque(maxlen=10000)   # (t_s, on, freq_hz) of every edge sent, for tests/bench
        self.counters = {"setpoints": 0, "keepalive": 0, "extpos": 0, "extpos_dropped": 0, "param_writes": 0}
        self.cf.connected.add_callback(self._on_connected)
        self.cf.fully_connected.add_callback(self._on_fully_connected)
        self.cf.connection_failed.add_callback(self._on_connection_failed)
        self.cf.connection_lost.add_callback(self._on_connection_lost)
        self.cf.packet_received.add_callback(self._on_packet)

    # ---- events ---------------------------------------------------------------------------------------
    def _emit(self, kind: EventKind, message: str):
        ev = HealthEvent(self.name, kind, self.clock(), message)
        self._last_event = f"{kind.value}: {message}"
        try:
            self._emit_cb(ev)
        except Exception:
            log.exception("%s: event listener failed on %s", self.name, ev)

    def _emit_all(self, changes):
        for kind, msg in changes:
            self._emit(kind, msg)

    # ---- cflib callbacks (cflib's receive thread: record and emit only) -------------------------------
    def _on_connected(self, uri):
        self._connected_ev.set()

    def _on_fully_connected(self, uri):
        self._fully_ev.set()

    def _on_connection_failed(self, uri, msg):
        self._failed_msg = str(msg)
        self._connected_ev.set()
        self._fully_ev.set()

    def _on_connection_lost(self, uri, msg):
        with self._lock:
            # cflib closed the link: nothing can be sent any more; the firmware's own watchdog (0.5 s level
            # out, 2 s motors off) takes over on the drone. Forget the stream so no hold/land is attempted.
            self._setpoint = None
            self._set_mode(FlightMode.IDLE)
        self._emit_all(self.monitor.lost(str(msg)))
        self._connected_ev.set()
        self._fully_ev.set()

    def _on_packet(self, pk):
        if self.monitor.link_state in (LinkState.UP, LinkState.DEAD):
            changes = self.monitor.packet(self.clock())
            if changes:
                self._emit_all(changes)
        else:
            self.monitor.last_packet_s = self.clock()

    def _on_pose(self, ts, data, logconf):
        now = self.clock()
        try:
            p = tuple(float(data[v]) for v in POSE_VARS)
            if all(v in data for v in QUAT_VARS):
                self._pose_quat = tuple(float(data[v]) for v in QUAT_VARS)
            elif "stateEstimateZ.quat" in data:
                self._pose_quat = decompress_quaternion(int(data["stateEstimateZ.quat"]))
            elif "stateEstimate.yaw" in data:  # degrees; roll/pitch left out (their legacy sign conventions)
                h = math.radians(float(data["stateEstimate.yaw"])) / 2.0
                self._pose_quat = (0.0, 0.0, math.sin(h), math.cos(h))
        except (KeyError, TypeError, ValueError):
            return
        self._pose = DronePose(p, self._pose_quat, now)

    def _on_status(self, ts, data, logconf):
        now = self.clock()
        changes = []
        if "pm.vbat" in data:
            changes += self.monitor.battery(float(data["pm.vbat"]), int(data.get("pm.state", 0)), now)
        if "supervisor.info" in data:
            changes += self.monitor.supervisor(int(data["supervisor.info"]), now)
        self._emit_all(changes)
        if any(k is EventKind.BATTERY_CRITICAL for k, _ in changes) and self.settings.land_on_battery_critical:
            # Not from this (cflib) thread: land from the scheduler thread.
            self.sched.call_later(0.0, self._battery_land)

    def _battery_land(self):
        if self.mode in (FlightMode.TAKEOFF, FlightMode.HOVER, FlightMode.STREAMING, FlightMode.HOLD):
            self._emit(EventKind.AUTO_LAND, "battery critical: landing")
            self.land(self.settings.land_duration_s)

    # ---- connect -------------------------------------------------------------------------------------
    def connect(self) -> bool:
        s = self.settings
        t0 = self.clock()
        with self._lock:
            self._connected_ev.clear()
            self._fully_ev.clear()
            self._failed_msg = None
            self.monitor.reset()
            self.monitor.link_state = LinkState.CONNECTING
            self._log_configs = []
            self._set_mode(FlightMode.IDLE)
            self._pose = None
        if self.cf.link is not None:  # a LOST/DEAD link left open: close it before reopening
            self._safe_close_link()
        self.cf.open_link(self.uri)
        ok = self._connected_ev.wait(s.connect_timeout_s) and self._failed_msg is None \
            and self.monitor.link_state is LinkState.CONNECTING
        if ok:
            ok = self._fully_ev.wait(s.params_timeout_s) and self._failed_msg is None \
                and self.monitor.link_state is LinkState.CONNECTING
            why = "param values did not arrive within %.1f s" % s.params_timeout_s
        else:
            why = "link/TOC not ready within %.1f s" % s.connect_timeout_s
        if not ok:
            why = self._failed_msg.strip().splitlines()[0] if self._failed_msg else why
            self.monitor.link_state = LinkState.FAILED
            self._safe_close_link()
            self._emit(EventKind.CONNECT_FAILED, f"{self.uri}: {why}")
            return False
        self.monitor.link_up(self.clock())
        # Kalman (extpos is fused only by the Kalman estimator) and the high-level commander (crtp.md).
        for name, value in (("stabilizer.estimator", s.estimator), ("commander.enHighLevel", 1)):
            self.set_param_confirmed(name, value, s.param_set_timeout_s)
        self._start_logs()
        self.connect_time_s = self.clock() - t0
        why = self._pick_actuator() + self._shape_vibration()
        self._emit(EventKind.CONNECTED, f"{self.uri} in {self.connect_time_s * 1e3:.0f} ms; vibromotor: {why}")
        return True

    def _pick_actuator(self) -> str:
        """modified | stock | none from the param TOC and settings.vibration_actuator; returns the reason."""
        want = self.settings.vibration_actuator
        has_vibro = self.has_param(VIBRO_FREQ_PARAM)
        has_sound = self.has_param("sound.effect") and self.has_param("sound.freq")
        if has_vibro and want in ("auto", "modified"):
            self.vibration_actuator = "modified"
            return f"modified firmware ({VIBRO_FREQ_PARAM} in the param TOC): every frequency set directly"
        if want == "modified":
            self.vibration_actuator = "none"
            self._emit(EventKind.COMMAND_FAILED, f"vibration_actuator=modified but {VIBRO_FREQ_PARAM} is not in "
                                                 f"the param TOC (stock firmware?): no vibration")
            return "none (modified firmware required, not found)"
        self.vibration_actuator = "stock" if has_sound else "none"
        if not has_sound:
            return "none (neither vibro.freq nor sound.effect/sound.freq in the param TOC)"
        forced = " (forced by vibration_actuator=stock)" if has_vibro else ""
        return (f"stock buzzer deck{forced}: sound.effect {self.settings.vibration_effect} from "
                f"{self.settings.vibration_min_firmware_hz:g} Hz, host gating below")

    def _shape_vibration(self) -> str:
        """On the modified firmware, its onset overdrive and offset brake (vibro.kick / vibro.brake, ms) from the
        settings, confirmed; the stock firmware cannot shape the drive. Returns what was set, for the log."""
        if self.vibration_actuator != "modified":
            return ""
        s = self.settings
        done = []
        for name, ms in ((VIBRO_KICK_PARAM, s.vibration_kick_ms), (VIBRO_BRAKE_PARAM, s.vibration_brake_ms)):
            if not self.has_param(name):
                done.append(f"{name} not in the TOC")
            elif self.set_param_confirmed(name, int(ms), s.param_set_timeout_s):
                done.append(f"{name}={int(ms)} ms")
        return "; " + ", ".join(done)

    def _safe_close_link(self):
        try:
            self.cf.close_link()
        except Exception as exc:
            log.warning("%s: close_link failed: %s", self.name, exc)

    def has_param(self, name: str) -> bool:
        return _toc_has(self.cf.param.toc, name)

    def set_param_confirmed(self, name: str, value, timeout_s: float) -> bool:
        """Write a param and wait (bounded) for the drone's echo. Never call from a cflib callback."""
        if not self.has_param(name):
            self._emit(EventKind.COMMAND_FAILED, f"param {name} not in the drone's TOC")
            return False
        group, pname = name.split(".", 1)
        done = threading.Event()

        def on_update(complete_name, value_s):
            done.set()
        self.cf.param.add_update_callback(group=group, name=pname, cb=on_update)
        try:
            self.cf.param.set_value(name, value)
            self.counters["param_writes"] += 1
            if done.wait(timeout_s):
                self._params_ok.add(name)
                return True
            self._emit(EventKind.COMMAND_FAILED, f"param {name}={value}: no echo within {timeout_s:.1f} s")
        except Exception as exc:
            self._emit(EventKind.COMMAND_FAILED, f"param {name}={value}: {exc}")
        finally:
            self.cf.param.remove_update_callback(group=group, name=pname, cb=on_update)
        return False

    def _set_param_async(self, name: str, value) -> bool:
        """Fire-and-forget param write (vibration edges): cflib queues it; the echo is not awaited."""
        try:
            self.cf.param.set_value(name, value)
            self.counters["param_writes"] += 1
            return True
        except Exception as exc:
            self._emit(EventKind.COMMAND_FAILED, f"param {name}={value}: {exc}")
            return False

    def _start_logs(self):
        from cflib.crazyflie.log import LogConfig
        toc = self.cf.log.toc

        def have(v):
            return _toc_has(toc, v)
        blocks = []
        if all(have(v) for v in POSE_VARS):
            pose = LogConfig(name="dandelion_pose", period_in_ms=int(round(self.settings.pose_log_period_s * 1000)))
            for v in POSE_VARS:
                pose.add_variable(v, "float")
            # 12 bytes of position leave room for 4 floats (16) only up to 26 bytes: use the compressed quaternion.
            if have("stateEstimateZ.quat"):
                pose.add_variable("stateEstimateZ.quat", "uint32_t")
            elif have("stateEstimate.yaw"):
                pose.add_variable("stateEstimate.yaw", "float")
            blocks.append((pose, self._on_pose))
        else:
            self._emit(EventKind.COMMAND_FAILED, f"no pose log: {POSE_VARS} not all in the log TOC")
        status_vars = [v for v in STATUS_VARS if have(v)]
        if status_vars:
            status = LogConfig(name="dandelion_status",
                               period_in_ms=int(round(self.settings.status_log_period_s * 1000)))
            for v in status_vars:
                status.add_variable(v)
            blocks.append((status, self._on_status))
        for lc, cb in blocks:
            try:
                self.cf.log.add_config(lc)
                lc.data_received_cb.add_callback(cb)
                lc.start()
                self._log_configs.append(lc)
            except (KeyError, AttributeError) as exc:
                self._emit(EventKind.COMMAND_FAILED, f"log block {lc.name}: {exc}")

    def close(self) -> None:
        with self._lock:
            self._cancel_vibration()
            self._setpoint = None
            if self._mode_job:
                self._mode_job.cancel()
        if self.monitor.link_state in (LinkState.UP, LinkState.DEAD) and self.cf.link is not None:
            if self.vibration_mode not in ("off", "unavailable") and self._motor_write(False):
                time.sleep(0.05)  # let cflib's param thread send it before the socket closes
            for lc in self._log_configs:  # the drone would keep streaming them to whoever connects next
                try:
                    lc.stop()
                except Exception:
                    pass
            self._safe_close_link()
        self.monitor.link_state = LinkState.DISCONNECTED

    # ---- flight --------------------------------------------------------------------------------------
    @property
    def usable(self) -> bool:
        return self.monitor.link_state in (LinkState.UP, LinkState.DEAD) and self.cf.link is not None

    def _set_mode(self, mode: FlightMode, after_s: Optional[float] = None, then: Optional[FlightMode] = None):
        """Set the flight mode; optionally switch to `then` after `after_s` unless the mode changed meanwhile."""
        self.mode = mode
        if self._mode_job:
            self._mode_job.cancel()
            self._mode_job = None
        if after_s is not None:
            def advance(expected=mode):
                with self._lock:
                    if self.mode is expected:
                        self.mode = then
            self._mode_job = self.sched.call_later(after_s, advance)

    def _hand_back_to_hl(self):
        # Streamed setpoints outrank the high-level commander until notify-setpoint-stop (crtp.md Commands).
        if self.mode in (FlightMode.STREAMING,):
            self.cf.commander.send_notify_setpoint_stop()
        self._setpoint = None

    def takeoff(self, height_m: float, duration_s: float) -> bool:
        if not (_finite((height_m, duration_s)) and height_m > 0 and duration_s > 0):
            self._emit(EventKind.COMMAND_FAILED, f"takeoff refused: height {height_m!r} m, duration {duration_s!r} s")
            return False
        with self._lock:
            if not self.usable:
                self._emit(EventKind.COMMAND_FAILED, f"takeoff refused: link {self.monitor.link_state.value}")
                return False
            self._hand_back_to_hl()
            self.cf.high_level_commander.takeoff(float(height_m), float(duration_s))
            self._set_mode(FlightMode.TAKEOFF, duration_s, FlightMode.HOVER)
        return True

    def land(self, duration_s: float, height_m: float = 0.0) -> bool:
        if not (_finite((height_m, duration_s)) and duration_s > 0):
            self._emit(EventKind.COMMAND_FAILED, f"land refused: duration {duration_s!r} s")
            return False
        with self._lock:
            if not self.usable:
                self._emit(EventKind.COMMAND_FAILED, f"land refused: link {self.monitor.link_state.value}")
                return False
            self._hand_back_to_hl()
            self.cf.high_level_commander.land(float(height_m), float(duration_s))
            self._set_mode(FlightMode.LANDING, duration_s, FlightMode.IDLE)
        return True

    def go_to(self, position_m: Sequence[float], yaw_deg: float, duration_s: float) -> bool:
        """High-level go_to (absolute, world frame)."""
        if not (_finite(tuple(position_m) + (yaw_deg, duration_s)) and duration_s > 0):
            return False
        with self._lock:
            if not self.usable:
                return False
            self._hand_back_to_hl()
            x, y, z = position_m
            self.cf.high_level_commander.go_to(x, y, z, math.radians(yaw_deg), float(duration_s))
            self._set_mode(FlightMode.HOVER)
        return True

    def send_setpoint(self, position_m, velocity_mps=None, acceleration_mps2=None, yaw_deg=0.0,
                      mode=SetpointMode.POSITION) -> bool:
        try:
            mode = SetpointMode.parse(mode)
            p = tuple(float(v) for v in position_m)
            v = tuple(float(x) for x in (velocity_mps if velocity_mps is not None else (0, 0, 0)))
            a = tuple(float(x) for x in (acceleration_mps2 if acceleration_mps2 is not None else (0, 0, 0)))
            yaw = float(yaw_deg)
        except (TypeError, ValueError) as exc:
            self._emit(EventKind.COMMAND_FAILED, f"setpoint refused: {exc}")
            return False
        if len(p) != 3 or len(v) != 3 or len(a) != 3 or not _finite(p + v + a + (yaw,)):
            self._emit(EventKind.COMMAND_FAILED, f"setpoint refused: non-finite or malformed {p} {v} {a} {yaw}")
            return False
        if mode is SetpointMode.FULL_STATE and max(abs(x) for x in v + a) > 32.0:
            # send_full_state_setpoint packs mm/s and mm/s² as int16: beyond ±32.767 it would wrap.
            self._emit(EventKind.COMMAND_FAILED, f"setpoint refused: velocity/acceleration beyond int16 mm range")
            return False
        with self._lock:
            if self.mode in (FlightMode.STOPPED, FlightMode.LANDING, FlightMode.IDLE) or not self.usable:
                return False  # a landing, landed or stopped drone ignores streams until the next takeoff
            now = self.clock()
            self._setpoint = (mode, p, v, a, yaw)
            self._setpoint_rx_s = now
            if self.mode is not FlightMode.STREAMING:
                self._set_mode(FlightMode.STREAMING)
                self._hold_since_s = None
            self._send_current_setpoint(now)
            self.counters["setpoints"] += 1
        return True

    def _send_current_setpoint(self, now):
        mode, p, v, a, yaw = self._setpoint
        if mode is SetpointMode.FULL_STATE:
            h = math.radians(yaw) / 2.0
            self.cf.commander.send_full_state_setpoint(p, v, a, (0.0, 0.0, math.sin(h), math.cos(h)), 0.0, 0.0, 0.0)
        else:
            self.cf.commander.send_position_setpoint(p[0], p[1], p[2], yaw)
        self._setpoint_tx_s = now

    def send_extpose(self, position_m, quaternion) -> bool:
        try:
            p = tuple(float(v) for v in position_m)
            q = tuple(float(v) for v in quaternion)
        except (TypeError, ValueError):
            return False
        if len(p) != 3 or len(q) != 4 or not _finite(p + q):
            self.counters["extpos_dropped"] += 1
            return False
        n = math.sqrt(sum(x * x for x in q))
        if abs(n - 1.0) > 0.05:
            self.counters["extpos_dropped"] += 1
            return False
        q = tuple(x / n for x in q)
        now = self.clock()
        with self._lock:
            self._extpos_rx_s = now
            # Forward at most extpos_rate_hz on average: a token bucket (2 tokens) lets a jittery mocap at the
            # same rate through at once, and holds a faster one back; a held pose goes out on the next tick.
            if self._extpos_token(now):
                self._extpos_pending = None
                return self._send_extpose(now, p, q)
            self._extpos_pending = (p, q)
        return True

    def _extpos_token(self, now) -> bool:
        rate = self.settings.extpos_rate_hz
        if self._extpos_tokens_t is None:
            self._extpos_tokens, self._extpos_tokens_t = 2.0, now
        self._extpos_tokens = min(2.0, self._extpos_tokens + (now - self._extpos_tokens_t) * rate)
        self._extpos_tokens_t = now
        if self._extpos_tokens >= 1.0:
            self._extpos_tokens -= 1.0
            return True
        return False

    def _send_extpose(self, now, p, q) -> bool:
        if not self.usable:
            return False
        self.cf.extpos.send_extpose(p[0], p[1], p[2], q[0], q[1], q[2], q[3])
        self._extpos_tx_s = now
        self.counters["extpos"] += 1
        return True

    def emergency_stop(self) -> None:
        with self._lock:
            self._cancel_vibration()
            self._setpoint = None
            self._set_mode(FlightMode.STOPPED)
            if self.cf.link is not None:
                try:
                    # Supervisor e-stop (CRTP 12; cflib falls back to the localization port on older firmware),
                    # then the stop setpoint and HL stop in case the firmware ignores the supervisor port.
                    self.cf.supervisor.send_emergency_stop()
                    self.cf.commander.send_stop_setpoint()
                    self.cf.high_level_commander.stop()
                except Exception as exc:
                    log.warning("%s: emergency stop send failed: %s", self.name, exc)
        self._emit(EventKind.EMERGENCY_STOP, "motors stopped on request")
        if self.vibration_mode not in ("off", "unavailable") and self.usable:
            self.sched.call_later(0.0, self._motor_write, False)
            self.vibration_mode = "off"

    # ---- the scheduler tick (100 Hz, scheduler thread) ------------------------------------------------
    def tick(self, now: float):
        self._emit_all(self.monitor.check(now))
        s = self.settings
        with self._lock:
            if self._extpos_pending is not None and self._extpos_token(now):
                p, q = self._extpos_pending
                self._extpos_pending = None
                self._send_extpose(now, p, q)
            if self.mode is FlightMode.STREAMING and self._setpoint is not None:
                if now - self._setpoint_rx_s > s.setpoint_timeout_s:
                    self._hold(now)
                elif now - self._setpoint_tx_s >= 0.9 / s.setpoint_rate_hz and self.usable:
                    self._send_current_setpoint(now)
                    self.counters["keepalive"] += 1
            elif self.mode is FlightMode.HOLD and now - self._hold_since_s > s.hold_land_timeout_s:
                self._emit(EventKind.AUTO_LAND, f"no setpoint for {s.hold_land_timeout_s:.1f} s in hold: landing")
                if not self.land(s.land_duration_s):
                    self._set_mode(FlightMode.IDLE)  # nothing more the host can do; do not retry every tick

    def _hold(self, now):
        """No setpoint for setpoint_timeout_s: give control back to the HL commander, hovering at the last
        setpoint (not at the takeoff target, which is what notify-setpoint-stop alone would leave)."""
        mode, p, v, a, yaw = self._setpoint
        age = now - self._setpoint_rx_s
        self.cf.commander.send_notify_setpoint_stop()
        self.cf.high_level_commander.go_to(p[0], p[1], p[2], math.radians(yaw), HL_HOLD_GOTO_S)
        self._setpoint = None
        self._set_mode(FlightMode.HOLD)
        self._hold_since_s = now
        self._emit(EventKind.SETPOINT_TIMEOUT, f"no setpoint for {age:.2f} s: holding at "
                                               f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m")

    # ---- vibration -----------------------------------------------------------------------------------
    def _cancel_vibration(self):
        self._vib_gen += 1
        for j in self._vib_jobs:
            j.cancel()
        self._vib_jobs = []

    def set_vibration(self, on: bool, freq_hz: float = 0.0, duration_s: float = 0.0) -> str:
        """Switch the vibromotor (specs/haptics.md "The actuator"), by the interface found at connect:
        modified firmware: vibro.freq = freq_hz (vibration_modified_min_hz..max_hz), one write, returns
        "modified"; stock: firmware tone (sound.effect=12, sound.freq) at freq_hz >=
        vibration_min_firmware_hz ("firmware"), below that a host-side gate switches the effect on and off
        at freq_hz, 50 % duty ("gated"). duration_s > 0: switched off after it (0: until the next command)."""
        s = self.settings
        if not self.usable:
            return "unavailable"
        if self.vibration_actuator not in ("modified", "stock"):
            self.vibration_mode = "unavailable"
            self._emit(EventKind.COMMAND_FAILED, "vibration: no vibromotor interface (vibro.freq or "
                                                 "sound.effect/sound.freq) in the param TOC")
            return "unavailable"
        try:
            freq_hz, duration_s = float(freq_hz), float(duration_s)
        except (TypeError, ValueError):
            return "refused"
        if not _finite((freq_hz, duration_s)) or duration_s < 0 or (on and freq_hz <= 0):
            self._emit(EventKind.COMMAND_FAILED, f"vibration refused: freq {freq_hz!r} Hz, duration {duration_s!r} s")
            return "refused"
        now = self.clock()
        with self._lock:
            self._cancel_vibration()
            gen = self._vib_gen
            if not on:
                self._edge(gen, False, 0.0)
                self.vibration_mode = "off"
                return "off"
            if self.vibration_actuator == "modified":
                lo, hi = s.vibration_modified_min_hz, s.vibration_modified_max_hz
                if not lo <= freq_hz <= hi:
                    self._emit(EventKind.COMMAND_FAILED, f"vibration refused: {freq_hz:g} Hz outside the modified "
                                                         f"firmware's {lo:g}..{hi:g} Hz")
                    return "refused"
                self.vibration_mode = "modified"
                self._edge(gen, True, freq_hz)
                if duration_s > 0:
                    self._vib_jobs.append(self.sched.call_at(now + duration_s, self._edge, gen, False, 0.0))
                return "modified"
            if freq_hz >= s.vibration_min_firmware_hz:
                if freq_hz > 65535:
                    return "refused"
                self._set_param_async("sound.freq", int(round(freq_hz)))
                self._edge(gen, True, freq_hz)
                if duration_s > 0:
                    self._vib_jobs.append(self.sched.call_at(now + duration_s, self._edge, gen, False, 0.0))
                self.vibration_mode = "firmware"
                return "firmware"
            self._set_param_async("sound.freq", int(s.vibration_gate_carrier_hz))
            plan = GatePlan(now, freq_hz, duration_s)
            self.vibration_mode = "gated"
            self.vibration_freq_hz = freq_hz
            self._schedule_gate(gen, plan, 0)
            return "gated"

    def _schedule_gate(self, gen, plan: GatePlan, k: int):
        e = plan.edge(k)
        if e is None:
            return
        t, on = e

        def fire():
            with self._lock:
                if gen != self._vib_gen:
                    return
                self._edge(gen, on, plan.freq_hz if on else 0.0)
                self._schedule_gate(gen, plan, k + 1)
                if not on and plan.edge(k + 1) is None:
                    self.vibration_mode = "off"
        # Schedule only the next edge: a later command cancels by generation; times stay t0 + k/2f (no drift).
        self._vib_jobs = [j for j in self._vib_jobs if not j.cancelled][-4:]
        self._vib_jobs.append(self.sched.call_at(t, fire))

    def _motor_write(self, on: bool, freq_hz: float = 0.0) -> bool:
        """One fire-and-forget param write that switches the motor: vibro.freq (modified firmware, 0 = off)
        or sound.effect (stock; the frequency is sound.freq, written before)."""
        if self.vibration_actuator == "modified":
            return self._set_param_async(VIBRO_FREQ_PARAM, float(freq_hz) if on else 0.0)
        if self.vibration_actuator == "stock":
            return self._set_param_async("sound.effect", self.settings.vibration_effect if on else 0)
        return False

    def _edge(self, gen, on: bool, freq_hz: float):
        if gen != self._vib_gen:
            return
        t = self.clock()  # before the write: cflib's param thread may send it before this thread resumes
        if self._motor_write(on, freq_hz):
            self.vibration_sent.append((t, on, freq_hz))
        self.vibration_freq_hz = freq_hz if on else 0.0
        if not on and self.vibration_mode in ("firmware", "modified"):
            self.vibration_mode = "off"

    # ---- state ---------------------------------------------------------------------------------------
    def pose(self) -> Optional[DronePose]:
        return self._pose

    def health(self) -> DroneHealth:
        now = self.clock()
        m = self.monitor
        return DroneHealth(
            name=self.name, link_state=m.link_state, last_packet_age_s=m.packet_age_s(now),
            battery_v=m.battery_v, battery_state=BatteryState(m.battery_state), pm_state=m.pm_state,
            supervisor_info=m.supervisor_info, flight_mode=self.mode,
            setpoint_age_s=None if self._setpoint_rx_s is None else now - self._setpoint_rx_s,
            extpos_age_s=None if self._extpos_rx_s is None else now - self._extpos_rx_s,
            vibration_mode=self.vibration_mode, vibration_freq_hz=self.vibration_freq_hz,
            last_event=self._last_event, vibration_actuator=self.vibration_actuator)


_CF_CLASS = None


def _crazyflie_class():
    """cflib's Crazyflie with link errors handled off the thread that reports them (built once, lazily: cflib
    is imported only when a drone is made).

    cflib calls the link-error callback from wherever the error shows: its receive thread, or the thread
    whose ``send_packet`` failed, which still holds the Crazyflie's ``_send_lock`` (UdpDriver.send_packet on
    a closed socket). The callback then runs the ``disconnected`` callbacks, and ``link_statistics.stop``
    joins cflib's latency thread, which may be waiting for that very lock: the sender deadlocks, and with
    it whatever it held (our streaming thread, so every other drone's setpoints stopped and their
    supervisors locked: seen in tests/unit/test_driver_faults.py when a drone died mid-stream). Here every
    link error is queued to one worker thread per Crazyflie that runs cflib's handler after the reporting
    thread has let go; the errors are handled one after the other (the first one in CONNECTED state is the
    connection_lost, later ones find the link already down), and the worker ends when the queue is idle."""
    global _CF_CLASS
    if _CF_CLASS is None:
        from cflib.crazyflie import Crazyflie

        class DeferredLinkErrorCrazyflie(Crazyflie):
            def __init__(self, *args, **kwargs):
                self._link_errors = []          # reported, not yet handled; [0] is being handled
                self._link_errors_lock = threading.Lock()
                super().__init__(*args, **kwargs)

            def _link_error_cb(self, errmsg):
                with self._link_errors_lock:
                    self._link_errors.append(errmsg)
                    if len(self._link_errors) > 1:
                        return  # the worker is running and will take it
                threading.Thread(target=self._drain_link_errors, name="cf-link-error", daemon=True).start()

            def _drain_link_errors(self):
                while True:
                    with self._link_errors_lock:
                        if not self._link_errors:
                            return
                        errmsg = self._link_errors[0]
                    try:
                        Crazyflie._link_error_cb(self, errmsg)
                    except Exception:
                        log.exception("cflib's link-error handler failed")
                    with self._link_errors_lock:
                        self._link_errors.pop(0)

        _CF_CLASS = DeferredLinkErrorCrazyflie
    return _CF_CLASS


class _Factory:
    """cflib Swarm factory handing out our already-built drones (Swarm(uris, factory=...), STYLE.md)."""

    def __init__(self, by_uri):
        self.by_uri = by_uri

    def construct(self, uri):
        return self.by_uri[uri]


class CflibSwarm(DroneSwarm):
    """Every drone of a SwarmConfig, one cflib link each; events go to listeners and to `events` (a queue)."""

    def __init__(self, config: SwarmConfig, settings: DriverSettings = DriverSettings(),
                 clock: Callable[[], float] = time.monotonic):
        init_cflib()
        self.config, self.settings, self.clock = config, settings, clock
        self.events: "queue.Queue[HealthEvent]" = queue.Queue(maxsize=10000)
        self._listeners: List[Callable] = []
        self.sched = SchedulerThread(clock)
        self.drones: Dict[str, CflibDrone] = {
            c.name: CflibDrone(c, settings, self.sched, self._dispatch, clock) for c in config.crazyflies}
        self.connect_time_s = None
        self._tick = self.sched.every(1.0 / max(settings.setpoint_rate_hz, settings.extpos_rate_hz,
                                                1.0 / settings.watchdog_period_s), self._tick_all)

    def add_listener(self, listener):
        self._listeners.append(listener)

    def _dispatch(self, ev: HealthEvent):
        (log.info if ev.severity == "info" else log.warning)("%s", ev)
        try:
            self.events.put_nowait(ev)
        except queue.Full:
            pass
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:
                log.exception("swarm event listener failed on %s", ev)

    def _tick_all(self):
        now = self.clock()
        for d in self.drones.values():
            try:
                d.tick(now)
            except Exception:  # one drone's trouble must not stop the others' keep-alive
                log.exception("%s: tick failed", d.name)

    def connect(self) -> Dict[str, bool]:
        """Connect all drones in parallel through cflib's Swarm; bounded by connect+params timeouts."""
        from cflib.crazyflie.swarm import Swarm
        by_uri = {d.uri: d for d in self.drones.values()}
        result = {}
        t0 = self.clock()

        def one(drone):
            result[drone.name] = drone.connect()
        Swarm(list(by_uri), factory=_Factory(by_uri)).parallel(one)
        self.connect_time_s = self.clock() - t0
        return {n: result.get(n, False) for n in self.drones}

    def reconnect(self, states=(LinkState.FAILED, LinkState.LOST)) -> Dict[str, bool]:
        """Try again, in parallel, the drones whose link is in `states` (cflib never reconnects by itself)."""
        todo = [d for d in self.drones.values() if d.monitor.link_state in states]
        result = {}

        def one(d):
            result[d.name] = d.connect()
        threads = [threading.Thread(target=one, args=(d,), daemon=True) for d in todo]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return result

    def wait_for_pose(self, timeout_s: float = 5.0, names=None) -> bool:
        """True once every selected drone has logged a pose (bounded wait)."""
        deadline = self.clock() + timeout_s
        names = self._select(names)
        while self.clock() < deadline:
            if all(self.drones[n].pose() is not None for n in names):
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        self._tick.cancel()
        threads = [threading.Thread(target=d.close, daemon=True) for d in self.drones.values()]
        for t in threads:
            t.start()
        for t in threads:
            t.join(5.0)
        self.sched.stop()
