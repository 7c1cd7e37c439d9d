"""The campaign's invariants checked after the fact on one session recorded through the whole ROS stack.

Pure (numpy only): the input is a ``SessionRecord`` of arrays that ``dandelion.ros.fault_bag`` reads out of a
session's rosbag; ``check_session`` returns the violations, named and bounded as in ``invariants.py``
(its ``Checker`` does the separation, geofence and non-finite checks, tick by tick on a common time grid).

What differs from the headless campaign, because the truth comes from a bag instead of a model:
- true positions are the software Crazyflies' own poses (the sim node's mocap, 1 mm noise), resampled onto
  a grid of ``GRID_HZ``; a drone counts as airborne above ``AIRBORNE_Z_M`` (its pad is at 0);
- the hand is the bench's true hand; from ``SWAP_SETTLE_S`` into a hand marker swap until that long after it
  ends the limits are held against the pose mocap reported (nothing can tell them apart), by the campaign's
  own rule (``held_hand``: a shorter swap is held against the true hand, overlapping swaps add up, an ended
  swap's pose stays where it was last reported); a
  drone's mocap corrupted by extra poses (``drone_masked``) is not held during the fault and for
  ``SWAP_SETTLE_S`` after;
- a drone's link state is its crazyflie node's health (``link_up``); "steered" is a drone the swarm node
  sent a setpoint within ``STEERED_S``;
- setpoint_watchdog: the crazyflie node's health says the drone flies on streamed setpoints (flight mode
  ``streaming``, not its own hold, not the high-level commander's takeoff, hover or land), its link is up,
  it is airborne, and its last setpoint is older than the firmware's level-out timeout;
- landing_bound: the emergency stop and the land go through ROS services, the crazyflie node and the radio,
  and a drone whose motors stop falls: every drone with a working link is on the floor ``EMERGENCY_S`` after
  the swarm entered EMERGENCY, and ``machine.land_timeout_s`` + ``LAND_MARGIN_S`` after the session's land
  request. A drone whose link is down then is reported apart (``unreachable_airborne``), as in the campaign.
  An emergency stop's bound runs from the bench's call (or, for a stop the swarm made itself, from its entry
  into EMERGENCY): by then every drone with a working link is on the floor with its motors off as its
  firmware reports them (``DroneHealth.flying``), and it stays so to the record's end (a stop locks a
  Crazyflie until a power cycle; a reset only lets the swarm leave EMERGENCY). A land call the swarm accepted
  has the land's bound too, unless a takeoff follows within it. Separations are not held from an emergency
  call or entry for ``EMERGENCY_S`` and while the swarm is in EMERGENCY;
- service_outcome (ROS only): every call the bench made is answered; an emergency stop takes the swarm into
  EMERGENCY within ``EMERGENCY_S``; a set_topology with a name the swarm does not know (after trimming blanks,
  as the swarm node does) is refused with a message that names it, and /dandelion/state's topology stays the
  old one until the next accepted set_topology or the record's end; one with a known name is accepted and
  /dandelion/state shows it ``TOPOLOGY_SETTLE_S`` after the answer (unless another one was accepted by then).
"""
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from dandelion.faults.campaign import SWAP_SETTLE_S, held_hand, swap_changes
from dandelion.faults.invariants import INVARIANTS, Bounds, Checker
from dandelion.faults.scenario import GOOD_TOPOLOGIES

GRID_HZ = 50.0
AIRBORNE_Z_M = 0.05          # above the pad: mocap noise (1 mm) and a drone resting on it stay far below
STEERED_S = 0.2              # a setpoint this recent: the swarm node is steering that drone
EMERGENCY_S = 1.5            # service + radio (< 0.5 s on a loaded host) + a fall from ≤ 1 m (0.45 s), rounded up
LAND_MARGIN_S = 2.0          # the land request's way through ROS, and the fall when the land timeout cuts motors
STREAMING = "streaming"      # DroneHealth.flight_mode of a drone flying on streamed setpoints
EMERGENCY = "EMERGENCY"
TAKEOFF = "TAKEOFF"
TOPOLOGY_SETTLE_S = 0.5      # an accepted set_topology shows on /dandelion/state (100 Hz) within this


@dataclass(frozen=True)
class ServiceCall:
    """One call the bench made on the swarm's services (ROS time s)."""
    t_call: float
    t_answer: float
    name: str                    # takeoff land emergency reset set_topology
    arg: Optional[str] = None    # set_topology's name, as sent
    success: Optional[bool] = None   # None: no answer (the call failed)
    message: str = ""


