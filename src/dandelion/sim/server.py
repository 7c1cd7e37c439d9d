"""The software Crazyflie swarm: N simulated drones that the real cflib flies over UDP (docs/crtp.md).

The assembly of three parts: the physics (``physics.SwarmPhysics``: the shared closed-loop model, vectorized
over the N drones, and the firmware's control side) stepped at ``physics_hz`` (500 Hz by default) by a
physics thread on a deadline grid of a monotonic clock (``physics.run_on_deadline_grid``), which also sends
the log data that is due; the UDP I/O (``udp_io.UdpIo``: one thread serves every drone's socket through one
selector, with the link faults); and the per-drone firmware (``firmware.DroneFirmware``) that answers each
datagram. Drone k listens on ``base_port + k`` (cf1 on 19850 by default). One coarse lock guards the state.

Truth out, without CRTP: ``truth()``, ``vibration_edges()``, ``add_edge_listener()``, ``collisions``.
Faults, per drone, at run time (``fault_injection``): ``set_fault(drone, drop=, latency_s=, hang=)``,
``kill``, ``reboot``, ``set_battery``, ``apply_fault_command(text)``. Without ``start()`` the server is a
plain object driven by ``step(dt_s)`` and ``inject(drone, datagram)`` (time advanced by hand, no sockets):
tests run faster than real time.

Frames and units: world frame (x, y, z up), m, m/s, m/s², yaw in degrees; times are monotonic seconds.
"""
import logging
import math
import random
import threading
import time

import numpy as np

from dandelion.core.dynamics import DroneModelParams
from dandelion.thread_priority import elevate_this_thread
from . import fault_injection
from . import protocol as P
from .firmware import DroneFirmware
from .tocs import build_tocs, check_firmware
from .params import PersistentStore
from .physics import COLLISION_DISTANCE_M, CollisionEvent, LoopStats, SwarmPhysics, Truth, run_on_deadline_grid
from .udp_io import DEFAULT_BASE_PORT, UdpIo, UdpLink
from .vibromotor import DEFAULT_FELT_THRESHOLD

__all__ = ["DEFAULT_BASE_PORT", "CollisionEvent", "SimServer", "Truth"]

log = logging.getLogger(__name__)


