"""The software Crazyflie swarm: N simulated drones that the real cflib flies over UDP (spec crtp.md).

One process, two threads: a physics thread steps the shared closed-loop model
(``dandelion.core.dynamics.DroneDynamics``, vectorized over the N drones) at ``physics_hz`` (500 Hz by
default) against a monotonic clock — deadline-scheduled on a fixed grid, not chained sleeps, with the
deadline misses counted — and sends the log data that is due; one I/O thread serves every drone's
UDP socket through one selector. Drone k listens on ``base_port + k`` (cf1 on 19850 by default).

Truth out, without CRTP: ``truth()``, ``vibration_edges()``, ``add_edge_listener()``, ``collisions``.
Faults, per drone, at run time: ``set_fault(drone, drop=, latency_s=, hang=)``, ``kill``, ``reboot``,
``set_battery``. Without ``start()`` the server is a plain object driven by ``step(dt_s)`` and
``inject(drone, datagram)`` (time advanced by hand, no sockets): tests run faster than real time.

Frames and units: world frame (x, y, z up), m, m/s, m/s², yaw in degrees; times are monotonic seconds.
"""
from dataclasses import dataclass, field
import heapq
import logging
import math
import os
import random
import selectors
import socket
import threading
import time

import numpy as np

from dandelion.core.dynamics import DroneDynamics, DroneModelParams, G
from . import protocol as P
from .vibromotor import DEFAULT_FELT_THRESHOLD
from .firmware import DroneFirmware, MODE_ACC, MODE_VEL, PM_SHUTDOWN, build_tocs, check_firmware
from .params import PersistentStore

log = logging.getLogger(__name__)

DEFAULT_BASE_PORT = 19850
COLLISION_DISTANCE_M = 0.10
FUSION_TIMEOUT_S = 0.5        # the Kalman filter counts as fused while extpos is newer than this
CONTROL_HZ = 100.0            # commander, estimator and sound timer rate (the firmware's position loop)


@dataclass(frozen=True)
class CollisionEvent:
    time_s: float
    a: str
    b: str
    distance_m: float


@dataclass
class Truth:
    """The true state of every drone at ``time_s`` (monotonic s). Arrays are indexed like ``names``."""
    time_s: float
    names: list
    position: np.ndarray        # (N, 3) m, world
    velocity: np.ndarray        # (N, 3) m/s
    acceleration: np.ndarray    # (N, 3) m/s²
    yaw_deg: np.ndarray         # (N,)
    quaternion: np.ndarray      # (N, 4) x, y, z, w (yaw plus the tilt that makes the acceleration)
    estimate: np.ndarray        # (N, 3) the drone's own position estimate (what it logs)
    motors_on: np.ndarray       # (N,) bool
    vibrating: np.ndarray       # (N,) bool: the vibromotor is driven (buzzer deck sound task or vibro.*)
    vibration_hz: np.ndarray    # (N,) rendered square-wave frequency (0 when off)
    locked: np.ndarray          # (N,) bool
    crashed: np.ndarray         # (N,) bool
    alive: np.ndarray           # (N,) bool: the drone's port is open (not killed)
    vbat: np.ndarray            # (N,) V
    physics_time_s: float = None    # the physics' own time of this state (behind time_s in a host stall)

    def record(self, i: int) -> dict:
        return {k: (getattr(self, k)[i].tolist() if isinstance(getattr(self, k), np.ndarray) else None)
                for k in ("position", "velocity", "acceleration", "yaw_deg", "quaternion", "estimate",
                          "motors_on", "vibrating", "vibration_hz", "locked", "crashed", "alive", "vbat")} | \
            {"name": self.names[i], "time_s": self.time_s}


@dataclass
class _Sensors:
    est_pos: np.ndarray
    est_vel: np.ndarray
    acc: np.ndarray
    roll_deg: float
    pitch_deg: float
    thrust_ratio: float
    var_p: float


@dataclass
class _Link:
    port: int
    sock: socket.socket = None
    client: tuple = None
    drop: float = 0.0
    latency_s: float = 0.0
    hung: bool = False
    dead: bool = False
    rx: int = 0
    tx: int = 0
    dropped: int = 0


@dataclass
class ServerStats:
    ticks: int = 0
    deadline_misses: int = 0
    max_lateness_s: float = 0.0
    lateness_samples: list = field(default_factory=list)


