"""Several hands in one workspace: one session per hand, one safety filter over every drone.

``HandsSupervisor`` composes one ``Supervisor`` per hand (config/hands.yaml): each hand has its own state
machine (IDLE → TAKEOFF → APPROACH → FOLLOW → LAND, HOLD when its hand's or one of its drones' mocap goes
stale), its own drones (each drone's ``hand`` in crazyflies.yaml), topology and formation, and its own
proximity and hand mocap. What they share:

- one safety filter over the drones of every hand that are streamed this tick: drone–drone separation across
  the hands, drone–hand separation against every hand (a drone of one hand is kept out of the other hand
  too), one geofence, one speed/acceleration limit. Drones in the air that are not streamed (the high-level
  commander flies their takeoff or land, or they left their session) are obstacles at their measured
  positions for the streamed ones;
- one emergency stop: EMERGENCY is entered by every session at once and a reset leaves it for all.

With one hand there is one session, run exactly as a plain ``Supervisor`` (its own safety filter is then the
shared one). Indices here are the swarm's (crazyflies.yaml order); each session has its own local ones.

Driver actions are the swarm's: with several hands, a hand's takeoff and land become per-drone calls for
that hand's drones (the crazyflie node's swarm-wide services would take the other hand's drones along),
unless one batch covers every drone; a hand's own motors-off (a land that did not finish) is per drone too.
"""
from dataclasses import dataclass, field, replace
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from dandelion.config import ConfigError
from dandelion.core.setpoint import SetpointMode, Setpoints
from dandelion.core.state_machine import DRONE_EVENTS, Event, EventKind, SwarmState
from dandelion.core.supervisor import (ControlFactory, DriverAction, DriverKind, Supervisor, SwarmParams,
                                       TickResult, min_pairwise)


class _Unfiltered:
    """A session's safety filter when several hands share one: setpoints pass through, a reset is noted so
    the shared filter forgets that hand's last setpoints."""

    def __init__(self):
        self.reset_pending = False

    def reset(self):
        self.reset_pending = True

    def apply(self, setpoints, drone_pos, hand_pos, dt_s, fixed=None, hand_vel=None, hand_rows=None, lead_vel=None):
        return setpoints, []


class _SessionFactory(ControlFactory):
    def safety(self, control):
        return _Unfiltered()


def hand_offsets(params: SwarmParams, n: int, side: str, configured: bool) -> np.ndarray:
    """(n, 3) formation offsets of one hand's n drones: params' formation (the core's default spread for
    other counts), mirrored in y for a left hand unless the hand's formation is configured."""
    off = np.array(ControlFactory().offsets(n, params.control), float)
    if side == "left" and not configured:
        off[:, 1] *= -1.0
    return off


@dataclass
class HandsTickResult:
    """One tick of every session, in the swarm's indices. The top-level fields (state ... hand_age_s)
    describe the default hand; the arrays cover every drone; the separations are over every drone and
    every hand."""
    now_s: float
    state: SwarmState
    state_age_s: float
    last_event: str
    hand_valid: bool
    hand_pos: np.ndarray
    hand_vel: np.ndarray
    hand_age_s: float
    drone_pos: np.ndarray             # (N, 3)
    drone_vel: np.ndarray             # (N, 3)
    mocap_age_s: np.ndarray           # (N,)
    setpoints: Optional[Setpoints]    # (N rows) None: nothing streamed
    commanded: np.ndarray             # (N,) bool
    modes: List[Optional[SetpointMode]]   # per drone: the mode its hand streams in (None: not commanded)
    error: np.ndarray                 # (N, 3) drone − (its hand + its offset)
    min_drone_separation_m: float
    min_hand_separation_m: float
    hands: List[Tuple[str, Optional[TickResult]]]     # every hand in hands.yaml order (None: it has no drones)
    hand_min_separation_m: Dict[str, float]           # per hand: closest drone of any hand to it
    transitions: List[Tuple[str, SwarmState, SwarmState, str]]   # (hand, from, to, why)
    driver_actions: List[DriverAction]
    log: List[Tuple[str, str]]        # (hand, line)
    violations: List[str] = field(default_factory=list)