class SimServer:
    """N software Crazyflies. ``drone`` arguments take a name ("cf3") or an id (3 for cf3).

    count / ids: the drones (default ids 1..count, names cf<id>). base_port: first UDP port (0 = any free
    ports); ports: one port per drone instead (e.g. from the URIs in crazyflies.yaml). initial_positions:
    (N, 3) m, default a line along x spaced 0.5 m. physics_hz: model rate.
    drift_m_per_sqrt_s: random walk of the position estimate when extpos is not fused. seed: randomness.
    firmware: "stock" (Bitcraze's: the vibromotor on the buzzer deck's sound.* params, 10 ms sound tick) or
    "dandelion" (the paper's modified firmware: also vibro.freq / vibro.duty, applied when the write is
    handled; buzzer.py). The class defaults to stock, as a Crazyflie out of the box; sim.launch picks
    dandelion, what the paper flew. elevate: run the physics thread (only it) at SCHED_FIFO 10, else nice -10,
    where permitted (dandelion.thread_priority), so that other work on the machine delays its ticks less;
    `priority` says what it got. Off by default (a test's process shares its cores with its clients); the sim
    node and `python -m dandelion.sim.crazyflie` turn it on.
    """

    def __init__(self, count: int = None, *, ids=None, base_port: int = DEFAULT_BASE_PORT, ports=None,
                 host: str = "127.0.0.1", initial_positions=None, physics_hz: float = 500.0,
                 model: DroneModelParams = DroneModelParams(), seed: int = 0,
                 drift_m_per_sqrt_s: float = 0.005, estimate_noise_m: float = 0.001,
                 collision_distance_m: float = COLLISION_DISTANCE_M, crash_on_collision: bool = True,
                 auto_arm: bool = True, sound_tick_s: float = 0.010, extra_log=(), extra_params=(),
                 firmware: str = "stock", persistent_params_path: str = None, clock=time.monotonic,
                 motor_type=None, felt_threshold: float = DEFAULT_FELT_THRESHOLD, elevate: bool = False):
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
        self.elevate, self.priority = bool(elevate), "normal"
        self.ids = ids
        self.names = [f"cf{i}" for i in ids]
        if initial_positions is None:
            initial_positions = [[0.5 * k, 0.0, 0.0] for k in range(n)]
        init = np.asarray(initial_positions, float)
        if init.shape != (n, 3) or not np.all(np.isfinite(init)):
            raise ValueError(f"SimServer: initial_positions must be {n} finite [x, y, z], got shape {init.shape}")
        if ports is not None:
            ports = [int(p) for p in ports]
            if len(ports) != n or len(set(ports)) != n or not all(0 < p < 65536 for p in ports):
                raise ValueError(f"SimServer: ports must be {n} distinct UDP ports, got {ports}")
        else:
            ports = [(int(base_port) + k if int(base_port) else 0) for k in range(n)]
        self.host = host
        self.base_port = int(base_port)
        self.physics_hz = float(physics_hz)
        self.period_s = 1.0 / self.physics_hz
        self.clock = clock
        prng = random.Random(seed + 2)
        self.firmware_kind = check_firmware(firmware)
        self.log_toc, self.param_toc, self._param_defaults = build_tocs(extra_log, extra_params, firmware)
        self._auto_arm, self._sound_tick = auto_arm, sound_tick_s
        self.motor_type = motor_type
        self.felt_threshold = float(felt_threshold)
        self.links = [UdpLink(port=p) for p in ports]
        self.fw = []
        self.physics = SwarmPhysics(
            self.names, self.fw, lambda k: self.links[k].dead, init, model, physics_hz=self.physics_hz, seed=seed,
            prng=prng, drift_m_per_sqrt_s=drift_m_per_sqrt_s, estimate_noise_m=estimate_noise_m,
            collision_distance_m=collision_distance_m, crash_on_collision=crash_on_collision,
            motor_model=motor_type is not None)
        # Late-bound, so a test may wrap _handle_datagram on the instance.
        self.io = UdpIo(self.links, host, clock, prng, lambda k, data, addr: self._handle_datagram(k, data, addr),
                        self.names)
        self.dyn = self.physics.dyn
        self.collisions = self.physics.collisions
        self._felt = []
        self._felt_listeners = []
        self._speed_listeners = []
        self._lock = threading.RLock()
        # Persistent params (cflib persistent_store) outlive a reboot: one store per drone for the life of
        # the server, also kept in a JSON file when persistent_params_path is given.
        self.persistent = [PersistentStore(name, persistent_params_path) for name in self.names]
        self.fw.extend(self._new_firmware(k, 0.0) for k in range(n))
        self._outbox = [[] for _ in range(n)]
        self._edges = []
        self._edge_listeners = []
        self.stats = LoopStats()
        self._running = False
        self._physics_thread = None

    # ------------------------------------------------------------------ setup
    def _new_firmware(self, k, now):
        fw = DroneFirmware(self.names[k], now, self.log_toc, self.param_toc, self._param_defaults,
                           auto_arm=self._auto_arm, sound_tick_s=self._sound_tick, firmware=self.firmware_kind,
                           motor_type=self.motor_type, felt_threshold=self.felt_threshold,
                           persistent=self.persistent[k])
        fw.sensors = lambda k=k: self.physics.sensors(k)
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
        return self.clock() if self._running else self.physics.t

    def start(self):
        """Bind every drone's port and run the physics and I/O threads (real time)."""
        if self._running:
            return self
        self.io.open()
        t0 = self.clock()
        with self._lock:
            shift = t0 - self.physics.t
            self.physics.t = t0
            for fw in self.fw:
                fw.boot_time_s += shift
                fw.buzzer.boot_time_s += shift
        self._running = True
        self._physics_thread = threading.Thread(target=self._physics_loop, name="sim-physics", daemon=True)
        self._elevated = threading.Event()
        self._physics_thread.start()
        if self.elevate:
            self._elevated.wait(1.0)           # so that `priority` says what the thread got
        self.io.start()
        return self

    def stop(self):
        """Stop the threads and close every port. Safe to call twice."""
        if not self._running:
            return
        self._running = False
        self._physics_thread.join(timeout=5)
        self._physics_thread = None
        self.io.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ------------------------------------------------------------------ the threads' work
    def _physics_loop(self):
        if self.elevate:     # only this thread: a short tick every period, woken on time (dandelion.thread_priority)
            self.priority = elevate_this_thread()
        self._elevated.set()
        run_on_deadline_grid(self.period_s, self.clock, lambda: self._running, self._physics_tick, self.stats)

    def _physics_tick(self, due_s, now_s):
        """One tick of the physics thread: the model on its grid, then the log data due by the clock."""
        with self._lock:
            edges = self._tick(due_s)
            out = []
            for k, fw in enumerate(self.fw):
                if fw.log_blocks and not self.links[k].dead:
                    out.extend((k, pk) for pk in fw.due_log_packets(now_s))
                    if fw.pending_param_pushes:
                        out.extend((k, pk) for pk in fw.pushes())
        for k, pk in out:
            self._send(k, pk, None)
        self._notify(edges)

    def _tick(self, now):
        """One physics step at physics time ``now``. Caller holds the lock."""
        self.physics.want_speeds = bool(self._speed_listeners)
        edges = self.physics.tick(now, self.period_s, self.clock if self._running else None)
        if edges:
            self._edges.extend(edges)
        return edges

    def _handle_datagram(self, k, data, addr):
        """A datagram to drone k that came through the link (I/O thread): the firmware answers it."""
        with self._lock:
            if data != P.SCAN_PROBE:
                self.links[k].client = addr
            replies = self.fw[k].handle(data, self.now())
            if data != P.SCAN_PROBE:
                replies += self.fw[k].take_console()     # a client is connected: the queued boot text
            edges = self._collect_edges(k)
        for r in replies:
            self._send(k, r, addr)
        self._notify(edges)

    def _send(self, k, data, addr):
        if not self._running:
            self._outbox[k].append(data)
            return
        self.io.send(k, data, addr)

    @staticmethod
    def _call(cb, *args):
        try:
            cb(*args)
        except Exception:  # noqa: BLE001 - a listener's bug must not stop the sim
            log.exception("vibromotor listener failed")

    def _collect_edges(self, k):
        """Motor edges a param write made at once (the dandelion firmware's vibro.*). Caller holds the lock."""
        self.physics.pending_felt.extend(self.fw[k].take_felt())
        edges = self.fw[k].take_edges()
        if edges:
            self._edges.extend(edges)
        return edges

    def _notify(self, edges):
        if self.physics.pending_felt or self.physics.pending_speed:
            with self._lock:
                felt, speed = self.physics.take_pending()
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
                edges += self._tick(self.physics.t)
                for k, fw in enumerate(self.fw):
                    if not self.links[k].dead:
                        self._outbox[k].extend(fw.due_log_packets(self.physics.t))
                        self._outbox[k].extend(fw.pushes())
        self._notify(edges)

    def inject(self, drone, datagram: bytes):
        """Hand one datagram to a drone as if it came over UDP; returns its replies (not started only)."""
        k = self.index(drone)
        if self._running:
            raise RuntimeError("inject() is for a server that is not started; send over UDP instead")
        with self._lock:
            replies = self.fw[k].handle(bytes(datagram), self.physics.t)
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
            return self.physics.truth(self.now(), [not lk.dead for lk in self.links])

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
        fault_injection.set_link_fault(self.links[self.index(drone)], drop=drop, latency_s=latency_s, hang=hang)

    def clear_faults(self, drone):
        self.set_fault(drone, drop=0.0, latency_s=0.0, hang=False)

    def kill(self, drone):
        """The drone dies: its port closes (cflib sees connection refused) and its motors stop."""
        k = self.index(drone)
        with self._lock:
            self.links[k].dead = True
            self.fw[k]._kill_motors("killed")
            self.physics.stop_motors(k)
        if self._running:
            self.io.call_in_io(lambda: self.io.close_socket(k))

    def reboot(self, drone):
        """Power-cycle: fresh firmware (unlocked, params at their boot values and the stored persistent ones,
        no log blocks), port open again."""
        k = self.index(drone)
        with self._lock:
            self.fw[k] = self._new_firmware(k, self.now())
            self.physics.reset_drone(k)
            self.links[k].dead = False
            self.links[k].hung = False
        if self._running and self.links[k].sock is None:
            self.io.call_in_io(lambda: self.io.open_socket(k))

    def set_battery(self, drone, soc: float, charging: bool = None):
        """Set the state of charge (0..1); 0.09 gives low power within seconds of flight."""
        with self._lock:
            fault_injection.set_charge(self.fw[self.index(drone)].battery, soc, charging)

    def low_battery(self, drone):
        """A nearly empty battery: low power after ~5 s of flight, shutdown after ~20 s."""
        self.set_battery(drone, fault_injection.LOW_BATTERY_SOC)

    def apply_fault_command(self, text: str) -> str:
        """One fault command, as the ROS node takes them from a topic (fault_injection.parse_fault_command):
        "<drone> <action> [value]". Returns what was done; raises ValueError naming the problem."""
        return fault_injection.apply_fault_command(self, text)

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
