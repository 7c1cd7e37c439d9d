"""Follow controllers: what the swarm node and the square experiment both call (one implementation).

- ImpedanceCascade (star, ring, tree, any graph from config): the cascade rule of docs/control.md
  "Cascade rule". Each oriented
  link p→i has its own impedance state (dandelion.core.impedance) driven by F = force_sign·K_v·v_p and
  proposes x_p + (o_i − o_p) + Δx for drone i; x_p, v_p are the hand's measured pose and velocity or the
  parent drone's virtual reference. Several incoming links → the mean of the proposals; a link between two
  drones at the same depth uses the partner's previous-step reference. Computed level by level, vectorized.
  follow.tracking = feedforward adds back to every proposal what the hand's motion alone does to a link (a
  shadow link driven by the hand's velocity), so the drones follow without the links' lag while the links
  still answer a push (``push``, ``displace``) as the paper's do; steady adds back only its steady state.
- ApfFollow: the potential field (docs/control.md "Potential field") with the goal at hand + offset.
- RigidFollow: no impedance, the formation rigidly attached to the hand (the paper's reference).

Every controller returns Setpoints in the configured mode (position only, or full state with velocity and
acceleration feed-forward). Positions in m, world frame; time in s (injected, ``now_s``).
"""
import abc
import math

import numpy as np

from dandelion.core.apf import apf_velocity
from dandelion.core.impedance import MATRIX_CACHE_SIZE, ImpedanceLinks
from dandelion.core.params import ControlParams
from dandelion.core.setpoint import SetpointMode, Setpoints
from dandelion.core.topology import HAND, Topology


def _all_finite(a) -> bool:
    """np.all(np.isfinite(a)); plain floats for a small array, where a ufunc call costs more."""
    return all(map(math.isfinite, a.ravel().tolist())) if a.size <= 64 else bool(np.isfinite(a).all())