@dataclass
class SessionRecord:
    """One session out of its bag; times in seconds on one clock (ROS time)."""
    names: List[str]
    truth: Dict[str, Tuple[np.ndarray, np.ndarray]]          # name -> (t (T,), true position (T, 3))
    hand: Tuple[np.ndarray, np.ndarray]                       # (t (H,), true hand (H, 3))
    setpoints: Dict[str, Tuple[np.ndarray, np.ndarray]]       # name -> (stamp (K,), rows (K, 10): p, v, a, yaw)
    states: Tuple[np.ndarray, List[str]]                      # (t (S,), swarm state names)
    health: Dict[str, Tuple[np.ndarray, np.ndarray, List[str], np.ndarray]]  # (t, link_up, flight_mode, setpoint_age_s)
    t0: float                                                  # the session's start
    t_land: float                                              # the session's land request
    t1: float                                                  # the end of the record
    hand_swaps: List[Tuple[float, float, np.ndarray]] = field(default_factory=list)   # (t0, t1, offset m)
    drone_masked: List[Tuple[float, float, str]] = field(default_factory=list)         # (t0, t1, name)
    motors: Dict[str, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)     # (t, DroneHealth.flying)
    topology: Tuple[np.ndarray, List[str]] = field(default_factory=lambda: (np.zeros(0), []))  # state's topology
    services: List[ServiceCall] = field(default_factory=list)


def ros_bounds(params) -> Bounds:
    """invariants.Bounds for the ROS stack: the same separations, margin and watchdog; the emergency and
    land bounds with the ROS path's latency (module docstring)."""
    b = Bounds.from_params(params, 1.0 / params.control.follow.loop_rate_hz)
    return replace(b, emergency_s=EMERGENCY_S, land_s=params.machine.land_timeout_s + LAND_MARGIN_S)


def _step(t_query, t, values, default):
    """The latest value at or before each query time (a step function); default before the first."""
    t = np.asarray(t, float)
    k = np.searchsorted(t, t_query, side="right") - 1
    vals = np.asarray(values)
    out = np.where(k >= 0, vals[np.clip(k, 0, max(len(vals) - 1, 0))] if len(vals) else default, default)
    return out


def _interp(t_query, t, p):
    t, p = np.asarray(t, float), np.asarray(p, float).reshape(-1, 3)
    if len(t) == 0:
        return np.full((len(t_query), 3), np.nan)
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    return np.column_stack([np.interp(t_query, t, p[:, k]) for k in range(3)])


def _emergency_flags(rec: SessionRecord, grid, bound_s):
    """(in EMERGENCY, or within bound_s of an emergency call or of entering EMERGENCY) per grid time; and the
    stops' times: each emergency call, and each entry into EMERGENCY that no call made within bound_s before."""
    ts, names = np.asarray(rec.states[0], float), list(rec.states[1])
    em = np.array([s == EMERGENCY for s in names], bool)
    entries = [float(ts[k]) for k in range(len(ts)) if em[k] and (k == 0 or not em[k - 1])]
    calls = [c.t_call for c in rec.services if c.name == "emergency"]
    flag = _step(grid, ts, em, False).astype(bool)
    for te in entries + calls:
        flag |= (grid >= te) & (grid < te + bound_s)
    own = [te for te in entries if not any(tc <= te <= tc + bound_s for tc in calls)]
    return flag, sorted(calls + own)


