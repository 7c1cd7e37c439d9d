"""Closed-loop dynamics of a Crazyflie 2.1 under its onboard position controller (docs/control.md "Drone model").

One implementation, shared by the headless experiment and the software Crazyflie (dandelion.sim).
Per axis the closed loop is a second-order system around the reference,

    a_cmd = a_ff + ω_n² (p_ref − p) + 2 ζ ω_n (v_ref − v)          (xy: ω_n 3.5 rad/s, ζ 0.9; z: 6.5, 1.0)

limited to |a_xy| ≤ 4 m/s² (≈ g·tan 22°), −g ≤ a_z ≤ +5 m/s² (thrust/weight ≈ 1.5), |v| ≤ 1 m/s, delivered
through a first-order attitude lag of 40 ms, with a white-noise disturbance calibrated to ~1 cm hover
jitter. Motors off: free fall to the floor. The floor stops every drone (no drone below z = floor).

Vectorized over N drones; time is injected (``step(dt)``), randomness comes from a seeded generator.
Shapes: positions/velocities/accelerations (N, 3), world frame, SI units.
"""
from dataclasses import dataclass
import math

import numpy as np

G = 9.81


@dataclass(frozen=True)
class DroneModelParams:
    omega_xy: float = 3.5          # rad/s
    zeta_xy: float = 0.9
    omega_z: float = 6.5           # rad/s
    zeta_z: float = 1.0
    a_xy_max: float = 4.0          # m/s², horizontal norm
    a_z_min: float = -G            # m/s²
    a_z_max: float = 5.0           # m/s²
    v_max: float = 1.0             # m/s, norm
    attitude_lag_s: float = 0.040
    jitter_m: float = 0.01         # stationary std of hover position per axis while flying
    floor_z: float = 0.0           # m
    max_substep_s: float = 0.002   # integrate at 500 Hz or finer whatever step() is given

    def validate(self) -> "DroneModelParams":
        for name in ("omega_xy", "omega_z", "zeta_xy", "zeta_z", "a_xy_max", "a_z_max", "v_max", "max_substep_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"drone model: {name} must be a positive number, got {v!r}")
        if not (self.attitude_lag_s >= 0 and self.jitter_m >= 0 and self.a_z_min < 0):
            raise ValueError("drone model: attitude_lag_s and jitter_m must be >= 0 and a_z_min < 0")
        return self


class DroneDynamics:
    """State of N simulated drones and their closed-loop response to setpoints.

    Integration (both paths give the same trajectory to rounding, for the same random draws):

    - Per substep of h = dt/S (S = ceil(dt / max_substep_s)) the scheme is: command a_cmd (limited), plus the
      white-noise sample; a ← a + α (a_cmd + noise − a) with α = 1 − exp(−h / attitude_lag_s); v ← v + h a
      (speed limited); p ← p + h v (floor contact). Without active limits that is a linear map of the
      per-axis state [p, v, a], the held references [p_ref, v_ref, a_ff] and the S noise samples.
    - Fast path: the S-substep composition of that linear map is computed once per dt (``_StepPlan``) and
      applied to all drones and axes with one matrix product, which also yields every intermediate state
      and command; drones for which any limit would have been active in any substep (|a_xy| > a_xy_max,
      a_z outside [a_z_min, a_z_max], |v| > v_max, z ≤ floor_z) or whose motors are off are recomputed by
      the substep integration (``_integrate``) from the same starting state and the same noise samples.
    - Noise: S·N·3 standard normals per step() drawn in one call, the same stream as one (N, 3) draw per
      substep.
    """

    def __init__(self, initial_positions, params: DroneModelParams = DroneModelParams(), seed: int = 0):
        self.params = params.validate()
        self.position = np.array(initial_positions, dtype=float).reshape(-1, 3).copy()
        n = self.position.shape[0]
        self.velocity = np.zeros((n, 3))
        self.acceleration = np.zeros((n, 3))   # actual (after the attitude lag)
        self.motors_on = np.zeros(n, dtype=bool)
        self.rng = np.random.default_rng(seed)
        p = self.params
        self._omega = np.array([p.omega_xy, p.omega_xy, p.omega_z])
        self._zeta = np.array([p.zeta_xy, p.zeta_xy, p.zeta_z])
        # White acceleration noise of PSD S gives var_p = S / (4 ζ ω³) for a 2nd-order loop.
        self._noise_psd = (p.jitter_m ** 2) * 4.0 * self._zeta * self._omega ** 3
        self.position[:, 2] = np.maximum(self.position[:, 2], p.floor_z)
        self._plans = {}                       # dt_s -> _StepPlan
        self._fall = np.array([0.0, 0.0, -G])
        self._zeros = np.zeros((n, 3))
        self._stacked = None                   # the (3, N, 3) block position/velocity/acceleration view

    @property
    def n(self) -> int:
        return self.position.shape[0]

    def on_ground(self) -> np.ndarray:
        return self.position[:, 2] <= self.params.floor_z + 1e-4

    def commanded_acceleration(self, p_ref, v_ref, a_ff) -> np.ndarray:
        """The onboard controller's acceleration command, limited as the airframe can deliver it."""
        return self._command(self.position, self.velocity, p_ref, v_ref, a_ff)

    def _command(self, pos, vel, p_ref, v_ref, a_ff):
        p = self.params
        a = a_ff + self._omega ** 2 * (p_ref - pos) + 2 * self._zeta * self._omega * (v_ref - vel)
        h = np.linalg.norm(a[:, :2], axis=1, keepdims=True)
        a[:, :2] *= np.minimum(1.0, p.a_xy_max / np.maximum(h, 1e-12))
        a[:, 2] = np.clip(a[:, 2], p.a_z_min, p.a_z_max)
        return a

    def _as_n3(self, x, default):
        """x as an (N, 3) float array (no copy when it already is one); default when None."""
        if x is None:
            return default
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == default.shape:
            return x
        return np.asarray(x, float).reshape(default.shape)

    def step(self, dt_s: float, p_ref=None, v_ref=None, a_ff=None, motors_on=None) -> None:
        """Advance by dt_s seconds holding the references constant (zero-order hold), substepping at
        max_substep_s. Drones whose motors are off ignore their reference and fall.

        p_ref (N, 3) m (default: hold the current position), v_ref (N, 3) m/s and a_ff (N, 3) m/s² (default
        zero), motors_on (N,) bool (default: unchanged); world frame."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        n = self.n
        if dt_s == 0 or n == 0:
            return
        p_ref = self._as_n3(p_ref, self.position)
        if p_ref is self.position:
            p_ref = self.position.copy()
        v_ref = self._as_n3(v_ref, self._zeros)
        a_ff = self._as_n3(a_ff, self._zeros)
        if motors_on is not None:
            self.motors_on = np.asarray(motors_on, dtype=bool).reshape(n).copy()
        plan = self._plans.get(dt_s)
        if plan is None:
            plan = self._plans[dt_s] = _StepPlan(self.params, dt_s, n)
        s = plan.steps
        pos0, vel0, acc0 = self.position, self.velocity, self.acceleration
        z = plan.z                                   # (6 + S, N, 3) inputs of the linear map
        st = self._stacked
        if st is not None and pos0.base is st and vel0.base is st and acc0.base is st:
            z[0:3] = st                              # the state is still the block the last step made
        else:
            z[0], z[1], z[2] = pos0, vel0, acc0
        z[3], z[4], z[5] = p_ref, v_ref, a_ff
        noise = None
        if self.params.jitter_m > 0:
            noise = z[6:]
            self.rng.standard_normal(out=noise)      # (S, N, 3): substep j's (N, 3) draw is noise[j]
        out = np.matmul(plan.m, z.transpose(2, 0, 1))          # (3, 4S, N): p_j, v_j, a_j, a_cmd_j per axis
        # The final p, v, a (rows S−1, 2S−1, 3S−1) as one fresh (3, N, 3) block; position, velocity and
        # acceleration are its (contiguous) rows, new arrays every step as before.
        block = np.ascontiguousarray(out[:, s - 1:3 * s:s].transpose(1, 2, 0))
        pos, vel, acc = block
        bad = plan.limits_active(out, self.motors_on)
        if bad is not None:
            # The limits are not linear: those drones go through the substep integration.
            rows = np.flatnonzero(bad)
            pr, vr, ar = self._integrate(plan, pos0[rows], vel0[rows], acc0[rows], self.motors_on[rows],
                                         p_ref[rows], v_ref[rows], a_ff[rows],
                                         None if noise is None else noise[:, rows])
            pos[rows], vel[rows], acc[rows] = pr, vr, ar
        self._stacked = block
        self.position, self.velocity, self.acceleration = pos, vel, acc

    def _integrate(self, plan, pos, vel, acc, on, p_ref, v_ref, a_ff, noise):
        """The substep integration of the rows given (all operations are row-wise): (pos, vel, acc)."""
        p = self.params
        h = plan.h
        for j in range(plan.steps):
            a_cmd = self._command(pos, vel, p_ref, v_ref, a_ff)
            if noise is not None:
                a_cmd = a_cmd + noise[j] * np.sqrt(self._noise_psd / h)
            if p.attitude_lag_s > 0:
                a_new = acc + plan.alpha * (a_cmd - acc)
            else:
                a_new = a_cmd
            # Motors off: no thrust, the drone falls (and the attitude loop holds nothing).
            a_new = np.where(on[:, None], a_new, self._fall)
            acc = a_new
            v = vel + a_new * h
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            v = np.where(on[:, None], v * np.minimum(1.0, p.v_max / np.maximum(speed, 1e-12)), v)
            pos = pos + v * h
            # Ground contact: nothing goes below the floor; a grounded drone without upward thrust rests.
            below = pos[:, 2] <= p.floor_z
            if np.any(below):
                pos[below, 2] = p.floor_z
                resting = below & ((~on) | (a_new[:, 2] <= 0))
                v[resting] = 0.0
                v[below & on, 2] = np.maximum(v[below & on, 2], 0.0)
                acc = acc.copy()
                acc[resting] = 0.0
            vel = v
        return pos, vel, acc


class _StepPlan:
    """What step(dt) needs for one dt: substep count S and size h, the attitude-lag factor α, and the
    linear map of one step without active limits.

    m (3, 4S, 6+S): per axis, from the inputs [p0, v0, a0, p_ref, v_ref, a_ff, w_1..w_S] (w_j the
    standard-normal draws, scaled by sqrt(PSD / h) inside the map) to the outputs [p_1..p_S, v_1..v_S,
    a_1..a_S, c_1..c_S], where (p_j, v_j, a_j) is the state after substep j and c_j the command of substep j
    before noise (what the limits act on). Built by running the substep recursion on rows of coefficients,
    so it is the same arithmetic as ``DroneDynamics._integrate`` without limits (up to rounding)."""

    def __init__(self, params: DroneModelParams, dt_s: float, n: int):
        p = params
        self.steps = s = max(1, int(math.ceil(dt_s / p.max_substep_s - 1e-9)))
        self.h = h = dt_s / s
        self.alpha = alpha = 1.0 - math.exp(-h / p.attitude_lag_s) if p.attitude_lag_s > 0 else 1.0
        k = 6 + s
        m = np.zeros((3, 4 * s, k))
        for axis, (w, zeta) in enumerate(((p.omega_xy, p.zeta_xy), (p.omega_xy, p.zeta_xy), (p.omega_z, p.zeta_z))):
            sigma = math.sqrt(p.jitter_m ** 2 * 4.0 * zeta * w ** 3 / h)
            e = np.eye(k)
            pp, vv, aa = e[0], e[1], e[2]
            for j in range(s):
                c = w ** 2 * (e[3] - pp) + 2 * zeta * w * (e[4] - vv) + e[5]
                aa = aa + alpha * (c + sigma * e[6 + j] - aa)
                vv = vv + h * aa
                pp = pp + h * vv
                m[axis, j], m[axis, s + j], m[axis, 2 * s + j], m[axis, 3 * s + j] = pp, vv, aa, c
        self.m = m
        self.z = np.zeros((k, n, 3))
        self._v2 = p.v_max ** 2
        self._a2 = p.a_xy_max ** 2
        self._az = (p.a_z_min, p.a_z_max)
        self._floor = p.floor_z
        # A cheaper, conservative first test: every velocity component ≤ v_max/√3, every horizontal command
        # component ≤ a_xy_max/√2 and |a_z command| ≤ min(−a_z_min, a_z_max) imply that no limit is active.
        wgt = np.zeros((3, 4 * s, 1))
        wgt[:, s:2 * s] = math.sqrt(3.0) / p.v_max
        wgt[:2, 3 * s:] = math.sqrt(2.0) / p.a_xy_max
        wgt[2, 3 * s:] = 1.0 / min(-p.a_z_min, p.a_z_max)
        self._screen_w = np.ascontiguousarray(np.broadcast_to(wgt, (3, 4 * s, n)))
        self._scratch = np.empty((3, 4 * s, n))

    def limits_active(self, out, motors_on):
        """None if no drone hits a limit in any substep (and all motors are on), else the (N,) bool mask of
        drones that do. out (3, 4S, N) from the linear map."""
        if (np.count_nonzero(motors_on) != motors_on.size
                or np.minimum.reduce(out[2, :self.steps], axis=None) <= self._floor):
            return self._mask(out, motors_on)
        a = np.abs(out, out=self._scratch)
        np.multiply(a, self._screen_w, out=a)
        if np.maximum.reduce(a, axis=None) <= 1.0:      # (whole-array max without the method's wrapper)
            return None
        return self._mask(out, motors_on)

    def _mask(self, out, motors_on):
        s = self.steps
        v = out[:, s:2 * s]
        v2 = (v * v).sum(axis=0)                            # (S, N) speed² after each substep
        c = out[:, 3 * s:]
        c2 = c[0] * c[0] + c[1] * c[1]                      # (S, N) horizontal command²
        cz = c[2]
        lo, hi = self._az
        bad = (~motors_on | (v2 > self._v2).any(axis=0) | (c2 > self._a2).any(axis=0)
               | ((cz < lo) | (cz > hi)).any(axis=0) | (out[2, :s] <= self._floor).any(axis=0))
        return bad if bad.any() else None