def _index(idx):
    """A slice for an index array that is a contiguous range (one row repeated: a one-row slice, which
    broadcasts where it is read), else the array: slicing costs less than fancy indexing."""
    idx = np.asarray(idx, int)
    if len(idx) and np.all(idx == idx[0]):
        return slice(int(idx[0]), int(idx[0]) + 1)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class FollowController(abc.ABC):
    """Base class. ``reset`` when following starts; ``step`` once per control tick."""
    name: str = "follow"
    #: Whether step() reads drone_vel. None of the built-in controllers does (the cascade and the rigid
    #: formation work from the hand alone, the APF from poses), so a caller may skip estimating it.
    uses_drone_velocity: bool = False
    #: Whether every setpoint is the measured hand plus terms that do not move with its noise (an offset, the
    #: links' state, the prediction): the setpoints then carry the hand's mocap noise step by step, which the
    #: safety filter's braking cancels against the hand's own step (SafetyFilter.apply's hand_rows). The APF
    #: integrates a velocity instead.
    builds_on_hand: bool = True

    def __init__(self, params: ControlParams, offsets):
        self.params = params
        self.offsets = np.array(offsets, float).reshape(-1, 3)
        self.mode = SetpointMode.parse(params.follow.setpoint_mode)
        self._last_t = None
        self._hand = None
        self._hand_vel = None
        self._hand_acc = np.zeros(3)
        self._last = None
        f = params.follow
        self.tracking = f.tracking
        self._predict_s = f.predict_s if f.tracking != "paper" else 0.0

    @property
    def n(self) -> int:
        return self.offsets.shape[0]

    def reset(self, now_s: float, hand_pos, drone_pos) -> None:
        """hand_pos (3,) m, drone_pos (N, 3) m at time now_s (s)."""
        hand = np.asarray(hand_pos, float).reshape(3)
        self._hand = hand.copy() if np.all(np.isfinite(hand)) else None
        if drone_pos is None:
            drone_pos = np.full((self.n, 3), np.nan)
        self._hand_vel = np.zeros(3)
        self._hand_acc = np.zeros(3)
        self._last_t = float(now_s)
        self._last = None
        self._reset(np.asarray(drone_pos, float).reshape(self.n, 3))

    def step(self, now_s: float, hand_pos, hand_vel, drone_pos, drone_vel) -> Setpoints:
        """One tick. hand_pos (3,) m and hand_vel (3,) m/s (measured); drone_pos/drone_vel (N, 3).

        A non-finite hand pose is treated as missing (the last good one is used and the hand is taken to be
        still), so a bad mocap frame cannot poison the link states. A non-positive or non-finite period
        (repeated or out-of-order stamps) holds the previous output."""
        hand = np.asarray(hand_pos, float).reshape(3)
        hv = np.zeros(3) if hand_vel is None else np.asarray(hand_vel, float).reshape(3)
        if drone_pos is None:      # no drone poses this tick: the controllers that use them see NaN (ignored)
            drone_pos = np.full((self.n, 3), np.nan)
        hv_list = hv.tolist()
        if not all(map(math.isfinite, hand.tolist())):
            hand = self._hand
            hv, hv_list = np.zeros(3), [0.0, 0.0, 0.0]
        elif not all(map(math.isfinite, hv_list)):
            hv, hv_list = np.zeros(3), [0.0, 0.0, 0.0]
        if self._last_t is None:
            self.reset(now_s, hand if hand is not None else np.zeros(3), drone_pos)
        dt = float(now_s) - self._last_t if math.isfinite(now_s) else float("nan")
        if hand is None or not (dt > 0):
            if self._last is not None:
                return self._copy(self._last)
            dt = 0.0
        if hand is None:   # no hand ever seen: hold the drones where they are
            dp = np.asarray(drone_pos, float).reshape(self.n, 3)
            return Setpoints(dp.copy(), mode=self.mode)
        if dt > 0:
            # Hand acceleration for the feed-forward: a low-passed derivative of the measured velocity (the
            # mocap position noise makes a raw second difference useless).
            # a ← a + g ((v − v_prev)/dt − a), g = 1 − exp(−dt/τ); per axis on plain floats (3 values: the
            # same IEEE operations as the array form, without its per-call overhead).
            g = 1.0 - math.exp(-dt / self.params.follow.hand_accel_tau_s)
            self._hand_acc = np.array([a + g * ((v - v0) / dt - a) for v, v0, a in
                                       zip(hv_list, self._hand_vel.tolist(), self._hand_acc.tolist())])
            self._last_t = float(now_s)
        self._hand = hand.copy()
        self._hand_vel = hv.copy()
        tau = self._predict_s
        if tau > 0:
            # Latency compensation: the hand where it will be when the setpoint acts, from its estimated
            # velocity and acceleration (constant-acceleration prediction over the pipeline delay).
            acc = self._hand_acc
            hand = hand + tau * hv + (0.5 * tau * tau) * acc
            hv = hv + tau * acc
        sp = self._step(dt, hand, hv, self._hand_acc, np.asarray(drone_pos, float).reshape(self.n, 3))
        self._last = sp
        return self._copy(sp)

    @staticmethod
    def _copy(sp: Setpoints) -> Setpoints:
        return Setpoints._owned(sp.position.copy(), sp.velocity.copy(), sp.acceleration.copy(), sp.mode,
                                sp.yaw_deg.copy())

    @abc.abstractmethod
    def _reset(self, drone_pos) -> None: ...

    @abc.abstractmethod
    def _step(self, dt_s, hand, hand_vel, hand_acc, drone_pos) -> Setpoints:
        """The controller's setpoints for this tick. Its arrays may be views of internal buffers that stay
        unchanged until the next _step (step() returns copies and keeps this result to hold on bad input)."""


class RigidFollow(FollowController):
    """No impedance: each drone's setpoint is hand + offset (velocity/acceleration: the hand's)."""
    name = "rigid"

    def _reset(self, drone_pos):
        pass

    def _step(self, dt_s, hand, hand_vel, hand_acc, drone_pos):
        ones = np.ones((self.n, 1))
        return Setpoints._owned(hand + self.offsets, ones * hand_vel, ones * hand_acc, self.mode, np.zeros(self.n))


