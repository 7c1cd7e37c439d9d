"""The simulated swarm's physics: the bodies, the firmware's control side, and the loop that steps them.

``SwarmPhysics`` holds the shared closed-loop model (``dandelion.core.dynamics.DroneDynamics``, vectorized
over the N drones), each drone's position-estimate error, the collision check and the battery load, and
steps them one physics tick at a time; every ``control_every``-th tick it runs the firmware side (commander,
estimator, sound timer) at ``CONTROL_HZ``. ``run_on_deadline_grid`` is the real-time loop that calls a tick
function on a fixed grid of a monotonic clock and counts the deadline misses. No sockets, no threads of its
own: ``SimServer`` (server.py) owns the lock and the threads.

Frames and units: world frame (x, y, z up), m, m/s, m/s², yaw in degrees; times are seconds.
"""
from dataclasses import dataclass, field
import logging
import math
import time

import numpy as np

from dandelion.core.dynamics import DroneDynamics, G
from .commander import MODE_ACC, MODE_VEL

log = logging.getLogger(__name__)

COLLISION_DISTANCE_M = 0.10
FUSION_TIMEOUT_S = 0.5        # the Kalman filter counts as fused while extpos is newer than this
CONTROL_HZ = 100.0            # commander, estimator and sound timer rate (the firmware's position loop)
SLOW_EVERY_CONTROL = 5        # battery and collisions every 5th control tick (20 Hz)
RESYNC_AFTER_S = 0.25         # a loop further behind than this skips ahead instead of catching up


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
class Sensors:
    """What one drone's firmware reads from its sensors and estimator (firmware.DroneFirmware.sensors)."""
    est_pos: tuple
    est_vel: tuple
    acc: tuple
    roll_deg: float
    pitch_deg: float
    thrust_ratio: float
    var_p: float


@dataclass
class LoopStats:
    """The real-time loop's figures: ticks run, deadline misses (a tick started over a period late)."""
    ticks: int = 0
    deadline_misses: int = 0
    max_lateness_s: float = 0.0
    lateness_samples: list = field(default_factory=list)