def check_session(rec: SessionRecord, bounds: Bounds, lo, hi, topologies: Sequence[str] = GOOD_TOPOLOGIES) -> dict:
    """The violations of one session: {"violations": [...], "counts": {invariant: n}, min separations,
    "unreachable_airborne": [...] }; violation times t_s from rec.t0. topologies: the names the swarm knows
    (the built-in ones and swarm.yaml's graphs)."""
    chk = Checker(bounds, lo, hi)
    n = len(rec.names)
    # Setpoints: every row the swarm node commanded.
    for i, name in enumerate(rec.names):
        st, rows = rec.setpoints.get(name, (np.zeros(0), np.zeros((0, 10))))
        rows = np.asarray(rows, float).reshape(-1, 10)
        for k in range(len(st)):
            sp = SimpleNamespace(position=np.zeros((n, 3)), velocity=np.zeros((n, 3)),
                                 acceleration=np.zeros((n, 3)), yaw_deg=np.zeros(n))
            sp.position[i], sp.velocity[i], sp.acceleration[i] = rows[k, :3], rows[k, 3:6], rows[k, 6:9]
            sp.yaw_deg[i] = rows[k, 9]
            commanded = np.zeros(n, bool)
            commanded[i] = True
            chk.setpoints(float(st[k]), sp, commanded)
    grid = np.arange(rec.t0, rec.t1, 1.0 / GRID_HZ)
    if not len(grid):
        return _result(chk, [], rec.t0, _service_checks(rec, bounds, topologies))
    pos = np.stack([_interp(grid, *rec.truth.get(nm, (np.zeros(0), np.zeros((0, 3))))) for nm in rec.names], axis=1)
    known = np.isfinite(pos).all(axis=2)
    airborne = (pos[:, :, 2] > AIRBORNE_Z_M) & known
    hand = _interp(grid, *rec.hand)
    changes = swap_changes(rec.hand_swaps, lambda t: _interp(np.array([t]), *rec.hand)[0])
    known_hand = np.array([held_hand(changes, t, h) for t, h in zip(grid, hand)]).reshape(len(grid), 3) \
        if rec.hand_swaps else hand.copy()
    held = airborne.copy()
    for m0, m1, name in rec.drone_masked:
        if name in rec.names:
            held[(grid >= m0) & (grid < m1 + SWAP_SETTLE_S), rec.names.index(name)] = False
    link = np.ones((len(grid), n), bool)
    mode = np.full((len(grid), n), "", object)
    sp_age = np.full((len(grid), n), np.inf)
    for i, name in enumerate(rec.names):
        if name in rec.health:
            ht, up, modes, _ = rec.health[name]
            link[:, i] = _step(grid, ht, np.asarray(up, bool), True).astype(bool)
            mode[:, i] = _step(grid, ht, np.asarray(modes, object), "")
        st = np.sort(np.asarray(rec.setpoints.get(name, (np.zeros(0), None))[0], float))
        k = np.searchsorted(st, grid, side="right") - 1
        sp_age[:, i] = np.where(k >= 0, grid - st[np.clip(k, 0, max(len(st) - 1, 0))] if len(st) else np.inf, np.inf)
    emergency, stops = _emergency_flags(rec, grid, bounds.emergency_s)
    motors = np.zeros((len(grid), n), bool)
    for i, name in enumerate(rec.names):
        if name in rec.motors:
            mt, on = rec.motors[name]
            motors[:, i] = _step(grid, mt, np.asarray(on, bool), False).astype(bool)
    hand_ok = np.isfinite(known_hand).all(axis=1)
    for k, t in enumerate(grid):
        if hand_ok[k] and known[k].all():
            chk.poses(float(t), pos[k], held[k], known_hand[k], bool(emergency[k]), link[k], sp_age[k] < STEERED_S)
        chk.episodes("setpoint_watchdog", float(t), {
            i: f"{rec.names[i]}: streaming, no setpoint for {sp_age[k, i]:.2f} s"
            for i in range(n) if airborne[k, i] and link[k, i] and mode[k, i] == STREAMING
            and sp_age[k, i] > bounds.watchdog_s and not emergency[k]})
    unreachable = []
    deadlines = [(te + bounds.emergency_s, True, f"{bounds.emergency_s:g} s after the emergency stop at "
                                                 f"{te - rec.t0:.2f} s") for te in stops]
    for tl in _land_calls(rec, bounds.land_s) + [rec.t_land]:
        deadlines.append((tl + bounds.land_s, False, f"{bounds.land_s:g} s after the land request at "
                                                     f"{tl - rec.t0:.2f} s"))
    locked = set()
    for t_dead, stop, why in deadlines:
        # At the bound, or at the record's end if that is sooner (a drone still up then cannot be shown down).
        k = min(int(np.searchsorted(grid, t_dead)), len(grid) - 1)
        short = "" if grid[k] >= t_dead - 1.0 / GRID_HZ else f" (the record ends {grid[k] - rec.t0:.2f} s in)"
        on = motors[k] if stop else np.zeros(n, bool)
        for i in np.flatnonzero(airborne[k] | on):
            if link[k, i]:
                what = (f"still airborne (z {pos[k, i, 2]:.2f} m)" if airborne[k, i] else "on the floor") + \
                       (", motors on (its firmware)" if on[i] else "")
                chk.flag("landing_bound", (why, int(i)), float(grid[k]), f"{rec.names[i]} {what} {why}{short}")
            elif airborne[k, i]:
                unreachable.append(f"{rec.names[i]} airborne with its link down {why}")
        if not stop:
            continue
        # A stop locks the drone until a power cycle: a drone reachable and down at the bound stays down.
        for i in range(n):
            if i in locked or not link[k, i] or airborne[k, i] or on[i]:
                continue
            locked.add(i)
            again = np.flatnonzero((airborne[k + 1:, i] | motors[k + 1:, i]) & link[k + 1:, i])
            if len(again):
                j = k + 1 + int(again[0])
                chk.flag("landing_bound", ("locked", i), float(grid[j]),
                         f"{rec.names[i]} {'airborne' if airborne[j, i] else 'motors on'} again at "
                         f"{grid[j] - rec.t0:.2f} s after the emergency stop ({why}): a stop locks it")
    return _result(chk, unreachable, rec.t0, _service_checks(rec, bounds, topologies))