class ImpedanceCascade(FollowController):
    """Impedance links over a topology (the cascade rule); see the module docstring.

    Vectorized by depth level. One buffer holds, per row, a node's reference position, velocity and
    acceleration (9 columns): rows 0..N−1 the drones' references of this step, row N the hand, rows
    N+1..2N the drones' references of the previous step. A link gathers its parent's row (this step's for a
    parent at a lower depth, the previous step's for a same-depth partner); a level's children take the mean
    of their incoming proposals through a fixed averaging matrix (skipped where every child has one link).

    The link update is linear in the link state [Δx, Δẋ] (L, 6) and the parent's row (L, 9): the ZOH step
    under F = sign·K_v·v_p and the link acceleration Δẍ = (F − D Δẋ − K Δx)/M at the new state are folded
    into two matrices per period (``_link_maps``), so a level costs two matrix products. The links' state
    lives in one (L, 6) array; ``links.dx`` and ``links.dv`` are views of it."""

    def __init__(self, params: ControlParams, offsets, topology: Topology):
        super().__init__(params, offsets)
        if topology.n_drones != self.n:
            raise ValueError(f"topology {topology.name!r} has {topology.n_drones} drones, offsets have {self.n}")
        self.topology = topology
        self.name = topology.name
        self.links = ImpedanceLinks(topology.n_links, params.impedance)
        t, n = topology, self.n
        self._buf = np.zeros((2 * n + 1, 9))
        off_h = np.vstack([self.offsets, np.zeros((1, 3))])   # index −1 → the hand's zero offset
        self._dof = off_h[t.child] - off_h[t.parent]
        self._levels = []
        for fwd, lat in t.levels:
            idx = np.sort(np.concatenate([fwd, lat]).astype(int))
            # Links are sorted by their child's depth (Topology.from_edges): a level is a contiguous slice.
            sl = slice(int(idx[0]), int(idx[-1]) + 1)
            assert np.array_equal(idx, np.arange(sl.start, sl.stop))
            par, chi = t.parent[sl], t.child[sl]
            lateral = np.array([p != HAND and t.depth[p] == t.depth[c] for p, c in zip(par, chi)], dtype=bool)
            gather = np.where(par == HAND, n, np.where(lateral, n + 1 + np.maximum(par, 0), par))
            children = np.unique(chi)
            w = (chi[None, :] == children[:, None]).astype(float)
            w /= w.sum(axis=1, keepdims=True)
            if len(children) == len(chi) and np.array_equal(children, chi):
                w = None                                        # one incoming link each: no averaging
            dof9 = np.zeros((len(chi), 9))
            dof9[:, :3] = self._dof[sl]
            self._levels.append((sl, _index(gather), _index(children), w, dof9))
        self._lateral = any(bool(len(lat)) for _, lat in t.levels)
        self._zero_yaw = np.zeros(n)
        # Per link: [Δx, Δẋ (the state, 6) | the parent's reference row (9)]; links.dx/dv view columns 0:6.
        self._x = np.zeros((t.n_links, 15))
        self._state = self._x[:, :6]
        self._maps = {}                                         # id(A_d) -> (A_d, its link map)
        self._map_still = self._link_map(np.eye(2), np.zeros(2))     # dt = 0: the state does not move
        self._force_in = None                                   # (3,) how an external force enters a step
        # Feed-forward of the links' response to the hand's motion (follow.tracking): a shadow link driven
        # by the hand's velocity alone, [s, ṡ | the hand's row], stepped with the same map as the links.
        self._shadow = np.zeros((1, 15))
        imp = params.impedance
        self._steady_gain = -imp.force_sign * imp.velocity_gain_ns_m / imp.stiffness_n_m
        self._ff = np.zeros(9)
        # External forces on the drones' links (N) and the link → drone map for them.
        self._f_ext = None
        self._link_child = np.asarray(t.child, int)

    def _reset(self, drone_pos):
        """Links start so that every proposal equals the drone's current position (no jump at the start:
        the springs then pull the drones into formation, critically damped)."""
        ok = np.all(np.isfinite(drone_pos), axis=1)
        start = np.where(ok[:, None], drone_pos, self._hand + self.offsets)
        n = self.n
        self._buf[:] = 0.0
        self._buf[:n, :3] = start
        self._buf[n, :3] = self._hand
        t = self.topology
        parent_pos = np.where((t.parent == HAND)[:, None], self._hand, start[np.maximum(t.parent, 0)])
        self.links.reset(dx=start[t.child] - parent_pos - self._dof)
        self._shadow[:] = 0.0
        self._ff[:] = 0.0
        self._state[:, :3] = self.links.dx
        self._state[:, 3:] = self.links.dv
        self.links.dx, self.links.dv = self._x[:, 0:3], self._x[:, 3:6]

    def _link_map(self, ad, bd):
        """(15, 18) map of one link: [Δx, Δẋ, x_p, v_p, a_p] @ map = [Δx', Δẋ', Δẍ', prop], where
        [Δx', Δẋ', Δẍ'] = [Δx, Δẋ] T_state + [x_p, v_p, a_p] T_parent is the link's new state and acceleration
        and prop = [x_p + Δx', v_p + Δẋ', a_p + Δẍ'] the parent's reference moved by it (the offset o_i − o_p
        is added after). Columns are 3 axes per quantity."""
        t_state, t_parent = self._link_maps(ad, bd)
        imp = self.links.params
        self._force_in = np.array([bd[0], bd[1], (1.0 - imp.stiffness_n_m * bd[0] - imp.damping_ns_m * bd[1])
                                   / imp.mass_kg])
        m = np.zeros((15, 18))
        m[:6, :9] = m[:6, 9:] = t_state
        m[6:, :9] = t_parent
        m[6:, 9:] = t_parent + np.eye(9)
        return m

    def _link_maps(self, ad, bd):
        """(T_state (6, 9), T_parent (9, 9)) with [Δx', Δẋ', Δẍ'] = [Δx, Δẋ] T_state + [x_p, v_p, a_p] T_parent
        per link (rows: the 3 axes of each quantity), for the ZOH matrices ad (2, 2), bd (2,) and
        F = sign·K_v·v_p; Δẍ' = (F − D Δẋ' − K Δx') / M."""
        imp = self.links.params
        m, d, k = imp.mass_kg, imp.damping_ns_m, imp.stiffness_n_m
        k_f = imp.force_sign * imp.velocity_gain_ns_m
        c_state = np.array([[ad[0, 0], ad[1, 0], (-k * ad[0, 0] - d * ad[1, 0]) / m],     # from Δx
                            [ad[0, 1], ad[1, 1], (-k * ad[0, 1] - d * ad[1, 1]) / m]])    # from Δẋ
        c_parent = np.zeros((3, 3))
        c_parent[1] = [bd[0] * k_f, bd[1] * k_f, (k_f - k * bd[0] * k_f - d * bd[1] * k_f) / m]   # from v_p
        eye = np.eye(3)
        return np.kron(c_state, eye), np.kron(c_parent, eye)

    def _step(self, dt_s, hand, hand_vel, hand_acc, drone_pos):
        n, buf, links, x = self.n, self._buf, self.links, self._x
        if self._lateral:
            buf[n + 1:] = buf[:n]
        buf[n, 0:3] = hand
        buf[n, 3:6] = hand_vel
        buf[n, 6:9] = hand_acc
        if dt_s > 0:
            ad, bd = links.matrices(dt_s)
            hit = self._maps.get(id(ad))
            if hit is None or hit[0] is not ad:
                if len(self._maps) >= MATRIX_CACHE_SIZE:
                    self._maps.clear()
                hit = self._maps[id(ad)] = (ad, self._link_map(ad, bd))
            m = hit[1]
        else:
            m = self._map_still
        dot = np.dot                                            # cheaper than @ for these small 2-D arrays
        ff = self._feedforward(dt_s, m, buf[n])
        f_ext = self._f_ext if dt_s > 0 else None
        for sl, gather, children, w, dof9 in self._levels:
            xl = x[sl]
            xl[:, 6:] = buf[gather]                             # the parents' references (a row of the hand: broadcast)
            q = dot(xl, m)                                      # (L, 18) [Δx', Δẋ', Δẍ', prop]
            if f_ext is not None:                               # F_ext enters each link like F (ZOH)
                inc = (f_ext[self._link_child[sl]][:, None, :] * self._force_in[None, :, None]).reshape(-1, 9)
                q[:, :9] += inc
                q[:, 9:] += inc
            if dt_s > 0:
                xl[:, :6] = q[:, :6]
            prop = q[:, 9:] + dof9                              # x_p + (o_i − o_p) + Δx, v_p + Δẋ, a_p + Δẍ
            if ff is not None:
                prop += ff                                      # the links' response to the hand, added back
            buf[children] = prop if w is None else dot(w, prop)   # mean over incoming links
        # Views of the buffer: step() copies them, and holds them only until the next _step.
        return Setpoints._owned(buf[:n, 0:3], buf[:n, 3:6], buf[:n, 6:9], self.mode, self._zero_yaw)

    def _feedforward(self, dt_s, m, hand_row):
        """The term (9,) [position, velocity, acceleration] added to every link's proposal, or None (paper).

        feedforward: minus the state of a shadow link driven by the hand's velocity alone (F = sign·K_v·v_h),
        i.e. exactly what the hand's motion does to every link of the cascade when nothing else acts on it
        (a child link sees its parent's reference velocity, which is then the hand's). The links themselves,
        M, D, K and their response to anything else (a push, a neighbour, the start), are unchanged.
        steady: the steady-state part of it only, sign·K_v/K · (v_h, a_h) taken back."""
        if self.tracking == "feedforward":
            xs = self._shadow
            xs[0, 6:] = hand_row
            q = np.dot(xs, m)
            if dt_s > 0:
                xs[0, :6] = q[0, :6]
            np.negative(q[0, :9], out=self._ff)
            return self._ff
        if self.tracking == "steady":
            g = self._steady_gain
            self._ff[0:3] = g * hand_row[3:6]
            self._ff[3:6] = g * hand_row[6:9]
            self._ff[6:9] = 0.0
            return self._ff
        return None

    def push(self, force_n) -> None:
        """An external force (N, 3) N on each drone's links from now on (a step disturbance: a pull on the
        cord, a hand pushing the drone away); None or zeros: none. Non-finite entries count as zero."""
        if force_n is None:
            self._f_ext = None
            return
        f = np.nan_to_num(np.asarray(force_n, float).reshape(self.n, 3), nan=0.0, posinf=0.0, neginf=0.0)
        self._f_ext = f if np.any(f) else None

    def displace(self, drone: int, delta_m) -> None:
        """A step disturbance of position: drone's links (its reference) are moved by delta_m (3,) m; the
        links then bring it back as a mass-damper-spring does."""
        d = np.asarray(delta_m, float).reshape(3)
        if not np.all(np.isfinite(d)) or not 0 <= int(drone) < self.n:
            raise ValueError(f"displace: drone {drone!r} out of range or non-finite delta {delta_m!r}")
        self._state[self._link_child == int(drone), :3] += d


