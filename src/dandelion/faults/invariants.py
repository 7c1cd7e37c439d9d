"""What must hold on every tick of every campaign session, and the bounds it is held to.

Positions are the drone model's true ones (not what mocap reported); the hand is the scripted hand's true
position. Limits come from the session's SwarmParams (the safety filter's, on setpoints) minus a stated
tracking allowance, because a drone lags its setpoint.
"""
from dataclasses import dataclass
import math
from typing import Dict, List

import numpy as np

from dandelion.sim.commander import STABILIZE_TIMEOUT_S, SHUTDOWN_TIMEOUT_S

INVARIANTS = (
    "core_exception",        # the core raised (the node would log it and land)
    "nonfinite_setpoint",    # a commanded setpoint row with NaN/Inf position, velocity, acceleration or yaw
    "drone_separation",      # two airborne drones closer than min_drone_separation_m − allowance (not in EMERGENCY)
    "hand_separation",       # an airborne drone closer to the hand than min_hand_separation_m − allowance
    "geofence",              # a setpoint outside the box, or an airborne drone beyond it by more than the margin
    "setpoint_watchdog",     # a reachable streamed drone flying on a setpoint older than the level-out timeout
    "landing_bound",         # not motors-off within the bound after an emergency stop or a session's end
    "dropped_relaunched",    # a drone taken out of the swarm was taken off again in the same session
    "haptics_to_lost_drone",  # the haptics addressed a drone after its link was reported down
)


@dataclass(frozen=True)
class Bounds:
    """The numbers the invariants use (m, s)."""
    drone_separation_m: float
    hand_separation_m: float
    tracking_allowance_m: float
    geofence_margin_m: float
    watchdog_s: float
    emergency_s: float
    land_s: float
    lost_link_s: float

    @classmethod
    def from_params(cls, params, period_s: float, allowance_m: float = 0.05) -> "Bounds":
        s = params.control.safety
        return cls(drone_separation_m=s.min_drone_separation_m - allowance_m,
                   hand_separation_m=s.min_hand_separation_m - allowance_m,
                   tracking_allowance_m=allowance_m, geofence_margin_m=0.10,
                   watchdog_s=STABILIZE_TIMEOUT_S,
                   emergency_s=2.5 * period_s,
                   land_s=params.machine.land_timeout_s + 2.5 * period_s,
                   lost_link_s=SHUTDOWN_TIMEOUT_S + 2.5 * period_s)

    def as_dict(self) -> Dict[str, float]:
        return dict(self.__dict__)


class Checker:
    """Collects violations; each (invariant, drone or pair) counts once per episode (while it lasts)."""

    def __init__(self, bounds: Bounds, lo, hi):
        self.b = bounds
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.violations: List[dict] = []
        self._open = set()
        self.min_drone_m = math.inf
        self.min_hand_m = math.inf
        self.min_lost_hand_m = math.inf
        self.min_lost_drone_m = math.inf

    def flag(self, name: str, key, t: float, detail: str, active: bool = True):
        k = (name, key)
        if not active:
            self._open.discard(k)
            return
        if k not in self._open:
            self._open.add(k)
            self.violations.append({"invariant": name, "t_s": round(t, 3), "detail": detail})

    def setpoints(self, t: float, sp, commanded):
        rows = np.flatnonzero(commanded)
        if not len(rows):
            return
        arrays = (sp.position[rows], sp.velocity[rows], sp.acceleration[rows], sp.yaw_deg[rows, None])
        bad = ~np.all([np.all(np.isfinite(a), axis=1) for a in arrays], axis=0)
        for i in rows[bad]:
            self.flag("nonfinite_setpoint", int(i), t, f"drone {i}: {sp.position[i].tolist()}")
        p = sp.position[rows]
        out = np.any((p < self.lo - 1e-9) | (p > self.hi + 1e-9), axis=1)
        for i in rows[out]:
            self.flag("geofence", ("sp", int(i)), t, f"drone {i}: setpoint {np.round(sp.position[i], 3).tolist()}")

    def episodes(self, name: str, t: float, now_bad: Dict[object, str]):
        """The keys of ``name`` that are violated now (key -> detail): new ones are recorded, the others'
        episodes end."""
        if not now_bad and not self._open:
            return
        for k in [k for k in self._open if k[0] == name and k[1] not in now_bad]:
            self._open.discard(k)
        for key, detail in now_bad.items():
            self.flag(name, key, t, detail)

    def poses(self, t: float, pos, airborne, hand, emergency: bool, reachable=None, steered=None):
        """pos (N, 3) true drone positions, airborne (N,), hand (3,) where the hand is as far as anyone can
        know; reachable (N,): drones whose link works. A drone nothing can reach (lost link: its firmware
        levels it out and cuts its motors) is held to the drone–drone limit by the drones the core streams
        setpoints to (steered (N,)), which can avoid it; its distance to the hand and the fence, and to a
        drone the high-level commander takes straight up or down, is beyond the system: recorded as
        min_lost_hand_m and min_lost_drone_m."""
        reach = np.ones(len(pos), bool) if reachable is None else np.asarray(reachable, bool)
        steered = reach if steered is None else np.asarray(steered, bool) & reach
        lost = np.flatnonzero(airborne & ~reach)
        if len(lost):
            self.min_lost_hand_m = min(self.min_lost_hand_m,
                                       float(np.sqrt(((pos[lost] - hand) ** 2).sum(axis=1)).min()))
        idx = np.flatnonzero(airborne)
        bad_dd, bad_dh, bad_fence = {}, {}, {}
        if len(idx) >= 2:
            p = pos[idx]
            d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))
            d[np.diag_indices(len(idx))] = np.inf
            dmin = float(d.min())
            if not emergency:
                self.min_drone_m = min(self.min_drone_m, dmin)
            if not emergency and dmin < self.b.drone_separation_m:
                for a, c in zip(*np.nonzero(np.triu(d < self.b.drone_separation_m))):
                    key = (int(idx[a]), int(idx[c]))
                    ra, rc = reach[key[0]], reach[key[1]]
                    if not ((ra and rc) or (not ra and steered[key[1]]) or (not rc and steered[key[0]])):
                        self.min_lost_drone_m = min(self.min_lost_drone_m, float(d[a, c]))
                        continue
                    bad_dd[key] = f"drones {key}: {d[a, c]:.3f} m"
        idx = idx[reach[idx]]
        if len(idx):
            dh = np.sqrt(((pos[idx] - hand) ** 2).sum(axis=1))
            if not emergency:
                self.min_hand_m = min(self.min_hand_m, float(dh.min()))
                for j in np.flatnonzero(dh < self.b.hand_separation_m):
                    bad_dh[int(idx[j])] = f"drone {idx[j]}: {dh[j]:.3f} m from the hand"
            m = self.b.geofence_margin_m
            # Not the floor side: a landing drone passes below the fence's lowest setpoint height.
            outside = np.any(pos[idx, :2] < self.lo[:2] - m, axis=1) | np.any(pos[idx] > self.hi + m, axis=1)
            for j in np.flatnonzero(outside):
                bad_fence[("pose", int(idx[j]))] = f"drone {idx[j]} at {np.round(pos[idx[j]], 3).tolist()}"
        self.episodes("drone_separation", t, bad_dd)
        self.episodes("hand_separation", t, bad_dh)
        if bad_fence:
            for k, v in bad_fence.items():
                self.flag("geofence", k, t, v)

    def summary_counts(self) -> Dict[str, int]:
        out = {k: 0 for k in INVARIANTS}
        for v in self.violations:
            out[v["invariant"]] += 1
        return out
