"""CflibDrone: one Crazyflie over cflib (docs/driver.md "The driver"), radio:// or udp://.

Built on cflib 0.1.34's own classes: Crazyflie (with its TocCache), Commander (streamed position /
full-state setpoints, notify-setpoint-stop), HighLevelCommander (takeoff, land, go_to, stop), Extpos (mocap
poses), Param, Log/LogConfig and Supervisor (emergency stop). Written by hand only what cflib lacks: timeouts
on every wait (SyncCrazyflie.open_link and Param waits have none or 60 s), a link watchdog (cflib never
notices a hung UDP peer), the setpoint keep-alive and timeout, which streams may take a landing drone back
(docs/driver.md "Taking a drone back from its land"), the extpos rate limit, and the vibromotor (vibration.py).

Threads: cflib's receive thread runs the log/param/link callbacks; they only record data and emit events
(Param.set_value is never called from them). The swarm's scheduler thread calls ``tick`` at 100 Hz
(setpoint keep-alive, extpos flush, watchdogs) and runs the vibration gate edges. The Crazyflie comes from
a factory (crazyflie.py) and time from ``clock``: tests/unit/test_driver_logic.py drives all of it with a
fake link and a stepped clock.
"""
import logging
import math
import threading
import time
from typing import Callable, Optional, Sequence

from dandelion.core.setpoint import SetpointMode
from dandelion.drivers import hl_checks
from dandelion.compressed_quaternion import decompress_quaternion
from dandelion.drivers.base import (LINK_OPEN, BatteryState, CommandResult, DroneLink, DronePose, FlightMode,
                                    HealthEvent, HealthEventKind, HealthSnapshot, LinkState)
from dandelion.drivers.config import CrazyflieConfig, DriverSettings
from dandelion.drivers.crazyflie import CrazyflieFactory
from dandelion.drivers.health import HealthMonitor
from dandelion.drivers.vibration import VibrationMode, Vibromotor

log = logging.getLogger(__name__)

POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")
QUAT_VARS = ("stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz", "stateEstimate.qw")
STATUS_VARS = ("pm.vbat", "pm.state", "supervisor.info")
HL_HOLD_GOTO_S = 1.0        # go_to duration used to hold at the last setpoint (HOLD)
EXTPOS_BUCKET = 2.0         # extpos token bucket size: a jittery mocap at the rate passes at once
FULL_STATE_LIMIT = 32.0     # m/s, m/s²: cflib packs mm/s and mm/s² as int16


def _toc_has(toc, name: str) -> bool:
    """Whether a cflib Toc holds group.name (Toc.get_element_by_complete_name logs a warning when not)."""
    group, _, var = name.partition(".")
    return toc is not None and var in toc.toc.get(group, {})