class ApfFollow(FollowController):
    """The potential field as a follow controller: goal = hand + offset, obstacles = the other
    drones' setpoints and the hand, the velocity integrated into the setpoint."""
    name = "apf"
    builds_on_hand = False

    def _reset(self, drone_pos):
        ok = np.all(np.isfinite(drone_pos), axis=1)
        self._sp = np.where(ok[:, None], drone_pos, self._hand + self.offsets)

    def _step(self, dt_s, hand, hand_vel, hand_acc, drone_pos):
        p = self.params.apf
        obstacles = np.vstack([self._sp, hand[None, :]])
        v = apf_velocity(self._sp, hand + self.offsets, obstacles, p)
        sp = self._sp + v * dt_s
        off = sp - drone_pos
        if _all_finite(drone_pos):        # the usual case: every drone measured, the leash applies to all
            dist = np.sqrt((off * off).sum(axis=1, keepdims=True))
            sp = drone_pos + off * np.minimum(1.0, p.leash_m / np.maximum(dist, 1e-12))
        else:
            ok = np.all(np.isfinite(drone_pos), axis=1)
            dist = np.linalg.norm(np.where(ok[:, None], off, 0.0), axis=1, keepdims=True)
            sp = np.where(ok[:, None], drone_pos + off * np.minimum(1.0, p.leash_m / np.maximum(dist, 1e-12)), sp)
        self._sp = sp
        return Setpoints._owned(sp.copy(), v, np.zeros_like(v), self.mode, np.zeros(self.n))


def make_follow_controller(name: str, params: ControlParams, offsets) -> FollowController:
    """name: star | ring | tree | apf | rigid | a graph name from params.graphs. Raises ValueError
    (TopologyError) naming the problem for an unknown name or an invalid graph."""
    offsets = np.asarray(offsets, float).reshape(-1, 3)
    if name == "rigid":
        return RigidFollow(params, offsets)
    if name == "apf":
        return ApfFollow(params, offsets)
    topo = Topology.named(name, offsets.shape[0], params.graphs)
    return ImpedanceCascade(params, offsets, topo)