class HandsSupervisor:
    """One Supervisor per hand with drones, one safety filter. hands: a dandelion.hands.Hands; drone_hands:
    each drone's resolved hand name (crazyflies.yaml order); names: the drones' Crazyswarm names.
    hand_params: optional {hand: SwarmParams} per-hand overrides (topology, formation), see for_hand()."""

    def __init__(self, params: SwarmParams, hands, drone_hands: Sequence[str], now_s: float = 0.0,
                 names: Optional[Sequence[str]] = None, hand_params: Optional[Dict[str, SwarmParams]] = None,
                 formation_configured: Sequence[str] = (), factory: Optional[ControlFactory] = None):
        self.params = params
        self.hands = hands
        self.n = len(drone_hands)
        self.names = list(names) if names is not None else [f"drone {i}" for i in range(self.n)]
        self.order = list(hands.names)
        self.default = self.order[0]
        unknown = sorted(set(drone_hands) - set(self.order))
        if unknown:
            raise ValueError(f"hands: drones serve unknown hand(s) {unknown} (hands: {', '.join(self.order)})")
        self.index = {h: np.array([i for i, d in enumerate(drone_hands) if d == h], int) for h in self.order}
        self.owner = [(d, int(np.flatnonzero(self.index[d] == i)[0])) for i, d in enumerate(drone_hands)]
        self.single = len(self.order) == 1
        hand_params = hand_params or {}
        self.sessions: Dict[str, Supervisor] = {}
        for h in self.order:
            idx = self.index[h]
            if not len(idx):
                continue
            p = replace(hand_params.get(h, params), hand_subject=hands.get(h).mocap_subject)
            sub_names = [self.names[i] for i in idx]
            if self.single:
                self.sessions[h] = Supervisor(p, len(idx), now_s=now_s, names=sub_names, factory=factory)
            else:
                spec = hands.get(h)
                try:
                    off = hand_offsets(p, len(idx), spec.side, h in formation_configured)
                except ValueError as exc:
                    raise ConfigError(p.source, f"hands.{h}.formation" if h in formation_configured else "formation",
                                      f"hand {h!r} has {len(idx)} drones: {exc}") from None
                self.sessions[h] = Supervisor(p, len(idx), now_s=now_s, names=sub_names, offsets=off,
                                              factory=factory or _SessionFactory())
        if not self.sessions:
            raise ValueError("hands: no drone serves any hand")
        self.primary = self.default if self.default in self.sessions else next(iter(self.sessions))
        self.safety = None if self.single else (factory or ControlFactory()).safety(params.control)
        self._last_pos = np.full((self.n, 3), np.nan)    # the shared filter's last output, per drone
        self._last_vel = np.full((self.n, 3), np.nan)
        self._was_commanded = np.zeros(self.n, bool)
        self._last_tick_s = None
        self.hand_pos = {h: None for h in self.order}    # last known (3,) per hand, also for hands without drones

    # -- what the node reads ---------------------------------------------------------------------------
    @property
    def machine(self):
        return self.sessions[self.primary].machine

    @property
    def topology(self) -> str:
        return self.sessions[self.primary].topology

    @property
    def stale_subjects(self) -> List[str]:
        return [s for sup in self.sessions.values() for s in sup.stale_subjects]

    def session_of(self, drone: int) -> Tuple[str, int]:
        """(hand, index within its session) of a swarm index."""
        return self.owner[drone]

    # -- inputs ----------------------------------------------------------------------------------------
    def set_hand(self, hand: str, position, t_s: float) -> bool:
        h = self.hands.resolve(hand)
        p = np.asarray(position, float).reshape(3)
        if h not in self.hand_pos or not np.all(np.isfinite(p)):
            return False
        self.hand_pos[h] = p
        sup = self.sessions.get(h)
        return sup.set_hand(p, t_s) if sup is not None else True

    def set_drone(self, index: int, position, t_s: float) -> bool:
        if not (0 <= index < self.n):
            return False
        h, j = self.owner[index]
        return self.sessions[h].set_drone(j, position, t_s)

    def _route(self, event: Event, hand: Optional[str]):
        """[(session name, event in its indices)] an external event goes to."""
        if isinstance(event, Event) and event.kind in DRONE_EVENTS:
            if not (isinstance(event.drone, int) and 0 <= event.drone < self.n):
                return [(self.primary, event)]        # the session logs the bad index
            h, j = self.owner[event.drone]
            return [(h, replace(event, drone=j))]
        if hand is not None:
            h = self.hands.resolve(hand)
            return [(h, event)] if h in self.sessions else []
        return [(h, event) for h in self.sessions]

    def post(self, event: Event, now_s: float, hand: Optional[str] = None) -> None:
        """Queue an event for the next tick: a drone's event goes to its hand's session, one with ``hand``
        (proximity) to that hand's, any other (services) to every session."""
        for h, e in self._route(event, hand):
            self.sessions[h].post(e, now_s)

    def handle(self, event: Event, now_s: float, hand: Optional[str] = None) -> HandsTickResult:
        """Fire an event now (a service call) in the sessions it concerns; every session answers an
        emergency or a reset, so both are swarm-wide."""
        per = {h: self.sessions[h].handle(e, now_s) for h, e in self._route(event, hand)}
        return self._combine(now_s, per, tick=False)

    def set_topology(self, name: str, now_s: float, hand: Optional[str] = None) -> Tuple[bool, str]:
        """Switch the follow controller of one hand (``hand``) or of every hand."""
        targets = [self.hands.resolve(hand)] if hand is not None else list(self.sessions)
        msgs, ok = [], True
        for h in targets:
            if h not in self.sessions:
                return False, f"hand {h!r} has no drones"
            good, msg = self.sessions[h].set_topology(name, now_s)
            ok &= good
            msgs.append(msg if self.single else f"{h}: {msg}")
        return ok, "; ".join(msgs)

    # -- the tick --------------------------------------------------------------------------------------
    def tick(self, now_s: float) -> HandsTickResult:
        per = {h: sup.tick(now_s) for h, sup in self.sessions.items()}
        return self._combine(now_s, per, tick=True)

    def _combine(self, now_s: float, per: Dict[str, TickResult], tick: bool) -> HandsTickResult:
        n = self.n
        prim = self.sessions[self.primary]
        d = per.get(self.primary)
        nan3 = np.full(3, np.nan)
        out = HandsTickResult(
            now_s, prim.machine.state, now_s - prim.machine.since_s, prim.machine.last_event,
            bool(d.hand_valid) if d is not None and tick else False,
            d.hand_pos if d is not None and tick else nan3, d.hand_vel if d is not None and tick else np.zeros(3),
            d.hand_age_s if d is not None and tick else math.inf,
            np.full((n, 3), np.nan), np.zeros((n, 3)), np.full(n, math.inf), None, np.zeros(n, bool),
            [None] * n, np.full((n, 3), np.nan), math.nan, math.nan,
            [(h, per.get(h)) for h in self.order], {}, [], [], [])
        for h, r in per.items():
            out.transitions += [(h, a, b, why) for a, b, why in r.transitions]
            out.log += [(h, line) for line in r.log]
            out.violations += list(r.violations)
        if self.single:
            r = per[self.primary]
            out.driver_actions = list(r.driver_actions)
            if tick:
                out.drone_pos, out.drone_vel, out.mocap_age_s = r.drone_pos, r.drone_vel, r.mocap_age_s
                out.setpoints, out.commanded, out.error = r.setpoints, r.commanded, r.error
                if r.setpoints is not None:
                    out.modes = [r.setpoints.mode if c else None for c in r.commanded]
                out.min_drone_separation_m = r.min_drone_separation_m
                out.min_hand_separation_m = r.min_hand_separation_m
                out.hand_min_separation_m = {self.primary: r.min_hand_separation_m}
            return out
        out.driver_actions = self._driver_actions(per)
        if not tick:
            return out
        for h, r in per.items():
            idx = self.index[h]
            out.drone_pos[idx], out.drone_vel[idx], out.mocap_age_s[idx] = r.drone_pos, r.drone_vel, r.mocap_age_s
            out.error[idx] = r.error
        self._filter(now_s, per, out)
        pos = out.drone_pos
        out.min_drone_separation_m = min_pairwise(pos)
        seps = []
        for h in self.order:
            hp = self.hand_pos[h]
            s = (float(np.nanmin(np.linalg.norm(pos - hp, axis=1)))
                 if hp is not None and np.any(np.all(np.isfinite(pos), axis=1)) else math.nan)
            out.hand_min_separation_m[h] = s
            if math.isfinite(s):
                seps.append(s)
        out.min_hand_separation_m = min(seps) if seps else math.nan
        return out

    def _filter(self, now_s: float, per: Dict[str, TickResult], out: HandsTickResult) -> None:
        """Every session's streamed rows through the one safety filter, the other airborne drones fixed
        obstacles, every hand kept off."""
        n = self.n
        dt = (1.0 / self.params.rate_hz if self._last_tick_s is None
              else max(1e-4, now_s - self._last_tick_s))
        self._last_tick_s = now_s
        pos = out.drone_pos
        sp_pos, sp_vel, sp_acc, yaw = pos.copy(), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
        commanded = np.zeros(n, bool)
        on_hand = np.full(n, -1)          # the row of hand_arr each row's setpoint is built on (−1: none)
        for h, r in per.items():
            idx = self.index[h]
            safety = self.sessions[h].safety
            if isinstance(safety, _Unfiltered) and safety.reset_pending:
                safety.reset_pending = False
                self._last_pos[idx] = np.nan
                self._last_vel[idx] = np.nan
            if r.setpoints is None:
                continue
            rows = idx[r.commanded]
            p, v, a = r.setpoints.effective()
            c = r.commanded
            sp_pos[rows], sp_vel[rows], sp_acc[rows], yaw[rows] = p[c], v[c], a[c], r.setpoints.yaw_deg[c]
            commanded[rows] = True
            if r.on_hand is not None:
                on_hand[idx[r.commanded & r.on_hand]] = self.order.index(h)
            for i in rows:
                out.modes[i] = r.setpoints.mode
        fresh = commanded & ~self._was_commanded
        self._last_pos[fresh] = np.nan
        self._last_vel[fresh] = np.nan
        self._was_commanded = commanded.copy()
        if not commanded.any():
            return
        airborne = np.all(np.isfinite(pos), axis=1) & (np.nan_to_num(pos[:, 2]) > self.params.landed_height_m)
        fixed = airborne & ~commanded
        rows = np.flatnonzero(commanded | fixed)
        # Every hand seen so far is kept off, a stale one at its last known position: its own drones hover,
        # the others keep away from where it was. One row per hand of hands.yaml, always the same (NaN: not
        # seen yet), so the filter measures each hand's step from its own last position. Each hand brakes
        # the drones closing on it with its own measured velocity; a stale hand, one whose stream jumped (its
        # pose here is the raw one) or one without a session of its own (no estimate) is taken as still.
        hand_arr = vel_arr = None
        if any(hp is not None for hp in self.hand_pos.values()):
            nan3 = np.full(3, np.nan)
            hand_arr = np.array([nan3 if self.hand_pos[h] is None else self.hand_pos[h] for h in self.order])
            vel_arr = np.array([per[h].hand_vel if h in per and per[h].hand_valid
                                and not self.sessions[h].hand_suspect else nan3 for h in self.order], float)
        sub = Setpoints(sp_pos[rows], sp_vel[rows], sp_acc[rows], SetpointMode.FULL_STATE, yaw[rows])
        self.safety.set_last_output(self._last_pos[rows], self._last_vel[rows])
        fx = fixed[rows]
        res, violations = self.safety.apply(sub, pos[rows], hand_arr, dt, fx if fx.any() else None,
                                            hand_vel=vel_arr, hand_rows=np.where(fixed, -1, on_hand)[rows])
        out.violations += list(violations)
        keep = rows[~fx]
        res_pos, res_vel = res.position[~fx], res.velocity[~fx]
        self._last_pos[keep], self._last_vel[keep] = res_pos, res_vel
        self._last_pos[fixed], self._last_vel[fixed] = np.nan, np.nan
        full_pos, full_vel, full_acc = sp_pos.copy(), sp_vel.copy(), sp_acc.copy()
        full_pos[rows], full_vel[rows], full_acc[rows] = res.position, res.velocity, res.acceleration
        full_pos[~commanded] = np.nan
        mode = (SetpointMode.FULL_STATE if any(m is SetpointMode.FULL_STATE for m in out.modes)
                else SetpointMode.POSITION)
        out.setpoints = Setpoints(full_pos, full_vel, full_acc, mode, yaw)
        out.commanded = commanded & np.all(np.isfinite(full_pos), axis=1)

    def _driver_actions(self, per: Dict[str, TickResult]) -> List[DriverAction]:
        """The sessions' driver actions in swarm indices (module docstring)."""
        acts: List[DriverAction] = []
        emergency_sent = False
        for h, r in per.items():
            idx = self.index[h]
            sup = self.sessions[h]
            for a in r.driver_actions:
                if a.kind == DriverKind.EMERGENCY_STOP:
                    others_flying = any(s.machine.state not in (SwarmState.IDLE, SwarmState.EMERGENCY)
                                        for k, s in self.sessions.items() if k != h)
                    if sup.machine.state is SwarmState.EMERGENCY or not others_flying:
                        if not emergency_sent:
                            acts.append(a)
                            emergency_sent = True
                    else:
                        acts += [DriverAction(DriverKind.EMERGENCY_DRONE, f"{h}: {a.reason}", int(i)) for i in idx]
                elif a.kind == DriverKind.TAKEOFF:
                    acts += [DriverAction(DriverKind.TAKEOFF_DRONE, f"{h}: {a.reason}", int(idx[j]))
                             for j in sorted(sup.machine.active)]
                elif a.kind == DriverKind.LAND:
                    acts += [DriverAction(DriverKind.LAND_DRONE, f"{h}: {a.reason}", int(i)) for i in idx]
                else:
                    acts.append(DriverAction(a.kind, f"{h}: {a.reason}", int(idx[a.drone])
                                             if a.drone is not None else None))
        for per_drone, whole in ((DriverKind.TAKEOFF_DRONE, DriverKind.TAKEOFF),
                                 (DriverKind.LAND_DRONE, DriverKind.LAND)):
            batch = [a for a in acts if a.kind == per_drone]
            if len(batch) == self.n and {a.drone for a in batch} == set(range(self.n)):
                first = acts.index(batch[0])
                acts = [a for a in acts if a.kind != per_drone]
                acts.insert(first, DriverAction(whole, batch[0].reason.split(": ", 1)[-1]))
        return acts