class SwarmPhysics:
    """The bodies of N drones and their firmware's control side, stepped by ``tick``.

    names: drone names; firmwares: the drones' ``DroneFirmware`` list (the server's own list: a reboot puts a
    new firmware in it); dead(k): whether drone k is killed (it takes no part). prng: the ``random.Random``
    of the estimate noise. motor_model: every firmware runs a vibromotor model (its speed is sampled each tick).
    """

    def __init__(self, names, firmwares, dead, initial_positions, model, *, physics_hz: float, seed: int,
                 prng, drift_m_per_sqrt_s: float, estimate_noise_m: float, collision_distance_m: float,
                 crash_on_collision: bool, motor_model: bool):
        n = len(names)
        self.names = names
        self.fw = firmwares
        self.dead = dead
        self.period_s = 1.0 / float(physics_hz)
        self.dyn = DroneDynamics(initial_positions, model, seed=seed)
        self._rng = np.random.default_rng(seed + 1)
        self._prng = prng
        self.drift = float(drift_m_per_sqrt_s)
        self.est_noise = float(estimate_noise_m)
        self.collision_distance_m = float(collision_distance_m)
        self.crash_on_collision = crash_on_collision
        self.motor_model = motor_model
        self.collisions = []
        self._in_contact = set()
        self.t = 0.0                  # the physics' time (s): the end of the last tick
        self.est_off = np.zeros((n, 3))
        self.var_p = np.full(n, 1e-4)
        self.want_speeds = False      # sample every motor's speed each tick (a speed listener is there)
        self.pending_felt = []        # felt edges made under the server's lock, handed out outside it
        self.pending_speed = []
        self._tick_count = 0
        self.control_every = max(1, int(round(physics_hz / CONTROL_HZ)))
        self._t_control = 0.0
        self._pc = self.dyn.position.copy()
        self._vc = np.zeros((n, 3))
        self._ac = np.zeros((n, 3))
        self._accmask = np.zeros((n, 3), dtype=bool)
        self._motors = np.zeros(n, dtype=bool)
        self._drift_axes = np.array([1.0, 1.0, 0.2])   # z has the barometer/ToF: drifts less

    @property
    def n(self) -> int:
        return len(self.names)

    def sensors(self, k) -> Sensors:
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
        return Sensors(est, tuple(d.velocity[k].tolist()), (ax, ay, az), math.degrees(math.atan2(-aby, G)),
                       math.degrees(math.atan2(abx, G)), thrust_ratio, float(self.var_p[k]))

    def stop_motors(self, k):
        """Drone k's motors stop at once (killed, rebooted)."""
        self.dyn.motors_on[k] = False
        self._motors[k] = False

    def reset_drone(self, k):
        """Drone k power-cycled: motors off, its estimate back on the truth."""
        self.stop_motors(k)
        self.est_off[k] = 0.0

    def take_pending(self):
        """The felt edges and speed samples made since the last call: (felt, [(time_s, speeds)])."""
        felt, self.pending_felt = self.pending_felt, []
        speed, self.pending_speed = self.pending_speed, []
        return felt, speed

    def tick(self, now, dt, sound_clock=None):
        """One physics step at physics time ``now`` (s) over ``dt`` (s); returns the motor edges it made.
        sound_clock: the clock the sound timer renders against (real time when running; None: ``now``)."""
        d = self.dyn
        edges = []
        if self._tick_count % self.control_every == 0:
            edges = self._control_tick(now, dt * self.control_every, sound_clock)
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
        slow_every = SLOW_EVERY_CONTROL * self.control_every
        if self._tick_count % slow_every == 0:
            self._slow_tick(now, slow_every * dt)
        self.t = now + dt
        if self.motor_model:
            self._vibromotor_tick(now + dt)
        return edges

    def _control_tick(self, now, dt, sound_clock):
        """The firmware side at CONTROL_HZ (the firmware's position loop and sound timer rates): every
        drone's commander output, estimator and buzzer. Fills the references the physics holds."""
        self._estimator(now, dt)
        pc, vc, ac, accm = self._pc, self._vc, self._ac, self._accmask
        motors = self._motors
        edges = []
        pos = self.dyn.position
        for k, fw in enumerate(self.fw):
            if self.dead(k):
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
            fw.sound_tick(sound_clock() if sound_clock is not None else now)
            edges.extend(fw.take_edges())
        self._t_control = now
        return edges

    def _vibromotor_tick(self, t):
        """Every physics tick: each motor's speed to t (the tick's end on the physics grid, so the samples are
        500 Hz apart even when the thread catches up after a stall; a motor a vibro write already advanced
        further keeps its speed), one sample per drone for the speed listeners, felt edges for the felt
        listeners."""
        speeds = []
        for fw in self.fw:
            fw.vibromotor_run(t)
            speeds.append(fw.erm.speed)
            self.pending_felt.extend(fw.take_felt())
        if self.want_speeds:
            self.pending_speed.append((t, tuple(speeds)))

    def _resting(self) -> bool:
        """Every drone on the floor, still, motors off: a model step would change nothing (skip it, so an
        idle swarm costs next to no CPU)."""
        d = self.dyn
        return bool(d.on_ground().all()) and not d.velocity.any() and not d.acceleration.any()

    def _estimator(self, now, dt):
        fused = np.zeros(self.n, dtype=bool)
        for k, fw in enumerate(self.fw):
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
            if self.dead(k):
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
            if not (airborne[a] or airborne[b]) or self.dead(a) or self.dead(b):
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

    def truth(self, time_s, alive) -> Truth:
        """Every drone's true state now; time_s: the caller's clock; alive: (N,) bool, ports open."""
        d = self.dyn
        yaw = np.array([fw.yaw_deg for fw in self.fw])
        quat = np.zeros((self.n, 4))
        for k in range(self.n):
            s = self.sensors(k)
            quat[k] = quaternion_from_euler_deg(s.roll_deg, s.pitch_deg, yaw[k])
        return Truth(
            time_s=time_s, physics_time_s=self.t, names=list(self.names), position=d.position.copy(),
            velocity=d.velocity.copy(), acceleration=d.acceleration.copy(), yaw_deg=yaw, quaternion=quat,
            estimate=d.position + self.est_off, motors_on=d.motors_on.copy(),
            vibrating=np.array([fw.motor.on for fw in self.fw]),
            vibration_hz=np.array([fw.motor.freq_hz for fw in self.fw]),
            locked=np.array([fw.locked for fw in self.fw]), crashed=np.array([fw.crashed for fw in self.fw]),
            alive=np.asarray(alive, dtype=bool), vbat=np.array([fw.battery.vbat for fw in self.fw]))


def run_on_deadline_grid(period_s, clock, running, tick, stats: LoopStats):
    """Call ``tick(due_s, now_s)`` once per period on a fixed grid of ``clock`` while ``running()``: sleep to
    the next deadline (never chained sleeps), count a tick that starts over a period late as a deadline miss,
    and resynchronise (counting the skipped ticks as missed) when far behind (machine suspended, debugger)."""
    next_t = clock()
    while running():
        now = clock()
        if now < next_t:
            time.sleep(next_t - now)
            continue
        late = now - next_t
        if late > period_s:
            stats.deadline_misses += 1
        stats.max_lateness_s = max(stats.max_lateness_s, late)
        if len(stats.lateness_samples) < 200000:
            stats.lateness_samples.append(late)
        tick(next_t, now)
        stats.ticks += 1
        next_t += period_s
        if now - next_t > RESYNC_AFTER_S:
            skipped = int((now - next_t) / period_s)
            stats.deadline_misses += skipped
            next_t += skipped * period_s


def quaternion_from_euler_deg(roll_deg, pitch_deg, yaw_deg):
    """(x, y, z, w) of the rotation roll, pitch, yaw (degrees, ZYX)."""
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)
