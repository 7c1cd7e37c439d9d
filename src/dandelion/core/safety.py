"""The safety filter applied to every setpoint before it leaves the swarm node.

In order: (1) reject non-finite input — a drone whose position setpoint is NaN/Inf holds its last good
setpoint, else its current position, else the geofence centre; non-finite velocity/acceleration feed-forward
becomes zero; (2) speed and acceleration limits: the setpoint moves at most v_max·dt per call, the velocity
feed-forward is capped at v_max and changes by at most a_max·dt per call, the acceleration feed-forward is
capped at a_max; (3) separation: near a hand the setpoint's closing speed on it (its velocity feed-forward
toward the hand less the hand's own speed away from it; its step since the last one toward the hand likewise,
or, for a setpoint built on that hand's measurement, less the hand's own step away) is held to
sqrt(2 hand_brake_m_s2 d), d the distance of the drone or of the setpoint (the nearer) to the hand's keep-out
sphere, so that the drone has room to stop before it rather than arrive at it at speed; setpoints closer than
min_hand_separation_m to the hand are pushed radially out (for a row the hand comes at, further by the hand's
closing speed times hand_lead_s: the drone lags the setpoint the moving sphere pushes), pairs of drones closer
than min_drone_separation_m
are pushed apart symmetrically (a pushed row or pair keeps no feed-forward toward the hand or into each other);
(4) the geofence box (last, so the output is always inside it). Every intervention is reported as a
human-readable string.

The common case — nothing to do — is settled by a screen of a few whole-array operations (``_all_clear``)
that returns the setpoints unchanged; anything the screen cannot clear, with margins wider than the
rounding of the two tests, goes through the full filter, so the output is the same either way."""
import math

import numpy as np

from dandelion.core.dynamics import DroneModelParams
from dandelion.core.params import SafetyParams
from dandelion.core.setpoint import Setpoints


SMALL_N = 8     # up to this many drones the all-clear screen runs on plain floats
OBSTACLE_FACTOR = 2.0   # a drone out of the swarm is kept this many min_drone_separation_m away


def _norm(a):
    """Row norms of an (N, 3) array (np.linalg.norm's overhead dominates at these sizes)."""
    return np.sqrt((a * a).sum(axis=1))


def _rows(mask):
    """Indices of True rows; the common all-clear case costs one reduction."""
    return np.flatnonzero(mask) if mask.any() else ()


def _limit_change(x, last, lim):
    """Rate limit, in place: each row of x (N, 3) that is more than lim (Euclidean) from the same row of
    last is moved back onto that distance along its change. Returns (limited rows, change norms); the
    1e-9 relative margin lets a change exactly at the limit through untouched."""
    step = x - last
    sn = _norm(step)
    rows = _rows(sn > lim * (1 + 1e-9))
    for i in rows:
        x[i] = last[i] + step[i] * (lim / sn[i])
    return rows, sn