def _finite(values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class CflibDrone(DroneLink):
    """One Crazyflie over cflib. Thread-safe; no public method raises because of the link or its input.
    ``factory.construct(uri)`` makes the Crazyflie (default: CrazyflieFactory with settings.toc_cache_dir)."""

    def __init__(self, cfg: CrazyflieConfig, settings: DriverSettings, scheduler,
                 emit: Callable[[HealthEvent], None], clock: Callable[[], float] = time.monotonic, factory=None):
        self.cfg, self.settings, self.sched, self._emit_cb, self.clock = cfg, settings, scheduler, emit, clock
        self.name, self.uri = cfg.name, cfg.uri
        factory = factory if factory is not None else CrazyflieFactory(settings.toc_cache_dir)
        self.cf = factory.construct(self.uri)
        self.monitor = HealthMonitor(settings.link_timeout_s, settings.battery_low_v, settings.battery_critical_v)
        self._lock = threading.RLock()
        self._upload_lock = threading.Lock()
        self.group_mask = 0                # the HL commander's group mask this driver set (firmware boots with 0)
        self._trajectories = {}            # trajectory id -> ((first piece, end piece), duration_s), this link
        self._connected_ev = threading.Event()
        self._fully_ev = threading.Event()
        self._failed_msg: Optional[str] = None
        self.mode = FlightMode.IDLE
        self._mode_job = None
        self._setpoint = None              # (kind, args) of the latest streamed setpoint
        self._setpoint_rx_s = None         # when the latest setpoint was given to us
        self._setpoint_tx_s = None         # when a setpoint last left for the drone
        self._hold_since_s = None
        self._land_rx_s = None             # when the latest land was given to us
        self._land_final = None            # why the running land may not be taken back (None: it may)
        self.stream_refusal = ""           # why the latest refused setpoint was refused (for the node's log)
        self._extpos_pending = None
        self._extpos_tx_s = None
        self._extpos_rx_s = None
        self._extpos_tokens, self._extpos_tokens_t = EXTPOS_BUCKET, None
        self._pose: Optional[DronePose] = None
        self._pose_quat = (0.0, 0.0, 0.0, 1.0)
        self._params_ok = set()
        self._log_configs = []
        self._last_event = ""
        self.vibration = Vibromotor(settings, scheduler, clock, self._set_param_async, self._emit)
        self.counters = {"setpoints": 0, "keepalive": 0, "extpos": 0, "extpos_dropped": 0, "param_writes": 0}
        self.cf.connected.add_callback(self._on_connected)
        self.cf.fully_connected.add_callback(self._on_fully_connected)
        self.cf.connection_failed.add_callback(self._on_connection_failed)
        self.cf.connection_lost.add_callback(self._on_connection_lost)
        self.cf.packet_received.add_callback(self._on_packet)

    # ---- events ---------------------------------------------------------------------------------------
    def _emit(self, kind: HealthEventKind, message: str):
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
        if self.monitor.link_state in LINK_OPEN:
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
        if any(k is HealthEventKind.BATTERY_CRITICAL for k, _ in changes) and self.settings.land_on_battery_critical:
            # Not from this (cflib) thread: land from the scheduler thread.
            self.sched.call_later(0.0, self._battery_land)

    def _battery_land(self, deferred=False):
        defer_s = self.settings.battery_land_defer_s
        if self.mode is FlightMode.STREAMING and defer_s > 0 and not deferred:
            # Whoever streams (the swarm node) flies it out of the hand's column before its land; the driver's
            # straight-down land is the fallback if no land has come by then.
            log.warning("%s: battery critical: streamed, so its streamer has %.1f s to land it, then the driver "
                        "does", self.name, defer_s)
            self.sched.call_later(defer_s, self._battery_land, True)
            return
        if self.mode in (FlightMode.TAKEOFF, FlightMode.HOVER, FlightMode.STREAMING, FlightMode.HOLD):
            self._emit(HealthEventKind.AUTO_LAND, "battery critical: landing")
            self._land(self.settings.land_duration_s, final="the driver lands it: battery critical")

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
            self._emit(HealthEventKind.CONNECT_FAILED, f"{self.uri}: {why}")
            return False
        self.monitor.link_up(self.clock())
        # Kalman (extpos is fused only by the Kalman estimator) and the high-level commander (crtp.md).
        for name, value in (("stabilizer.estimator", s.estimator), ("commander.enHighLevel", 1)):
            self.set_param_confirmed(name, value, s.param_set_timeout_s)
        self._start_logs()
        # A known group mask (the firmware keeps its own across a host restart) and no trajectory known: the
        # memory may hold anything after a reconnect, so start_trajectory needs a fresh upload.
        with self._lock:
            self.cf.high_level_commander.set_group_mask(0)
            self.group_mask = 0
            self._trajectories = {}
        self.connect_time_s = self.clock() - t0
        why = self.vibration.pick(self.has_param) + self._shape_vibration()
        self._emit(HealthEventKind.CONNECTED, f"{self.uri} in {self.connect_time_s * 1e3:.0f} ms; vibromotor: {why}")
        return True

    def _shape_vibration(self) -> str:
        """On the modified firmware, its onset overdrive and offset brake (vibro.kick / vibro.brake, ms) from the
        settings, confirmed; the stock firmware cannot shape the drive. Returns what was set, for the log."""
        shaping = self.vibration.shaping()
        if not shaping:
            return ""
        done = []
        for name, ms in shaping:
            if not self.has_param(name):
                done.append(f"{name} not in the TOC")
            elif self.set_param_confirmed(name, ms, self.settings.param_set_timeout_s):
                done.append(f"{name}={ms} ms")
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
            self._emit(HealthEventKind.COMMAND_FAILED, f"param {name} not in the drone's TOC")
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
            self._emit(HealthEventKind.COMMAND_FAILED, f"param {name}={value}: no echo within {timeout_s:.1f} s")
        except Exception as exc:
            self._emit(HealthEventKind.COMMAND_FAILED, f"param {name}={value}: {exc}")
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
            self._emit(HealthEventKind.COMMAND_FAILED, f"param {name}={value}: {exc}")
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
            self._emit(HealthEventKind.COMMAND_FAILED, f"no pose log: {POSE_VARS} not all in the log TOC")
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
                self._emit(HealthEventKind.COMMAND_FAILED, f"log block {lc.name}: {exc}")

    def close(self) -> None:
        with self._lock:
            self.vibration.cancel()
            self._setpoint = None
            if self._mode_job:
                self._mode_job.cancel()
        if self.monitor.link_state in LINK_OPEN and self.cf.link is not None:
            if self.vibration.running and self.vibration.write_motor(False):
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
        return self.monitor.link_state in LINK_OPEN and self.cf.link is not None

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

    # ---- the high-level commander (takeoff, land, go_to, trajectories, group mask) ----------------------
    def in_group(self, group_mask: int) -> bool:
        """Whether a command sent with group_mask reaches this drone's HL commander (firmware rule: mask 0, or a
        bit shared with the drone's own group mask, which the driver sets and so knows)."""
        return group_mask == 0 or bool(group_mask & self.group_mask)

    def _refuse(self, what: str, why: str) -> CommandResult:
        msg = f"{what} refused: {why}"
        self._emit(HealthEventKind.COMMAND_FAILED, msg)
        return CommandResult(False, msg)

    def _hl_check(self, what: str, why: str, group_mask: int, need_flying: bool = False):
        """None when the HL command may go out, else the CommandResult to return (refused, or ignored: not in
        the group). Call with self._lock held."""
        why = why or hl_checks.group_mask_problem(group_mask)
        if why:
            return self._refuse(what, why)
        if not self.usable:
            return self._refuse(what, f"link {self.monitor.link_state.value}")
        if not self.in_group(group_mask):
            return CommandResult(True, ignored=True, message=f"{what}: not in groupMask {group_mask:#04x} (group mask "
                                       f"{self.group_mask:#04x}): ignored, as the firmware does")
        if need_flying and self.mode in (FlightMode.IDLE, FlightMode.STOPPED):
            return self._refuse(what, f"the drone is {self.mode.value}: take off first")
        return None

    def takeoff(self, height_m: float, duration_s: float, yaw_deg: Optional[float] = None,
                group_mask: int = 0) -> CommandResult:
        return self._vertical("takeoff", hl_checks.takeoff_problem(height_m, duration_s, yaw_deg), height_m,
                              duration_s, yaw_deg, group_mask, FlightMode.TAKEOFF, FlightMode.HOVER)

    def land(self, duration_s: float, height_m: float = 0.0, yaw_deg: Optional[float] = None,
             group_mask: int = 0, retakable: bool = False) -> CommandResult:
        """retakable: a setpoint issued more than land_take_back_margin_s after this land takes the drone back
        (send_setpoint's issued_s); otherwise the land is final, as the driver's own lands always are."""
        return self._land(duration_s, height_m, yaw_deg, group_mask,
                          final=None if retakable else "its land was sent as final (not retakable)")

    def _land(self, duration_s, height_m=0.0, yaw_deg=None, group_mask=0, final: Optional[str] = None):
        return self._vertical("land", hl_checks.land_problem(height_m, duration_s, yaw_deg), height_m,
                              duration_s, yaw_deg, group_mask, FlightMode.LANDING, FlightMode.IDLE, final)

    def _vertical(self, what: str, why: str, height_m: float, duration_s: float, yaw_deg: Optional[float],
                  group_mask: int, during: FlightMode, after: FlightMode, final: Optional[str] = None
                  ) -> CommandResult:
        """Takeoff and land share one shape: to a height in a time, yaw optional, then a mode until it ends.
        A land notes when it was given (the take-back rule's reference) and whether it is final: a final land
        stays final when a retakable one follows it (a battery land is not undone by a later land request), and
        a land of an idle or stopped drone is final (a stream must not start a drone on the ground)."""
        with self._lock:
            done = self._hl_check(what, why, group_mask)
            if done is not None:
                return done
            if during is FlightMode.LANDING:
                if self.mode in (FlightMode.IDLE, FlightMode.STOPPED):
                    final = f"it was {self.mode.value} when the land came: take off first"   # nothing to take back
                if not (self.mode is FlightMode.LANDING and self._land_final is not None):
                    self._land_final = final
                self._land_rx_s = self.clock()
            self._hand_back_to_hl()
            yaw = None if yaw_deg is None else math.radians(yaw_deg)
            send = getattr(self.cf.high_level_commander, what)
            send(float(height_m), float(duration_s), group_mask, yaw)
            self._set_mode(during, duration_s, after)
        return CommandResult(True, f"{what} to {height_m:.2f} m in {duration_s:.1f} s")

    def go_to(self, position_m: Sequence[float], yaw_deg: float, duration_s: float, relative: bool = False,
              group_mask: int = 0) -> CommandResult:
        """High-level go_to: to position_m (world frame), or by it from the current setpoint when relative."""
        with self._lock:
            done = self._hl_check("go_to", hl_checks.go_to_problem(position_m, yaw_deg, duration_s), group_mask,
                                  need_flying=True)
            if done is not None:
                return done
            self._hand_back_to_hl()
            x, y, z = (float(v) for v in position_m)
            self.cf.high_level_commander.go_to(x, y, z, math.radians(yaw_deg), float(duration_s), bool(relative),
                                               False, group_mask)
            self._set_mode(FlightMode.HOVER)
        return CommandResult(True, f"go_to {'by' if relative else 'to'} ({x:.2f}, {y:.2f}, {z:.2f}) m, "
                                   f"yaw {yaw_deg:.0f} deg in {duration_s:.1f} s")

    def set_group_mask(self, group_mask: int) -> CommandResult:
        with self._lock:
            why = hl_checks.group_mask_problem(group_mask)
            if why:
                return self._refuse("set_group_mask", why)
            if not self.usable:
                return self._refuse("set_group_mask", f"link {self.monitor.link_state.value}")
            self.cf.high_level_commander.set_group_mask(group_mask)
            self.group_mask = group_mask
        return CommandResult(True, f"group mask {group_mask:#04x}")

    def notify_setpoints_stop(self, remain_valid_ms: int = 0, group_mask: int = 0) -> CommandResult:
        """Streamed setpoints end here: the HL commander takes over (hovering at its last target)."""
        with self._lock:
            why = "" if isinstance(remain_valid_ms, int) and 0 <= remain_valid_ms < 2 ** 32 else \
                f"remainValidMillisecs {remain_valid_ms!r}: must be 0..{2 ** 32 - 1}"
            done = self._hl_check("notify_setpoints_stop", why, group_mask)
            if done is not None:
                return done
            self.cf.commander.send_notify_setpoint_stop(int(remain_valid_ms))
            self._setpoint = None
            if self.mode in (FlightMode.STREAMING, FlightMode.HOLD):
                self._set_mode(FlightMode.HOVER)
        return CommandResult(True, "setpoint stream stopped")

    def upload_trajectory(self, trajectory_id: int, piece_offset: int,
                          pieces: Sequence["hl_checks.TrajectoryPiece"]) -> CommandResult:
        """Write poly4d pieces into the trajectory memory from piece index piece_offset (cflib's TrajectoryMemory,
        bounded by trajectory_upload_timeout_s) and define them as trajectory_id (define_trajectory). Definitions
        whose pieces the write overlaps are forgotten. Blocks the caller, never the stream or other drones."""
        what = f"upload_trajectory {trajectory_id}"
        with self._upload_lock:
            mem = self._trajectory_memory()
            if not self.usable:
                return self._refuse(what, f"link {self.monitor.link_state.value}")
            if mem is None:
                return self._refuse(what, "the drone has no trajectory memory in its memory TOC")
            why = hl_checks.upload_problem(trajectory_id, piece_offset, pieces, mem.size)
            if why:
                return self._refuse(what, why)
            from cflib.crazyflie.mem.trajectory_memory import Poly4D
            mem.trajectory = [Poly4D(p.duration_s, *(Poly4D.Poly([float(v) for v in c])
                                                     for c in (p.x, p.y, p.z, p.yaw))) for p in pieces]
            done, result = threading.Event(), []

            def finished(m, addr):
                result.append(True)
                done.set()

            def failed(m, addr):
                result.append(False)
                done.set()
            offset_b = piece_offset * hl_checks.POLY4D_PIECE_BYTES
            t0 = self.clock()
            try:
                mem.write_data(finished, failed, start_addr=offset_b)
            except Exception as exc:
                return self._refuse(what, f"memory write failed: {exc}")
            timeout_s = self.settings.trajectory_upload_timeout_s
            if not done.wait(timeout_s):
                return self._refuse(what, f"memory write not confirmed within {timeout_s:.1f} s")
            if not result[0]:
                return self._refuse(what, "the drone refused the memory write")
            span = (piece_offset, piece_offset + len(pieces))
            with self._lock:
                if not self.usable:
                    return self._refuse(what, f"link {self.monitor.link_state.value}")
                self.cf.high_level_commander.define_trajectory(trajectory_id, offset_b, len(pieces))
                gone = [i for i, t in self._trajectories.items() if i != trajectory_id and hl_checks.overlapping(
                    span, t[0])]
                for i in gone:
                    del self._trajectories[i]
                self._trajectories[trajectory_id] = (span, sum(p.duration_s for p in pieces))
        msg = (f"trajectory {trajectory_id}: {len(pieces)} pieces ({self._trajectories[trajectory_id][1]:.2f} s) "
               f"at piece {piece_offset}, written in {(self.clock() - t0) * 1e3:.0f} ms")
        if gone:
            msg += f"; overwrote trajectories {', '.join(map(str, gone))}"
        return CommandResult(True, msg)

    def start_trajectory(self, trajectory_id: int, timescale: float = 1.0, reversed: bool = False,
                         relative: bool = True, group_mask: int = 0) -> CommandResult:
        """Play an uploaded trajectory (relative: shifted to start at the current setpoint)."""
        what = f"start_trajectory {trajectory_id}"
        with self._lock:
            why = hl_checks.start_problem(trajectory_id, timescale, self._trajectories)
            done = self._hl_check(what, why, group_mask, need_flying=True)
            if done is not None:
                return done
            self._hand_back_to_hl()
            self.cf.high_level_commander.start_trajectory(trajectory_id, float(timescale), bool(relative), False,
                                                          bool(reversed), group_mask)
            self._set_mode(FlightMode.HOVER)
            duration_s = self._trajectories[trajectory_id][1] * timescale
        return CommandResult(True, f"trajectory {trajectory_id} started ({duration_s:.2f} s"
                                   f"{', reversed' if reversed else ''}{', relative' if relative else ''})")

    @property
    def trajectories(self):
        """{trajectory id: ((first piece, end piece), duration_s)} uploaded and defined on this link."""
        return dict(self._trajectories)

    def _trajectory_memory(self):
        from cflib.crazyflie.mem import MemoryElement
        try:
            mems = self.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        except Exception:
            return None
        return mems[0] if mems else None

    def send_setpoint(self, position_m, velocity_m_s=None, acceleration_m_s2=None, yaw_deg=0.0,
                      mode=SetpointMode.POSITION, issued_s: Optional[float] = None) -> bool:
        try:
            mode = SetpointMode.parse(mode)
            p = tuple(float(v) for v in position_m)
            v = tuple(float(x) for x in (velocity_m_s if velocity_m_s is not None else (0, 0, 0)))
            a = tuple(float(x) for x in (acceleration_m_s2 if acceleration_m_s2 is not None else (0, 0, 0)))
            yaw = float(yaw_deg)
        except (TypeError, ValueError) as exc:
            return self._malformed_setpoint(str(exc))
        if len(p) != 3 or len(v) != 3 or len(a) != 3 or not _finite(p + v + a + (yaw,)):
            return self._malformed_setpoint(f"non-finite or malformed {p} {v} {a} {yaw}")
        if mode is SetpointMode.FULL_STATE and max(abs(x) for x in v + a) > FULL_STATE_LIMIT:
            # send_full_state_setpoint packs mm/s and mm/s² as int16: beyond ±32.767 it would wrap.
            return self._malformed_setpoint("velocity/acceleration beyond int16 mm range")
        taken_back = None
        with self._lock:
            now = self.clock()
            why = self._stream_problem(issued_s, now)
            if why:
                self.stream_refusal = why
                return False
            if self.mode is FlightMode.LANDING:
                taken_back = issued_s - self._land_rx_s
            self._setpoint = (mode, p, v, a, yaw)
            self._setpoint_rx_s = now
            if self.mode is not FlightMode.STREAMING:
                self._set_mode(FlightMode.STREAMING)
                self._hold_since_s = None
            self._send_current_setpoint(now)
            self.counters["setpoints"] += 1
        if taken_back is not None:
            self._emit(HealthEventKind.LAND_TAKEN_BACK, f"taken back from its land by a setpoint issued "
                                                        f"{taken_back:.2f} s after the land: streaming to "
                                                        f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m")
        return True

    def _malformed_setpoint(self, why: str) -> bool:
        self.stream_refusal = f"malformed: {why}"
        self._emit(HealthEventKind.COMMAND_FAILED, f"setpoint refused: {why}")
        return False

    def _stream_problem(self, issued_s: Optional[float], now: float) -> str:
        """Why a setpoint may not stream now ("" if it may). Idle and stopped drones take no stream until the
        next takeoff; a landing drone only one issued after its land (a retakable one), which takes it back:
        streamed setpoints override the high-level commander in the firmware. Call with self._lock held."""
        if not self.usable:
            return f"link {self.monitor.link_state.value}"
        if self.mode is FlightMode.IDLE:
            return "idle: take off first"
        if self.mode is FlightMode.STOPPED:
            return "emergency-stopped: take off first"
        if self.mode is not FlightMode.LANDING:
            return ""
        margin = self.settings.land_take_back_margin_s
        if self._land_final is not None:
            return f"landing: {self._land_final}"
        if not isinstance(issued_s, (int, float)) or not math.isfinite(issued_s):
            return "landing: the setpoint carries no issue time, so it cannot take the drone back"
        if issued_s > now + margin:
            return (f"landing: setpoint issued more than land_take_back_margin_s ({margin:g} s) ahead of this "
                    f"host's clock: are the hosts' clocks synchronised?")
        if issued_s <= self._land_rx_s + margin:
            return (f"landing: setpoint issued before its land or within land_take_back_margin_s "
                    f"({margin:g} s) after it")
        return ""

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
            self._extpos_tokens, self._extpos_tokens_t = EXTPOS_BUCKET, now
        self._extpos_tokens = min(EXTPOS_BUCKET, self._extpos_tokens + (now - self._extpos_tokens_t) * rate)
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
            self.vibration.cancel()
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
        self._emit(HealthEventKind.EMERGENCY_STOP, "motors stopped on request")
        if self.vibration.running and self.usable:
            self.vibration.stop_later()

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
                self._emit(HealthEventKind.AUTO_LAND, f"no setpoint for {s.hold_land_timeout_s:.1f} s in hold: landing")
                if not self._land(s.land_duration_s, final="the driver lands it: no setpoint in hold"):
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
        self._emit(HealthEventKind.SETPOINT_TIMEOUT, f"no setpoint for {age:.2f} s: holding at "
                                               f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m")

    # ---- vibration -----------------------------------------------------------------------------------
    def set_vibration(self, on: bool, freq_hz: float = 0.0, duration_s: float = 0.0) -> VibrationMode:
        """Switch the vibromotor (Vibromotor.command); "unavailable" without a usable link."""
        if not self.usable:
            return VibrationMode.UNAVAILABLE
        return self.vibration.command(on, freq_hz, duration_s)

    @property
    def vibration_mode(self) -> VibrationMode:
        return self.vibration.mode

    @property
    def vibration_freq_hz(self) -> float:
        return self.vibration.freq_hz

    @property
    def vibration_actuator(self):
        return self.vibration.actuator

    @property
    def vibration_sent(self):
        """(t_s, on, freq_hz) of every edge sent, for tests/bench."""
        return self.vibration.sent

    # ---- state ---------------------------------------------------------------------------------------
    def pose(self) -> Optional[DronePose]:
        return self._pose

    def health(self) -> HealthSnapshot:
        now = self.clock()
        m = self.monitor
        return HealthSnapshot(
            name=self.name, link_state=m.link_state, last_packet_age_s=m.packet_age_s(now),
            battery_v=m.battery_v, battery_state=BatteryState(m.battery_state), pm_state=m.pm_state,
            supervisor_info=m.supervisor_info, flight_mode=self.mode,
            setpoint_age_s=None if self._setpoint_rx_s is None else now - self._setpoint_rx_s,
            extpos_age_s=None if self._extpos_rx_s is None else now - self._extpos_rx_s,
            vibration_mode=self.vibration.mode.value, vibration_freq_hz=self.vibration.freq_hz,
            last_event=self._last_event, vibration_actuator=self.vibration.actuator.value)