class SimServer:
    """N software Crazyflies. ``drone`` arguments take a name ("cf3") or an id (3 for cf3).

    count / ids: the drones (default ids 1..count, names cf<id>). base_port: first UDP port (0 = any free
    ports); ports: one port per drone instead (e.g. from the URIs in crazyflies.yaml). initial_positions: (N, 3) m, default a line along x spaced 0.5 m. physics_hz: model rate.
    drift_m_per_sqrt_s: random walk of the position estimate when extpos is not fused. seed: randomness.
    firmware: "stock" (Bitcraze's: the vibromotor on the buzzer deck's sound.* params, 10 ms sound tick) or
    "dandelion" (the paper's modified firmware: also vibro.freq / vibro.duty, applied when the write is
    handled; buzzer.py). The class defaults to stock, as a Crazyflie out of the box; sim.launch picks
    dandelion, what the paper flew.
    """

    def __init__(self, count: int = None, *, ids=None, base_port: int = DEFAULT_BASE_PORT, ports=None,
                 host: str = "127.0.0.1", initial_positions=None, physics_hz: float = 500.0,
                 model: DroneModelParams = DroneModelParams(), seed: int = 0,
                 drift_m_per_sqrt_s: float = 0.005, estimate_noise_m: float = 0.001,
                 collision_distance_m: float = COLLISION_DISTANCE_M, crash_on_collision: bool = True,
                 auto_arm: bool = True, sound_tick_s: float = 0.010, extra_log=(), extra_params=(),
                 firmware: str = "stock", persistent_params_path: str = None, clock=time.monotonic,
                 motor_type=None, felt_threshold: float = DEFAULT_FELT_THRESHOLD):
        if ids is None:
            if count is None:
                raise ValueError("SimServer: give count or ids")
            ids = list(range(1, int(count) + 1))
        ids = [int(i) for i in ids]
        if count is not None and int(count) != len(ids):
            raise ValueError(f"SimServer: count={count} but {len(ids)} ids given")
        if not ids or len(set(ids)) != len(ids) or min(ids) < 0:
            raise ValueError(f"SimServer: drone ids must be distinct non-negative integers, got {ids}")
        if not (math.isfinite(physics_hz) and physics_hz >= 100):
            raise ValueError(f"SimServer: physics_hz must be >= 100, got {physics_hz!r}")
        n = len(ids)
        self.ids = ids
        self.names = [f"cf{i}" for i in ids]
        if initial_positions is None:
            initial_positions = [[0.5 * k, 0.0, 0.0] for k in range(n)]
        init = np.asarray(initial_positions, float)
        if init.shape != (n, 3) or not np.all(np.isfinite(init)):
            raise ValueError(f"SimServer: initial_positions must be {n} finite [x, y, z], got shape {init.shape}")
        self.host = host
        self.base_port = int(base_port)
        self.physics_hz = float(physics_hz)
        self.period_s = 1.0 / self.physics_hz
        self.clock = clock
        self.dyn = DroneDynamics(init, model, seed=seed)
        self._rng = np.random.default_rng(seed + 1)
        self._prng = random.Random(seed + 2)
        self.drift = float(drift_m_per_sqrt_s)
        self.est_noise = float(estimate_noise_m)
        self.collision_distance_m = float(collision_distance_m)
        self.crash_on_collision = crash_on_collision
        self.firmware_kind = check_firmware(firmware)
        self.log_toc, self.param_toc, self._param_defaults = build_tocs(extra_log, extra_params, firmware)
        self._auto_arm, self._sound_tick = auto_arm, sound_tick_s
        self.motor_type = motor_type
        self.felt_threshold = float(felt_threshold)
        self._felt = []
        self._felt_listeners = []
        self._speed_listeners = []
        self._pending_felt = []       # made under the lock, handed to listeners outside it
        self._pending_speed = []
        self._lock = threading.RLock()
        self._io_lock = threading.Lock()
        self._t = 0.0                 # sim time (s): the clock when running, stepped by hand otherwise
        self.est_off = np.zeros((n, 3))
        self.var_p = np.full(n, 1e-4)
        # Persistent params (cflib persistent_store) outlive a reboot: one store per drone for the life of
        # the server, also kept in a JSON file when persistent_params_path is given.
        self.persistent = [PersistentStore(name, persistent_params_path) for name in self.names]
        self.fw = [self._new_firmware(k, 0.0) for k in range(n)]
        if ports is not None:
            ports = [int(p) for p in ports]
            if len(ports) != n or len(set(ports)) != n or not all(0 < p < 65536 for p in ports):
                raise ValueError(f"SimServer: ports must be {n} distinct UDP ports, got {ports}")
        else:
            ports = [(self.base_port + k if self.base_port else 0) for k in range(n)]
        self.links = [_Link(port=p) for p in ports]
        self._outbox = [[] for _ in range(n)]
        self._edges = []
        self._edge_listeners = []
        self.collisions = []
        self._in_contact = set()
        self.stats = ServerStats()
        self._delayed = []            # heap of (due, seq, kind, k, data, addr)
        self._seq = 0
        self._calls = []
        self._running = False
        self._threads = []
        self._sel = None
        self._wake_r = self._wake_w = None
        self._tick_count = 0
        self._control_every = max(1, int(round(self.physics_hz / CONTROL_HZ)))
        self._t_control = 0.0
        self._pc = self.dyn.position.copy()
        self._vc = np.zeros((n, 3))
        self._ac = np.zeros((n, 3))
        self._accmask = np.zeros((n, 3), dtype=bool)
        self._motors = np.zeros(n, dtype=bool)
        self._drift_axes = np.array([1.0, 1.0, 0.2])   # z has the barometer/ToF: drifts less

    # ------------------------------------------------------------------ setup
    def _new_firmware(self, k, now):
        fw = DroneFirmware(self.names[k], now, self.log_toc, self.param_toc, self._param_defaults,
                           auto_arm=self._auto_arm, sound_tick_s=self._sound_tick, firmware=self.firmware_kind,
                           motor_type=self.motor_type, felt_threshold=self.felt_threshold,
                           persistent=self.persistent[k])
        fw.sensors = lambda k=k: self._sensors(k)
        fw.yaw_deg = 0.0
        return fw

    def index(self, drone) -> int:
        """The array index of a drone given by name ("cf3"), id (3) or a Truth index via name."""
        if isinstance(drone, str):
            if drone in self.names:
                return self.names.index(drone)
            raise KeyError(f"unknown drone {drone!r} (have {', '.join(self.names)})")
        if isinstance(drone, (int, np.integer)) and int(drone) in self.ids:
            return self.ids.index(int(drone))
        raise KeyError(f"unknown drone {drone!r} (ids {self.ids})")

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def ports(self):
        return [lk.port for lk in self.links]

    @property
    def uris(self):
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return [f"udp://{host}:{lk.port}" for lk in self.links]

    def uri(self, drone) -> str:
        return self.uris[self.index(drone)]

    def now(self) -> float:
        return self.clock() if self._running else self._t

    def _open_socket(self, k):
        lk = self.links[k]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, lk.port))
        except OSError as exc:
            s.close()
            raise OSError(f"sim {self.names[k]}: cannot bind UDP {self.host}:{lk.port}: {exc}") from None
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        lk.port = s.getsockname()[1]
        lk.sock, lk.dead, lk.client = s, False, None
        self._sel.register(s, selectors.EVENT_READ, k)

    def start(self):
        """Bind every drone's port and run the physics and I/O threads (real time)."""
        if self._running:
            return self
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        opened = []
        try:
            for k in range(self.n):
                self._open_socket(k)
                opened.append(k)
        except OSError:
            for k in opened:
                self._close_socket(k)
            self._sel.close()
            self._wake_r.close()
            self._wake_w.close()
            raise
        t0 = self.clock()
        with self._lock:
            shift = t0 - self._t
            self._t = t0
            for fw in self.fw:
                fw.boot_time_s += shift
                fw.buzzer.boot_time_s += shift
        self._running = True
        self._threads = [threading.Thread(target=self._physics_loop, name="sim-physics", daemon=True),
                         threading.Thread(target=self._io_loop, name="sim-io", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def stop(self):
        """Stop the threads and close every port. Safe to call twice."""
        if not self._running:
            return
        self._running = False
        self._wake()
        for t in self._threads:
            t.join(timeout=5)
        self._threads = []
        for k in range(self.n):
            self._close_socket(k)
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _close_socket(self, k):
        lk = self.links[k]
        if lk.sock is not None:
            try:
                self._sel.unregister(lk.sock)
            except (KeyError, ValueError):
                pass
            lk.sock.close()
            lk.sock = None

    def _wake(self):
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _in_io(self, fn):
        """Run fn in the I/O thread (selector changes must not race its select()); wait for it."""
        if not self._running or threading.current_thread() is self._threads[1]:
            return fn()
        done = threading.Event()
        box = {}

        def call():
            try:
                box["r"] = fn()
            except Exception as exc:  # noqa: BLE001 - handed back to the caller
                box["e"] = exc
            done.set()
        with self._io_lock:
            self._calls.append(call)
        self._wake()
        if not done.wait(5):
            raise TimeoutError("sim I/O thread did not respond")
        if "e" in box:
            raise box["e"]
        return box.get("r")

    # ------------------------------------------------------------------ the body
    def _sensors(self, k) -> _Sensors:
        d = self.dyn
        ax, ay, az = d.acceleration[k].tolist()
        yaw = math.radians(self.fw[k].yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        abx, aby = c * ax + s * ay, -s * ax + c * ay
        thrust_ratio = math.sqrt(ax * ax + ay * ay + (az + G) ** 2) / G if d.motors_on[k] else 0.0
        px, py, pz = d.position[k].tolist()
        ox, oy, oz = self.est_off[k].tolist()
        g = self._prng.gauss
        sd = self.est_noise
        est = (px + ox + g(0, sd), py + oy + g(0, sd), pz + oz + g(0, sd)) if sd > 0 else (px + ox, py + oy, pz + oz)
        return _Sensors(est, tuple(d.velocity[k].tolist()), (ax, ay, az), math.degrees(math.atan2(-aby, G)),
                        math.degrees(math.atan2(abx, G)), thrust_ratio, float(self.var_p[k]))

    def _control_tick(self, now, dt):
        """The firmware side at CONTROL_HZ (the firmware's position loop and sound timer rates): every
        drone's commander output, estimator and buzzer. Fills the references the physics holds."""
        d = self.dyn
        self._estimator(now, dt)
        pc, vc, ac, accm = self._pc, self._vc, self._ac, self._accmask
        motors = self._motors
        edges = []
        pos = d.position
        for k, fw in enumerate(self.fw):
            if self.links[k].dead:
                motors[k] = False
                continue
            out = fw.control(now)
            motors[k] = out.motors_on
            if out.motors_on:
                for i in range(3):
                    m = out.mode[i]
                    if m == MODE_ACC:
                        accm[k, i] = True
                        vc[k, i] = 0.0
                        ac[k, i] = out.acc[i]
                    else:
                        accm[k, i] = False
                        ac[k, i] = out.acc[i] if out.acc is not None else 0.0
                        if m == MODE_VEL:
                            pc[k, i] = pos[k, i]
                            vc[k, i] = out.vel[i]
                        else:
                            # The controller tracks its estimate: shift the true reference by the error.
                            pc[k, i] = out.pos[i] - self.est_off[k, i]
                            vc[k, i] = out.vel[i] if out.vel is not None else 0.0
            # Sound is rendered against the real clock when running (the physics grid may lag it).
            fw.sound_tick(self.clock() if self._running else now)
            edges.extend(fw.take_edges())
        self._t_control = now
        return edges

    def _tick(self, now, dt):
        """One physics step at sim time ``now`` (s) over ``dt`` (s). Caller holds the lock."""
        d = self.dyn
        edges = []
        if self._tick_count % self._control_every == 0:
            edges = self._control_tick(now, dt * self._control_every)
        # First-order hold between control updates: the reference moves on with its velocity.
        tau = now - self._t_control
        p_ref = self._pc + self._vc * tau
        accm = self._accmask
        if accm.any():
            p_ref = np.where(accm, d.position, p_ref)
            v_ref = np.where(accm, d.velocity, self._vc)
        else:
            v_ref = self._vc
        if self._motors.any() or d.motors_on.any() or not self._resting():
            d.step(dt, p_ref, v_ref, self._ac, self._motors)
        self._tick_count += 1
        if self._tick_count % (5 * self._control_every) == 0:
            self._slow_tick(now, 5 * self._control_every * dt)
        self._t = now + dt
        if self.motor_type is not None:
            self._vibromotor_tick(now + dt)
        if edges:
            self._edges.extend(edges)
        return edges

    def _vibromotor_tick(self, t):
        """Every physics tick: each motor's speed to t (the tick's end on the physics grid, so the samples are
        500 Hz apart even when the thread catches up after a stall; a motor a vibro write already advanced
        further keeps its speed), one sample per drone to the speed listeners, felt edges to the felt
        listeners. Caller holds the lock."""
        speeds = []
        for fw in self.fw:
            fw.vibromotor_run(t)
            speeds.append(fw.erm.speed)
            self._pending_felt.extend(fw.take_felt())
        if self._speed_listeners:
            self._pending_speed.append((t, tuple(speeds)))

    def _resting(self) -> bool:
        """Every drone on the floor, still, motors off: a model step would change nothing (skip it, so an
        idle swarm costs next to no CPU)."""
        d = self.dyn
        return bool(d.on_ground().all()) and not d.velocity.any() and not d.acceleration.any()

    def _estimator(self, now, dt):
        fws = self.fw
        fused = np.zeros(self.n, dtype=bool)
        for k, fw in enumerate(fws):
            if fw.reset_estimation_requested:
                fw.reset_estimation_requested = False
                self.est_off[k] = 0.0
                self.var_p[k] = 1.0
            if fw.kalman_active and (now - fw.extpos_t) < FUSION_TIMEOUT_S:
                fused[k] = True
                if fw._fused_count != fw.extpos_count:
                    # A Kalman-like blend toward the measured position error (new measurements only).
                    fw._fused_count = fw.extpos_count
                    meas_err = np.asarray(fw.extpos) - self.dyn.position[k]
                    self.est_off[k] += 0.3 * (meas_err - self.est_off[k])
        if fused.any():
            self.var_p[fused] = np.maximum(1e-4, self.var_p[fused] * math.exp(-dt / 0.2))
        free = ~fused
        if self.drift > 0 and dt > 0 and free.any():
            m = int(free.sum())
            self.est_off[free] += self._rng.standard_normal((m, 3)) * (self.drift * math.sqrt(dt)) * self._drift_axes
            self.var_p[free] = np.minimum(1.0, self.var_p[free] + dt * 1e-3)

    def _slow_tick(self, now, dt):
        d = self.dyn
        for k, fw in enumerate(self.fw):
            if self.links[k].dead:
                continue
            load = 0.0
            if d.motors_on[k]:
                a = d.acceleration[k]
                load = math.sqrt(a[0] ** 2 + a[1] ** 2 + (a[2] + G) ** 2) / G
            fw.battery.update(now, dt, load)
        # Collisions: pairwise distances between drones, at least one of them airborne.
        pos = d.position
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.sqrt((diff ** 2).sum(-1))
        airborne = (pos[:, 2] > d.params.floor_z + 0.02) | d.motors_on
        close = np.argwhere(np.triu(dist < self.collision_distance_m, 1))
        now_contact = set()
        for a, b in close:
            if not (airborne[a] or airborne[b]) or self.links[a].dead or self.links[b].dead:
                continue
            pair = (int(a), int(b))
            now_contact.add(pair)
            if pair not in self._in_contact:
                ev = CollisionEvent(now, self.names[a], self.names[b], float(dist[a, b]))
                self.collisions.append(ev)
                log.warning("collision: %s and %s at %.3f m", ev.a, ev.b, ev.distance_m)
                if self.crash_on_collision:
                    self.fw[a].crash(f"collision with {ev.b}")
                    self.fw[b].crash(f"collision with {ev.a}")
        self._in_contact = now_contact

    # ------------------------------------------------------------------ threads
    def _physics_loop(self):
        period = self.period_s
        next_t = self.clock()
        st = self.stats
        while self._running:
            now = self.clock()
            if now < next_t:
                time.sleep(next_t - now)
                continue
            late = now - next_t
            if late > period:
                st.deadline_misses += 1
            st.max_lateness_s = max(st.max_lateness_s, late)
            if len(st.lateness_samples) < 200000:
                st.lateness_samples.append(late)
            with self._lock:
                edges = self._tick(next_t, period)
                out = []
                for k, fw in enumerate(self.fw):
                    if fw.log_blocks and not self.links[k].dead:
                        for pk in fw.due_log_packets(now):
                            out.append((k, pk))
                        if fw.pending_param_pushes:
                            out.extend((k, pk) for pk in fw.pushes())
            st.ticks += 1
            for k, pk in out:
                self._send(k, pk, None)
            self._notify(edges)
            next_t += period
            if now - next_t > 0.25:
                # Far behind (machine suspended, debugger): resynchronise instead of fast-forwarding.
                skipped = int((now - next_t) / period)
                st.deadline_misses += skipped
                next_t += skipped * period

    def _io_loop(self):
        while self._running:
            with self._io_lock:
                due = self._delayed[0][0] if self._delayed else None
            timeout = 0.1 if due is None else max(0.0, min(0.1, due - self.clock()))
            try:
                events = self._sel.select(timeout)
            except (OSError, ValueError):
                events = []
            for key, _ in events:
                k = key.data
                if k is None:
                    try:
                        while self._wake_r.recv(4096):
                            pass
                    except (BlockingIOError, OSError):
                        pass
                    continue
                self._drain(k)
            self._flush_delayed()
            with self._io_lock:
                calls, self._calls = self._calls, []
            for c in calls:
                c()

    def _drain(self, k):
        lk = self.links[k]
        for _ in range(256):
            if lk.sock is None:
                return
            try:
                data, addr = lk.sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # An ICMP error from a vanished client surfaces here; the port stays open.
                continue
            self._receive(k, data, addr)

    def _receive(self, k, data, addr):
        lk = self.links[k]
        if lk.dead or lk.hung:
            return
        if lk.drop > 0 and self._prng.random() < lk.drop:
            lk.dropped += 1
            return
        if lk.latency_s > 0:
            self._delay(self.clock() + lk.latency_s, "in", k, data, addr)
            return
        self._process(k, data, addr)

    def _process(self, k, data, addr):
        lk = self.links[k]
        lk.rx += 1
        with self._lock:
            if data != P.SCAN_PROBE:
                lk.client = addr
            replies = self.fw[k].handle(data, self.now())
            if data != P.SCAN_PROBE:
                replies += self.fw[k].take_console()     # a client is connected: the queued boot text
            edges = self._collect_edges(k)
        for r in replies:
            self._send(k, r, addr, after_latency=False)
        self._notify(edges)

    @staticmethod
    def _call(cb, *args):
        try:
            cb(*args)
        except Exception:  # noqa: BLE001 - a listener's bug must not stop the sim
            log.exception("vibromotor listener failed")

    def _collect_edges(self, k):
        """Motor edges a param write made at once (the dandelion firmware's vibro.*). Caller holds the lock."""
        self._pending_felt.extend(self.fw[k].take_felt())
        edges = self.fw[k].take_edges()
        if edges:
            self._edges.extend(edges)
        return edges

    def _notify(self, edges):
        if self._pending_felt or self._pending_speed:
            with self._lock:
                felt, self._pending_felt = self._pending_felt, []
                speed, self._pending_speed = self._pending_speed, []
                self._felt.extend(felt)
            for cb in list(self._felt_listeners):
                for e in felt:
                    self._call(cb, e)
            for cb in list(self._speed_listeners):
                for t, sp in speed:
                    self._call(cb, t, sp)
        for e in edges:
            for cb in list(self._edge_listeners):
                try:
                    cb(e)
                except Exception:  # noqa: BLE001 - a listener's bug must not stop the sim
                    log.exception("vibration edge listener failed")

    def _delay(self, due, kind, k, data, addr):
        with self._io_lock:
            self._seq += 1
            first = not self._delayed or due < self._delayed[0][0]
            heapq.heappush(self._delayed, (due, self._seq, kind, k, data, addr))
        if first and threading.current_thread() is not (self._threads[1] if len(self._threads) > 1 else None):
            self._wake()

    def _flush_delayed(self):
        now = self.clock()
        while True:
            with self._io_lock:
                if not self._delayed or self._delayed[0][0] > now:
                    return
                _, _, kind, k, data, addr = heapq.heappop(self._delayed)
            if kind == "in":
                if not (self.links[k].dead or self.links[k].hung):
                    self._process(k, data, addr)
            else:
                self._sendto(k, data, addr)

    def _send(self, k, data, addr, after_latency=False):
        lk = self.links[k]
        if not self._running:
            self._outbox[k].append(data)
            return
        if lk.dead or lk.hung:
            return
        addr = addr or lk.client
        if addr is None:
            return
        if lk.drop > 0 and self._prng.random() < lk.drop:
            lk.dropped += 1
            return
        if lk.latency_s > 0:
            self._delay(self.clock() + lk.latency_s, "out", k, data, addr)
            return
        self._sendto(k, data, addr)

    def _sendto(self, k, data, addr):
        lk = self.links[k]
        s = lk.sock
        if s is None or lk.dead or lk.hung:
            return
        try:
            s.sendto(data, addr)
            lk.tx += 1
        except OSError:
            pass   # client gone (ECONNREFUSED) or buffer full: UDP, the firmware would not know either

    # ------------------------------------------------------------------ stepping by hand
    def step(self, dt_s: float):
        """Advance the (not started) sim by dt_s seconds in physics ticks; log data goes to the outbox."""
        if self._running:
            raise RuntimeError("step() is for a server that is not started (it runs in real time)")
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        ticks = int(round(dt_s / self.period_s))
        edges = []
        with self._lock:
            for _ in range(ticks):
                edges += self._tick(self._t, self.period_s)
                for k, fw in enumerate(self.fw):
                    if not self.links[k].dead:
                        self._outbox[k].extend(fw.due_log_packets(self._t))
                        self._outbox[k].extend(fw.pushes())
        self._notify(edges)

    def inject(self, drone, datagram: bytes):
        """Hand one datagram to a drone as if it came over UDP; returns its replies (not started only)."""
        k = self.index(drone)
        if self._running:
            raise RuntimeError("inject() is for a server that is not started; send over UDP instead")
        with self._lock:
            replies = self.fw[k].handle(bytes(datagram), self._t)
            edges = self._collect_edges(k)
        self._notify(edges)
        return replies

    def outbox(self, drone, clear=True):
        """Datagrams a not-started drone would have sent unprompted (log data, param pushes)."""
        k = self.index(drone)
        out = self._outbox[k]
        if clear:
            self._outbox[k] = []
        return out

    # ------------------------------------------------------------------ truth out
    def truth(self) -> Truth:
        with self._lock:
            d = self.dyn
            n = self.n
            yaw = np.array([fw.yaw_deg for fw in self.fw])
            quat = np.zeros((n, 4))
            for k in range(n):
                s = self._sensors(k)
                quat[k] = _quaternion(s.roll_deg, s.pitch_deg, yaw[k])
            return Truth(
                time_s=self.now(), physics_time_s=self._t, names=list(self.names), position=d.position.copy(),
                velocity=d.velocity.copy(), acceleration=d.acceleration.copy(), yaw_deg=yaw, quaternion=quat,
                estimate=d.position + self.est_off, motors_on=d.motors_on.copy(),
                vibrating=np.array([fw.motor.on for fw in self.fw]),
                vibration_hz=np.array([fw.motor.freq_hz for fw in self.fw]),
                locked=np.array([fw.locked for fw in self.fw]), crashed=np.array([fw.crashed for fw in self.fw]),
                alive=np.array([not lk.dead for lk in self.links]),
                vbat=np.array([fw.battery.vbat for fw in self.fw]))

    def vibration_edges(self, drone=None, since_s: float = None):
        """Every motor edge so far (VibrationEdge, monotonic time), optionally one drone's, after since_s."""
        return self._select(self._edges, drone, since_s)

    def felt_edges(self, drone=None, since_s: float = None):
        """Every felt onset/offset so far (vibromotor.FeltEdge, monotonic time), optionally one drone's."""
        return self._select(self._felt, drone, since_s)

    def _select(self, log_, drone, since_s):
        with self._lock:
            edges = list(log_)
        if drone is not None:
            name = self.names[self.index(drone)]
            edges = [e for e in edges if e.drone == name]
        if since_s is not None:
            edges = [e for e in edges if e.time_s > since_s]
        return edges

    def speed(self, drone) -> float:
        """A drone's vibromotor speed now, as a fraction of rated (0.0 without a motor model)."""
        fw = self.fw[self.index(drone)]
        return fw.erm.speed if fw.erm is not None else 0.0

    def add_felt_listener(self, cb):
        """cb(FeltEdge) on every felt onset/offset (motor speed crossing felt_threshold of rated)."""
        self._felt_listeners.append(cb)

    def add_speed_listener(self, cb):
        """cb(time_s, speeds) once per physics tick: every drone's motor speed (fraction of rated), in names order."""
        self._speed_listeners.append(cb)

    def add_edge_listener(self, cb):
        """cb(VibrationEdge) is called on every motor edge, from the physics thread (sound-tick edges) or
        the I/O thread (vibro.* writes, applied when handled); keep it quick."""
        self._edge_listeners.append(cb)

    def firmware(self, drone) -> DroneFirmware:
        return self.fw[self.index(drone)]

    def param(self, drone, name):
        with self._lock:
            return self.fw[self.index(drone)].param(name)

    def set_param(self, drone, name, value):
        """Change a param on the drone's side (as the firmware would); cflib gets a 2:3 update."""
        k = self.index(drone)
        with self._lock:
            if name not in self.param_toc.index:
                raise KeyError(f"unknown param {name!r}")
            self.fw[k].set_param(name, value, push=True, now=self.now())
            pushes = self.fw[k].pushes()
            edges = self._collect_edges(k)
        for pk in pushes:
            self._send(k, pk, None)
        self._notify(edges)

    def link_stats(self, drone) -> dict:
        """The drone's UDP link (datagrams rx/tx/dropped, faults) and what its firmware received since boot:
        streamed setpoints and extpos packets."""
        k = self.index(drone)
        lk = self.links[k]
        with self._lock:
            fw = self.fw[k]
            setpoints, extpos = fw.setpoint_count, fw.extpos_count
        return {"port": lk.port, "rx": lk.rx, "tx": lk.tx, "dropped": lk.dropped, "hung": lk.hung,
                "dead": lk.dead, "drop": lk.drop, "latency_s": lk.latency_s, "setpoints": setpoints,
                "extpos": extpos}

    # ------------------------------------------------------------------ faults
    def set_fault(self, drone, *, drop: float = None, latency_s: float = None, hang: bool = None):
        """drop: fraction of packets lost each way (0..1); latency_s: one-way delay added each way;
        hang: the link goes silent (datagrams read and discarded, nothing sent) but the port stays open."""
        lk = self.links[self.index(drone)]
        if drop is not None:
            if not (0.0 <= float(drop) <= 1.0):
                raise ValueError(f"drop must be a fraction in [0, 1], got {drop!r}")
            lk.drop = float(drop)
        if latency_s is not None:
            if not (math.isfinite(latency_s) and 0.0 <= latency_s <= 10.0):
                raise ValueError(f"latency_s must be in [0, 10] s, got {latency_s!r}")
            lk.latency_s = float(latency_s)
        if hang is not None:
            lk.hung = bool(hang)

    def clear_faults(self, drone):
        self.set_fault(drone, drop=0.0, latency_s=0.0, hang=False)

    def kill(self, drone):
        """The drone dies: its port closes (cflib sees connection refused) and its motors stop."""
        k = self.index(drone)
        with self._lock:
            self.links[k].dead = True
            self.fw[k]._kill_motors("killed")
            self.dyn.motors_on[k] = False
            self._motors[k] = False
        if self._running:
            self._in_io(lambda: self._close_socket(k))

    def reboot(self, drone):
        """Power-cycle: fresh firmware (unlocked, params at their boot values and the stored persistent ones,
        no log blocks), port open again."""
        k = self.index(drone)
        with self._lock:
            self.fw[k] = self._new_firmware(k, self.now())
            self.est_off[k] = 0.0
            self.dyn.motors_on[k] = False
            self._motors[k] = False
            self.links[k].dead = False
            self.links[k].hung = False
        if self._running and self.links[k].sock is None:
            self._in_io(lambda: self._open_socket(k))

    def set_battery(self, drone, soc: float, charging: bool = None):
        """Set the state of charge (0..1); 0.09 gives low power within seconds of flight."""
        if not (0.0 <= float(soc) <= 1.0):
            raise ValueError(f"soc must be in [0, 1], got {soc!r}")
        with self._lock:
            b = self.fw[self.index(drone)].battery
            b.soc = float(soc)
            b.vbat = b.ocv()
            if charging is not None:
                b.charging = bool(charging)
            if b.state == PM_SHUTDOWN and soc > 0.1:
                b.state = 0

    def low_battery(self, drone):
        """A nearly empty battery: low power after ~5 s of flight, shutdown after ~20 s."""
        self.set_battery(drone, 0.09)

    def apply_fault_command(self, text: str) -> str:
        """One fault command, as the ROS node takes them from a topic: "<drone> <action> [value]" with
        action drop <fraction> | latency <s> | hang | unhang | die | reboot | battery <soc> | low_battery
        | clear. Returns what was done; raises ValueError naming the problem."""
        parts = text.split()
        if len(parts) < 2:
            raise ValueError(f"fault command {text!r}: expected '<drone> <action> [value]'")
        drone, action, args = parts[0], parts[1].lower(), parts[2:]
        try:
            key = int(drone) if drone.isdigit() else drone
            self.index(key)
        except KeyError as exc:
            raise ValueError(f"fault command {text!r}: {exc.args[0]}") from None

        def value():
            if not args:
                raise ValueError(f"fault command {text!r}: {action} needs a value")
            try:
                return float(args[0])
            except ValueError:
                raise ValueError(f"fault command {text!r}: {args[0]!r} is not a number") from None
        if action == "drop":
            self.set_fault(key, drop=value())
        elif action == "latency":
            self.set_fault(key, latency_s=value())
        elif action == "hang":
            self.set_fault(key, hang=True)
        elif action == "unhang":
            self.set_fault(key, hang=False)
        elif action in ("die", "kill"):
            self.kill(key)
        elif action == "reboot":
            self.reboot(key)
        elif action == "battery":
            self.set_battery(key, value())
        elif action == "low_battery":
            self.low_battery(key)
        elif action == "clear":
            self.clear_faults(key)
        else:
            raise ValueError(f"fault command {text!r}: unknown action {action!r} (drop, latency, hang, "
                             "unhang, die, reboot, battery, low_battery, clear)")
        return f"{drone}: {action} {' '.join(args)}".strip()

    def status_line(self) -> str:
        t = self.truth()
        st = self.stats
        flying = int(t.motors_on.sum())
        return (f"t={t.time_s:.1f}s ticks={st.ticks} misses={st.deadline_misses} "
                f"max_late={st.max_lateness_s * 1e3:.1f}ms flying={flying}/{self.n} "
                f"collisions={len(self.collisions)} "
                + " ".join(f"{nm}:{'L' if lk else ''}{'X' if c else ''}{'V' if v else ''}"
                           f"({p[0]:+.2f},{p[1]:+.2f},{p[2]:.2f})"
                           for nm, p, lk, c, v in zip(t.names, t.position, t.locked, t.crashed, t.vibrating)))


def _quaternion(roll_deg, pitch_deg, yaw_deg):
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def free_port_block(count: int, host: str = "127.0.0.1", start: int = 20000, stop: int = 60000) -> int:
    """A base port with ``count`` consecutive free UDP ports (for tests that want consecutive ports)."""
    rnd = random.Random(os.getpid() ^ int(time.time() * 1000))
    for _ in range(200):
        base = rnd.randrange(start, stop - count)
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(f"no block of {count} free UDP ports found")