class SafetyFilter:
    def __init__(self, params: SafetyParams = SafetyParams()):
        self.params = params.safety if hasattr(params, "safety") else params
        self.lo = np.asarray(self.params.geofence_min_m, float)
        self.hi = np.asarray(self.params.geofence_max_m, float)
        self._last_pos = None
        self._last_vel = None
        self._last_hands = None   # (H, 3) the hand positions of the last call, as given (NaN rows kept)
        self.counts = {}
        self.notes = []           # (kind, message) of every intervention of the last call
        self._screen = None       # (n, dt_s, buffer (5, n, 3), limits (4, 1), hand limit, pair limit, no-self)
        self._small = None        # (dt_s, squared limits..., geofence lo xyz, hi xyz) for _all_clear_small
        # A drone tracking a setpoint that slows down at a (no acceleration feed-forward) runs a / ω² ahead of
        # it (its closed loop, dandelion.core.dynamics): the braking keeps that much more room.
        self.brake_lead_m = self.params.hand_brake_m_s2 / DroneModelParams().omega_xy ** 2

    def reset(self):
        self._last_pos = self._last_vel = self._last_hands = None

    def last_output(self):
        """(position (N, 3), velocity (N, 3)) of the last output, copies; (None, None) after a reset."""
        if self._last_pos is None or self._last_vel is None:
            return None, None
        return self._last_pos.copy(), self._last_vel.copy()

    def set_last_output(self, position, velocity):
        """Replace what the rate limits measure the next setpoints from (a caller that filters a changing
        set of drones keeps each drone's last output itself). A NaN row has no last output: its drone is not
        rate-limited on the next call, as after a reset."""
        self._last_pos = np.array(position, float).reshape(-1, 3)
        self._last_vel = np.array(velocity, float).reshape(-1, 3)

    def _note(self, out, kind, msg):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.notes.append((kind, msg))
        out.append(msg)

    def _all_clear(self, setpoints: Setpoints, hand_pos, dt_s, drone_pos=None, lead_m=0.0) -> bool:
        """True when the full filter would change nothing and report nothing: everything finite, the
        previous setpoint known, every limit met with a margin of 1e-9 relative (far wider than the
        rounding difference between squared and plain norms, or the Gram-matrix distances), inside the
        geofence. Non-finite values fail the comparisons (NaN compares false) and so are never cleared.
        lead_m: how far the hand's keep-out may be grown for its motion (at most hand_lead_s × its speed)."""
        last, last_v = self._last_pos, self._last_vel
        pos, vel, acc = setpoints.position, setpoints.velocity, setpoints.acceleration
        if (last is None or last_v is None or last.shape != pos.shape or last_v.shape != vel.shape
                or vel.shape != pos.shape or acc.shape != pos.shape or hand_pos is None
                or dt_s is None or not (math.isfinite(dt_s) and dt_s > 0)):
            return False
        n = pos.shape[0]
        if drone_pos is not None:
            drone_pos = np.asarray(drone_pos, float)
            if drone_pos.shape != pos.shape:
                return False
        if n <= SMALL_N:
            return self._all_clear_small(pos, vel, acc, last, last_v, setpoints.yaw_deg, hand_pos, dt_s,
                                         drone_pos, lead_m)
        yaw = setpoints.yaw_deg
        if not math.isfinite(yaw.sum()):
            return False
        hand = np.asarray(hand_pos, float).reshape(3)
        scr = self._screen
        if scr is None or scr[0] != n or scr[1] != dt_s:
            p, m = self.params, 1e-9
            lim = np.array([[p.v_max_m_s ** 2], [(p.v_max_m_s * dt_s) ** 2], [(p.a_max_m_s2 * dt_s) ** 2],
                            [p.a_max_m_s2 ** 2]]) * (1 - m)
            no_self = np.zeros((n, n))
            np.fill_diagonal(no_self, np.inf)
            scr = self._screen = (n, dt_s, np.empty((5, n, 3)), lim, (p.min_hand_separation_m * (1 + m)) ** 2,
                                  (p.min_drone_separation_m * (1 + m)) ** 2, no_self)
        _, _, b, lim, hand_lim, pair_lim, no_self = scr
        if lead_m > 0.0:
            hand_lim = ((self.params.min_hand_separation_m + lead_m) * (1 + 1e-9)) ** 2
        b[0] = vel
        np.subtract(pos, last, out=b[1])           # setpoint step
        np.subtract(vel, last_v, out=b[2])         # velocity change
        b[3] = acc
        np.subtract(pos, hand, out=b[4])           # offset from the hand
        sq = (b * b).sum(axis=2)                   # (5, N) squared norms
        if not ((sq[:4] <= lim).all() and (sq[4] >= hand_lim).all()):
            return False
        if not ((pos >= self.lo).all() and (pos <= self.hi).all()):
            return False
        if not self._brake_clear(sq, hand, drone_pos, dt_s):
            return False
        if n > 1:
            if n <= 16:
                d = pos[:, None, :] - pos[None, :, :]
                d2 = (d * d).sum(axis=2)
            else:
                c = pos - pos.mean(axis=0)
                sq_c = (c * c).sum(axis=1)
                d2 = sq_c[:, None] + sq_c[None, :] - 2.0 * (c @ c.T)
            if not (d2 + no_self).min() >= pair_lim:
                return False
        return True

    def _brake_clear(self, sq, hand, drone_pos, dt_s) -> bool:
        """The screen's braking test (numpy path): no row moves (feed-forward or step) faster than the bound
        allows at its distance, tested on the whole speed (the full filter bounds only the part toward the
        hand), so a cleared row is never braked."""
        p = self.params
        d = np.sqrt(sq[4])
        if drone_pos is not None:
            dd = drone_pos - hand
            d = np.fmin(d, np.sqrt((dd * dd).sum(axis=1)))
        room = 2.0 * p.hand_brake_m_s2 * (d - p.min_hand_separation_m - self.brake_lead_m) * (1 - 1e-9)
        return bool((np.maximum(sq[0], sq[1] / (dt_s * dt_s)) <= room).all())

    def _all_clear_small(self, pos, vel, acc, last, last_v, yaw, hand_pos, dt_s, drone_pos=None,
                         lead_m=0.0) -> bool:
        """_all_clear on plain floats, for a few drones (where numpy's per-call overhead dominates): the same
        tests with the same margins; NaN compares false, so non-finite input is never cleared."""
        hx, hy, hz = np.asarray(hand_pos, float).reshape(3).tolist()
        if not all(map(math.isfinite, yaw.tolist())):
            return False
        lim = self._small
        if lim is None or lim[0] != dt_s:
            p, m = self.params, 1e-9
            lim = self._small = (dt_s, p.v_max_m_s ** 2 * (1 - m), (p.v_max_m_s * dt_s) ** 2 * (1 - m),
                                 (p.a_max_m_s2 * dt_s) ** 2 * (1 - m), p.a_max_m_s2 ** 2 * (1 - m),
                                 (p.min_hand_separation_m * (1 + m)) ** 2, (p.min_drone_separation_m * (1 + m)) ** 2,
                                 *self.lo.tolist(), *self.hi.tolist())
        _, v2, s2, dv2, a2, h2, d2, lx, ly, lz, ux, uy, uz = lim
        if lead_m > 0.0:
            h2 = ((self.params.min_hand_separation_m + lead_m) * (1 + 1e-9)) ** 2
        pts = pos.tolist()
        brake2, r, inv_dt2 = 2.0 * self.params.hand_brake_m_s2 * (1 - 1e-9), \
            self.params.min_hand_separation_m + self.brake_lead_m, 1.0 / (dt_s * dt_s)
        drones = pts if drone_pos is None else np.asarray(drone_pos, float).tolist()
        for (px, py, pz), (vx, vy, vz), (ax, ay, az), (qx, qy, qz), (wx, wy, wz), (dx, dy, dz) in zip(
                pts, vel.tolist(), acc.tolist(), last.tolist(), last_v.tolist(), drones):
            sv = vx * vx + vy * vy + vz * vz
            ss = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
            sh = (px - hx) ** 2 + (py - hy) ** 2 + (pz - hz) ** 2
            if not (sv <= v2 and ss <= s2
                    and (vx - wx) ** 2 + (vy - wy) ** 2 + (vz - wz) ** 2 <= dv2
                    and ax * ax + ay * ay + az * az <= a2
                    and sh >= h2
                    and lx <= px <= ux and ly <= py <= uy and lz <= pz <= uz):
                return False
            # the braking bound (see _brake_clear); a NaN drone position leaves the setpoint's distance
            dh = math.sqrt(min(sh, (dx - hx) ** 2 + (dy - hy) ** 2 + (dz - hz) ** 2))
            if not max(sv, ss * inv_dt2) <= brake2 * (dh - r):
                return False
        for i, (px, py, pz) in enumerate(pts):
            for qx, qy, qz in pts[i + 1:]:
                if not (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 >= d2:
                    return False
        return True

    def _keep_off(self, pos, fixed, msgs):
        """Push every other row out to OBSTACLE_FACTOR × min_drone_separation_m from each fixed row, in place:
        neither the obstacle (drifting, falling) nor the drone avoiding it (lagging its setpoint) is where a
        setpoint says, so it gets a wider berth than a drone of the swarm."""
        r = self.params.min_drone_separation_m * OBSTACLE_FACTOR
        for i in np.flatnonzero(fixed):
            d = pos - pos[i]
            dn = _norm(d)
            for j in np.flatnonzero((dn < r) & ~fixed):
                u = d[j] / dn[j] if dn[j] > 1e-9 else np.array([0.0, 1.0, 0.0])
                pos[j] = pos[i] + u * r
                self._note(msgs, "separation", f"drone {j + 1}: {dn[j]:.3f} m from drone {i + 1} (out of the "
                           f"swarm), pushed to {r:.2f} m")

    def _brake_toward_hands(self, pos, vel, acc, last, drone_pos, hands, dt, names, msgs, fixed=None,
                            hand_vels=None, hand_steps=None, built=None):
        """In place: each row's closing speed on each hand at most sqrt(2 hand_brake_m_s2 d), d the distance
        to the keep-out sphere of the drone or of the setpoint, whichever is nearer (a drone ahead of its
        setpoint has less room than the setpoint). Two closing speeds are bounded:
        - the velocity feed-forward toward the hand less the speed at which the hand moves away from the row
          (hand_vels (H, 3) m/s; None or a NaN row: the hand taken as still; a hand moving toward the row
          counts as still, so it never loosens the bound);
        - the step from the last setpoint toward the hand, less the speed at which the hand moves away
          (as above); for a row built on that hand (built (H, N) bool: the row is the measured hand plus an
          offset, as the follow controllers make it) less the hand's own step away from the row instead
          (hand_steps (H, 3) m since the last call; NaN, or an unknown velocity: as for other rows), plus
          the hand's speed toward the row (an approaching hand still does not loosen the bound). Such a
          setpoint carries the hand measurement's noise in every step; measured against the hand's own step
          the noise cancels, where against its smoothed velocity it shows as closing at a few tenths of a
          m/s. A row not built on the hand does not carry that noise and is measured as before.
        A bounded row's acceleration feed-forward loses its part toward the hand. Without such a bound a
        setpoint arrives at the sphere at full approach speed and the drone overshoots into it on its own
        momentum. names: how each hand is called in the messages."""
        p = self.params
        r, a_b = p.min_hand_separation_m, p.hand_brake_m_s2
        lead = self.brake_lead_m
        stepped = last is not None and dt is not None
        n = len(pos)
        for k, hand in enumerate(hands):
            # From where the setpoint is (its last output; this one's step is what is bounded) and the drone.
            base = np.where(np.isfinite(last), last, pos) if stepped else pos
            off = base - hand
            d_sp = _norm(off)
            d_dr = _norm(drone_pos - hand)
            d = np.maximum(0.0, np.fmin(d_sp, d_dr) - r - lead)
            allow = np.sqrt(2.0 * a_b * d)
            u = off / np.maximum(d_sp, 1e-9)[:, None]
            hv = None if hand_vels is None else hand_vels[k]
            known = hv is not None and bool(np.all(np.isfinite(hv)))
            # The hand's speed away from each row (along −u); negative: toward it.
            away = -(u @ hv) if known else np.zeros(n)
            v_in = -(vel * u).sum(axis=1) - np.maximum(0.0, away)
            if stepped:
                s_in = -((pos - base) * u).sum(axis=1) / dt - np.maximum(0.0, away)
                hs = None if hand_steps is None else hand_steps[k]
                if (built is not None and built[k].any() and known and hs is not None
                        and bool(np.all(np.isfinite(hs)))):
                    # Less the hand's own step away instead of max(0, away); plus min(0, away): together +away.
                    s_in = np.where(built[k], s_in + (u @ hs) / dt + away, s_in)
                s_in = np.where(np.isfinite(s_in), s_in, 0.0)
            else:
                s_in = np.zeros(n)
            over = ((v_in > allow * (1 + 1e-9)) | (s_in > allow * (1 + 1e-9))) & (d_sp > 1e-9)
            if fixed is not None:
                over &= ~fixed
            for i in _rows(over):
                if v_in[i] > allow[i]:
                    vel[i] += (v_in[i] - allow[i]) * u[i]
                    inward = float(acc[i] @ u[i])
                    if inward < 0.0:
                        acc[i] -= inward * u[i]
                if s_in[i] > allow[i]:
                    pos[i] += (s_in[i] - allow[i]) * dt * u[i]
                self._note(msgs, "brake", f"drone {i + 1}: {max(v_in[i], s_in[i]):.2f} m/s toward {names[k]} "
                           f"{d[i]:.3f} m from its keep-out, limited to {allow[i]:.2f} m/s")

    def _lead(self, d, dn, vel, hand_vel, built):
        """The keep-out's growth (N,) m for a hand whose velocity is hand_vel (3,) m/s (None or NaN: none): a
        hand that comes at a row (d (N, 3) from the hand to it, dn its norms) at a speed c more than the row's
        own velocity carries it away grows that row's sphere by hand_lead_s × c. A setpoint held on the sphere
        moves with it, and a drone lags a moving setpoint (in position mode by about 2ζ/ω × the speed: 0.51 s
        for the drone model), so without it the drone ends that far inside. Rows built on the hand (built (N,)
        bool) move with it: none."""
        if self.params.hand_lead_s <= 0.0 or hand_vel is None or not bool(np.all(np.isfinite(hand_vel))):
            return None
        u = d / np.maximum(dn, 1e-9)[:, None]
        closing = u @ hand_vel - np.maximum(0.0, (vel * u).sum(axis=1))
        lead = self.params.hand_lead_s * np.maximum(0.0, closing)
        if built is not None:
            lead = np.where(built, 0.0, lead)
        return np.where(np.isfinite(lead), lead, 0.0)

    def _keep_off_hands(self, pos, vel, acc, hands, names, msgs, fixed=None, lead_vels=None, built=None):
        """Push every row (but fixed ones) radially out to min_hand_separation_m from each hand, in place; a
        row the hand comes at further, by its lead (_lead; lead_vels (H, 3) the hands' velocities, built (H, N)
        the rows built on each). A pushed row's feed-forward loses its component toward the hand: a setpoint
        held on the keep-out sphere while its velocity still points in would have the drone fly on past it,
        into the sphere."""
        r = self.params.min_hand_separation_m
        for k, hand in enumerate(hands):
            d = pos - hand
            dn = _norm(d)
            lead = None if lead_vels is None else self._lead(d, dn, vel, lead_vels[k],
                                                             None if built is None else built[k])
            radius = r if lead is None else r + lead
            close = dn < radius if fixed is None else (dn < radius) & ~fixed
            for i in _rows(close):
                u = d[i] / dn[i] if dn[i] > 1e-9 else np.array([0.0, 0.0, 1.0])
                ri = r if lead is None else float(radius[i])
                pos[i] = hand + u * ri
                for ff in (vel, acc):
                    inward = float(ff[i] @ u)
                    if inward < 0.0:
                        ff[i] -= inward * u
                why = "" if ri == r else f" ({r:.2f} m and a lead of {ri - r:.3f} m: {names[k]} comes at it)"
                self._note(msgs, "hand", f"drone {i + 1}: {dn[i]:.3f} m from {names[k]}, pushed out to "
                           f"{ri:.2f} m{why}")

    def apply(self, setpoints: Setpoints, drone_pos, hand_pos, dt_s, fixed=None, hand_vel=None,
              hand_rows=None, lead_vel=None) -> tuple:
        """(filtered Setpoints, violations). drone_pos (N, 3) m, hand_pos (3,) m (may be NaN: then the hand
        separation is skipped and reported), dt_s the time since the previous call (s). fixed (N,) bool:
        rows that are obstacles, not setpoints (drones out of the swarm, at their measured positions): the
        other rows are pushed out to OBSTACLE_FACTOR × min_drone_separation_m from them, the obstacles do not
        move; their own rows are not meant to be sent. hand_vel m/s, the hands' measured velocities, (3,)
        for one hand or (H, 3) in the rows of hand_pos (None, or a NaN row: that hand taken as still): the
        braking bounds a drone's speed toward a hand less the speed at which that hand moves away from it (a
        drone trailing a hand that recedes closes on it at the difference); a hand moving toward a drone is
        not counted, so it never loosens the bound. hand_rows (N,) int: for each setpoint row, the row of
        hand_pos (0 for one hand) it is built on — the measured hand plus an offset, as the follow
        controllers make it — or −1 (None: no row is). The step of such a row is measured against that
        hand's own step while the hand's velocity is known (the filter keeps each call's hand positions, so
        keep a hand in the same row of hand_pos from call to call). lead_vel, in the shape of hand_vel (default:
        hand_vel): the hands' velocities the keep-out's lead is grown by (hand_lead_s; a hand whose samples are
        held back does not move, one whose velocity is unknown, None or NaN, gets none), apart from hand_vel
        because the braking may only take a velocity it can trust to loosen its bound."""
        self.notes = []
        if lead_vel is None:
            lead_vel = hand_vel
        if fixed is not None and np.any(fixed):
            return self._apply_full(setpoints, drone_pos, hand_pos, dt_s, np.asarray(fixed, bool), hand_vel,
                                    hand_rows, lead_vel)
        if hand_pos is not None and np.size(hand_pos) > 3:
            return self._apply_full(setpoints, drone_pos, hand_pos, dt_s, None, hand_vel, hand_rows, lead_vel)
        lead_m = 0.0
        if lead_vel is not None and self.params.hand_lead_s > 0.0:
            lv = np.asarray(lead_vel, float).reshape(-1)
            if lv.size == 3 and bool(np.all(np.isfinite(lv))):
                lead_m = self.params.hand_lead_s * float(np.sqrt(lv @ lv))
        if self._all_clear(setpoints, hand_pos, dt_s, drone_pos, lead_m):
            pos, vel = setpoints.position, setpoints.velocity
            self._last_pos = pos.copy()
            self._last_vel = vel.copy()
            self._last_hands = np.array(hand_pos, float).reshape(-1, 3)
            return Setpoints._owned(pos.copy(), vel.copy(), setpoints.acceleration.copy(), setpoints.mode,
                                    setpoints.yaw_deg.copy()), []
        return self._apply_full(setpoints, drone_pos, hand_pos, dt_s, None, hand_vel, hand_rows, lead_vel)

    def _apply_full(self, setpoints: Setpoints, drone_pos, hand_pos, dt_s, fixed=None, hand_vel=None,
                    hand_rows=None, lead_vel=None) -> tuple:
        """apply() without the all-clear screen: every step of the filter, in order."""
        p = self.params
        msgs = []
        n = setpoints.n
        pos = setpoints.position.copy()
        vel = setpoints.velocity.copy()
        acc = setpoints.acceleration.copy()
        drone_pos = np.asarray(drone_pos, float).reshape(-1, 3) if drone_pos is not None else np.full((n, 3), np.nan)
        if drone_pos.shape[0] != n:
            drone_pos = np.full((n, 3), np.nan)
        last = self._last_pos if self._last_pos is not None and self._last_pos.shape == pos.shape else None
        last_v = self._last_vel if self._last_vel is not None and self._last_vel.shape == vel.shape else None
        centre = (self.lo + self.hi) / 2

        # (1) non-finite input never becomes a setpoint
        all_finite = bool(np.isfinite(pos).all() and np.isfinite(vel).all() and np.isfinite(acc).all())
        bad = np.zeros(n, bool) if all_finite else ~np.all(np.isfinite(pos), axis=1)
        for i in _rows(bad):
            if last is not None and np.all(np.isfinite(last[i])):
                pos[i], why = last[i], "holding the last good setpoint"
            elif np.all(np.isfinite(drone_pos[i])):
                pos[i], why = drone_pos[i], "holding the current position"
            else:
                pos[i], why = centre, "no last setpoint or pose: using the geofence centre"
            vel[i] = 0.0
            acc[i] = 0.0
            self._note(msgs, "nonfinite", f"drone {i + 1}: non-finite position setpoint rejected, {why}")
        for name, arr in (() if all_finite else (("velocity", vel), ("acceleration", acc))):
            badv = ~np.all(np.isfinite(arr), axis=1)
            for i in _rows(badv):
                arr[i] = 0.0
                self._note(msgs, "nonfinite", f"drone {i + 1}: non-finite {name} feed-forward set to zero")
        dt = float(dt_s) if dt_s is not None and np.isfinite(dt_s) and dt_s > 0 else None
        if dt_s is not None and dt is None:
            self._note(msgs, "dt", f"bad dt_s {dt_s!r}: rate limits skipped this call")

        # (2) speed and acceleration limits
        vn = _norm(vel)
        for i in _rows(vn > p.v_max_m_s):
            vel[i] *= p.v_max_m_s / vn[i]
            self._note(msgs, "speed", f"drone {i + 1}: velocity feed-forward {vn[i]:.2f} m/s capped at "
                       f"{p.v_max_m_s:.2f} m/s")
        if dt is not None and last is not None:
            rows, sn = _limit_change(pos, last, p.v_max_m_s * dt)
            for i in rows:
                self._note(msgs, "speed", f"drone {i + 1}: setpoint jump {sn[i] / dt:.2f} m/s limited to "
                           f"{p.v_max_m_s:.2f} m/s")
        if dt is not None and last_v is not None:
            rows, dn = _limit_change(vel, last_v, p.a_max_m_s2 * dt)
            for i in rows:
                self._note(msgs, "accel", f"drone {i + 1}: velocity change {dn[i] / dt:.1f} m/s² limited to "
                           f"{p.a_max_m_s2:.1f} m/s²")
        an = _norm(acc)
        for i in _rows(an > p.a_max_m_s2):
            acc[i] *= p.a_max_m_s2 / an[i]
            self._note(msgs, "accel", f"drone {i + 1}: acceleration feed-forward {an[i]:.1f} m/s² capped at "
                       f"{p.a_max_m_s2:.1f} m/s²")

        # (3) separation from the hand(s), then between drones
        all_hands = np.empty((0, 3)) if hand_pos is None else np.array(hand_pos, float).reshape(-1, 3)
        last_hands, self._last_hands = self._last_hands, (None if hand_pos is None else all_hands.copy())
        seen = np.all(np.isfinite(all_hands), axis=1)
        hands = all_hands[seen]
        several = hand_pos is not None and np.size(hand_pos) > 3
        names = [f"hand {k + 1}" if several else "the hand" for k in np.flatnonzero(seen)]
        if not len(hands):
            self._note(msgs, "hand", "hand position unknown: hand separation not enforced")
        else:
            hv = None if hand_vel is None else np.asarray(hand_vel, float).reshape(-1, 3)
            hv = hv[seen] if hv is not None and len(hv) == len(all_hands) else None
            # Each hand's step since the last call, where it was in the same row then (NaN: unknown).
            steps = ((all_hands - last_hands)[seen] if last_hands is not None
                     and last_hands.shape == all_hands.shape else None)
            built = None
            if hand_rows is not None and steps is not None and np.size(hand_rows) == n:
                rows_on = np.asarray(hand_rows).reshape(n)
                built = np.array([rows_on == k for k in np.flatnonzero(seen)]).reshape(len(hands), n)
            self._brake_toward_hands(pos, vel, acc, last, drone_pos, hands, dt, names, msgs, fixed, hv, steps,
                                     built)
            lv = None if lead_vel is None else np.asarray(lead_vel, float).reshape(-1, 3)
            lv = lv[seen] if lv is not None and len(lv) == len(all_hands) else None
            on = None
            if hand_rows is not None and np.size(hand_rows) == n:
                rows_on = np.asarray(hand_rows).reshape(n)
                on = np.array([rows_on == k for k in np.flatnonzero(seen)]).reshape(len(hands), n)
            self._keep_off_hands(pos, vel, acc, hands, names, msgs, lead_vels=lv, built=on)
        if fixed is not None:
            pos[fixed] = setpoints.position[fixed]        # obstacles stay where they are
            self._keep_off(pos, fixed, msgs)
        else:
            fixed = np.zeros(n, bool)
        if n > 1:
            for _ in range(4):   # a few relaxation sweeps settle clusters of three or more
                # Squared distances from the Gram matrix: O(N²) scalars instead of an (N, N, 3) difference
                # array; the pairs found are re-measured exactly below.
                c = pos - pos.mean(axis=0)
                sq = (c * c).sum(axis=1)
                d2 = sq[:, None] + sq[None, :] - 2.0 * (c @ c.T)
                close = d2 < (p.min_drone_separation_m * (1 - 1e-9)) ** 2 + 1e-12
                np.fill_diagonal(close, False)
                if not close.any():
                    break
                ii, jj = np.nonzero(np.triu(close))
                if len(ii) == 0:
                    break
                for i, j in zip(ii, jj):
                    dij = pos[i] - pos[j]
                    dn = float(np.linalg.norm(dij))
                    if dn >= p.min_drone_separation_m * (1 - 1e-9):
                        continue            # the Gram-matrix test's rounding: not actually too close
                    if fixed[i] or fixed[j]:
                        continue            # obstacles: _keep_off, before and after these sweeps
                    u = dij / dn if dn > 1e-9 else np.array([0.0, 1.0, 0.0])
                    push = (p.min_drone_separation_m - dn) / 2
                    pos[i] += u * push
                    pos[j] -= u * push
                    # As off a hand: a pair held at the minimum whose feed-forward still points one at the
                    # other has the drones, lagging their setpoints, fly on into each other. Each row loses its
                    # part toward the other (never more speed or acceleration than it had).
                    for ff in (vel, acc):
                        toward_j, toward_i = float(ff[i] @ u), float(ff[j] @ u)
                        if toward_j < 0.0:
                            ff[i] -= toward_j * u
                        if toward_i > 0.0:
                            ff[j] -= toward_i * u
                    self._note(msgs, "separation", f"drones {i + 1} and {j + 1}: {dn:.3f} m apart, pushed to "
                               f"{p.min_drone_separation_m:.2f} m")

        if fixed.any():
            self._keep_off(pos, fixed, msgs)
        if several and len(hands):
            # With several hands a push away from one drone or hand can land in another hand: once more.
            self._keep_off_hands(pos, vel, acc, hands, names, msgs, fixed, lead_vels=lv, built=on)

        # (4) geofence (last: the output is always inside the box)
        clipped = np.minimum(np.maximum(pos, self.lo), self.hi)
        out = np.any(clipped != pos, axis=1)
        for i in _rows(out):
            self._note(msgs, "geofence", f"drone {i + 1}: setpoint {np.round(pos[i], 3).tolist()} outside the "
                       f"geofence, clipped")
            # Moving into the fence wall: no velocity/acceleration pushing further out.
            vel[i] = np.where((clipped[i] != pos[i]), 0.0, vel[i])
            acc[i] = np.where((clipped[i] != pos[i]), 0.0, acc[i])
        pos = clipped
        self._last_pos = pos.copy()
        self._last_vel = vel.copy()
        yaw = setpoints.yaw_deg
        if not np.isfinite(yaw).all():
            yaw = np.where(np.isfinite(yaw), yaw, 0.0)
            self._note(msgs, "nonfinite", "non-finite yaw set to 0")
        return Setpoints(pos, velocity=vel, acceleration=acc, mode=setpoints.mode, yaw_deg=yaw), msgs