def parse_hand_sections(params: SwarmParams, raw, hands, source: str) -> Tuple[Dict[str, SwarmParams], List[str]]:
    """swarm.yaml ``hands:`` {hand name: {topology, formation}} into per-hand SwarmParams (the rest of
    params shared). Returns ({hand: params}, hands whose formation is configured). Errors name the key."""
    from dandelion.core.params import FormationParams
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(source, "hands", f"must be a mapping of hand name -> settings, got {raw!r}")
    out, configured = {}, []
    for name, sec in raw.items():
        key = f"hands.{name}"
        if name not in hands.names:
            raise ConfigError(source, key, f"unknown hand {name!r} (hands in {hands.source}: "
                                           f"{', '.join(hands.names)})")
        sec = sec or {}
        if not isinstance(sec, dict):
            raise ConfigError(source, key, f"must be a mapping with topology and/or formation, got {sec!r}")
        bad = sorted(set(sec) - {"topology", "formation"})
        if bad:
            raise ConfigError(source, f"{key}.{bad[0]}", "unknown key (known: topology, formation)")
        p = params
        if "topology" in sec:
            t = sec["topology"]
            if not isinstance(t, str) or not t.strip():
                raise ConfigError(source, f"{key}.topology", f"must be a controller or graph name, got {t!r}")
            p = replace(p, topology=t.strip())
        if "formation" in sec:
            f = FormationParams.from_dict(sec["formation"], source, section=f"{key}.formation")
            p = replace(p, control=replace(p.control, formation=f))
            configured.append(name)
        out[name] = p
    return out, configured