def _land_calls(rec: SessionRecord, land_s: float) -> List[float]:
    """The times of the land calls the swarm accepted, but those a takeoff followed within the land's bound."""
    ts, names = np.asarray(rec.states[0], float), list(rec.states[1])
    out = []
    for c in rec.services:
        if c.name != "land" or not c.success:
            continue
        if not any(nm == TAKEOFF and c.t_call < t <= c.t_call + land_s for t, nm in zip(ts, names)):
            out.append(c.t_call)
    return out


def _at(ts, values, t, default=""):
    """The latest of ``values`` stamped at or before t."""
    k = int(np.searchsorted(ts, t, side="right")) - 1
    return values[k] if k >= 0 else default


def _service_checks(rec: SessionRecord, bounds: Bounds, topologies) -> List[dict]:
    """service_outcome (module docstring): [{"invariant", "t_s", "detail"}] on the record's clock."""
    out = []

    def bad(c, detail):
        out.append({"invariant": "service_outcome", "t_s": round(c.t_call, 3), "detail": detail})
    st, sn = np.asarray(rec.states[0], float), list(rec.states[1])
    tt, tn = np.asarray(rec.topology[0], float), list(rec.topology[1])
    accepted = sorted(c.t_call for c in rec.services if c.name == "set_topology" and c.success)
    for c in sorted(rec.services, key=lambda c: c.t_call):
        what = f"{c.name}({c.arg!r})" if c.name == "set_topology" else c.name
        if c.success is None:
            bad(c, f"{what}: no answer ({c.message})")
            continue
        if c.name == "emergency" and len(st):
            window = [nm for t, nm in zip(st, sn) if c.t_call <= t <= c.t_call + bounds.emergency_s]
            if _at(st, sn, c.t_call) != EMERGENCY and EMERGENCY not in window:
                bad(c, f"emergency: the swarm did not enter EMERGENCY within {bounds.emergency_s:g} s "
                       f"(answer: {c.success} {c.message!r})")
        if c.name != "set_topology":
            continue
        name = (c.arg or "").strip()
        if name not in topologies:
            if c.success:
                bad(c, f"{what}: accepted a topology the swarm does not know ({c.message!r})")
            elif repr(name) not in c.message:
                bad(c, f"{what}: refused, but the message does not name it: {c.message!r}")
            if len(tt):
                old = _at(tt, tn, c.t_call)
                until = min([t for t in accepted if t > c.t_call] + [rec.t1])
                changed = [(t, nm) for t, nm in zip(tt, tn) if c.t_call < t <= until and nm != old]
                if changed:
                    bad(c, f"{what}: the topology went from {old!r} to {changed[0][1]!r} at "
                           f"{changed[0][0] - rec.t0:.2f} s")
        else:
            if not c.success:
                bad(c, f"{what}: refused a topology the swarm knows ({c.message!r})")
            elif len(tt) and not any(c.t_call < t <= c.t_answer + TOPOLOGY_SETTLE_S for t in accepted):
                shown = _at(tt, tn, c.t_answer + TOPOLOGY_SETTLE_S)
                if shown != name:
                    bad(c, f"{what}: accepted, but /dandelion/state shows {shown!r} {TOPOLOGY_SETTLE_S:g} s after "
                           f"the answer")
    return out


def _result(chk: Checker, unreachable: List[str], t0: float, services: Sequence[dict] = ()) -> dict:
    """Violation times from the session's start."""
    def fin(x):
        return None if not np.isfinite(x) else round(float(x), 4)
    violations = [dict(v, t_s=round(v["t_s"] - t0, 3)) for v in list(chk.violations) + list(services)]
    counts = dict(chk.summary_counts(), service_outcome=len(services))
    return {"violations": violations, "counts": counts,
            "min_drone_m": fin(chk.min_drone_m), "min_hand_m": fin(chk.min_hand_m),
            "min_lost_drone_hand_m": fin(chk.min_lost_hand_m), "min_lost_drone_drone_m": fin(chk.min_lost_drone_m),
            "unreachable_airborne": unreachable}


ROS_INVARIANTS: Sequence[str] = tuple(k for k in INVARIANTS if k in (
    "nonfinite_setpoint", "drone_separation", "hand_separation", "geofence", "setpoint_watchdog", "landing_bound")) \
    + ("service_outcome",)
