"""Contact events -> pattern plans -> the player (docs/haptics.md "The pattern model"), with the refusal rules.

The haptics node is a thin wrapper around `HapticRenderer`: it converts the ROS message to the
arguments below and publishes what comes back.
"""
from dataclasses import dataclass
import math
from typing import Optional, Sequence

from dandelion.haptics.direction import direction_from_velocity
from dandelion.haptics.model import HapticsConfig, PatternPlan, Refused, parse_direction, plan_pattern
from dandelion.haptics.player import Player
from dandelion.haptics.prediction import LatencyModel, lead_plan


def resolve_contact(cfg: HapticsConfig, surface: str, direction: str = "",
                    velocity_world: Sequence[float] = (0.0, 0.0, 0.0),
                    q_hand: Optional[Sequence[float]] = None,
                    fingers: Optional[Sequence[str]] = None,
                    fallback_velocity: Optional[Sequence[float]] = None) -> PatternPlan:
    """The plan for a contact BEGIN; raises Refused naming the unknown surface/direction/finger.

    direction "" means: derive it from velocity_world (m/s, world frame) rotated into the hand frame
    by q_hand (x, y, z, w); an all-zero velocity falls back to `fallback_velocity` (e.g. from mocap)
    when one is given."""
    texture = cfg.texture_for_surface(surface)
    if direction is None or not str(direction).strip():
        v = tuple(velocity_world)
        if fallback_velocity is not None and all(c == 0.0 for c in v):
            v = tuple(fallback_velocity)
        d = direction_from_velocity(cfg, v, q_hand)
    else:
        d = parse_direction(direction)
    return plan_pattern(cfg, texture, d, fingers or None, surface=str(surface))


@dataclass
class Outcome:
    plan: Optional[PatternPlan]
    contact_id: Optional[int]
    refused: str = ""           # the reason, when refused
    corrected: tuple = ()       # a real BEGIN that corrected a prediction: the fingers moved to the real time
    hand: str = ""              # the hand it was routed to (dandelion.haptics.hands.HandRouter), "" = not routed


class HapticRenderer:
    """Applies contact BEGIN/END to a Player. Refused contacts change nothing (what was playing goes
    on) and return the reason for the caller to log.

    Predictions (``time_to_contact_s`` > 0, dandelion.haptics.prediction): the plan is led by each drone's felt
    latency so the felt onsets land on contact + ``aim_s`` + the pattern's onsets. A later real BEGIN of the same
    pattern for the same fingers corrects it: fingers whose first command has not gone out are moved so that they
    are felt at the real contact time + aim + their onset (at once if that is too soon); fingers already started
    keep going (restarting would cut the motor).
    A real BEGIN of another pattern replaces the prediction; END (or an END naming the fingers) cancels it."""

    def __init__(self, cfg: HapticsConfig, player: Player, latency: Optional[LatencyModel] = None,
                 aim_s: float = 0.0):
        self.cfg = cfg
        self.player = player
        self.latency = latency if latency is not None else LatencyModel(prior_s=0.0)
        self.aim_s = float(aim_s)
        self._predicted = {}        # finger -> (contact id, pattern name)
        # Drones whose link is down: their fingers are left out of every pattern. A frozenset replaced on
        # change, so the node's health callback and its contact callback never see it half-changed.
        self.lost = frozenset()

    def set_link(self, drone: str, up: bool) -> bool:
        """A drone's link went down (up=False) or came back. While down its fingers are left out of new
        patterns and what it was playing is cancelled once. Returns True when that changed anything."""
        if up == (drone not in self.lost):
            return False
        if up:
            self.lost = self.lost - {drone}
        else:
            self.lost = self.lost | {drone}
            self.player.end([f.name for f in self.cfg.fingers if f.drone == drone])
        return True

    def _reachable(self, fingers: Optional[Sequence[str]]):
        """The contact's fingers (all when none named) without those on lost drones; unknown names stay in
        so that plan_pattern refuses them."""
        lost = self.lost
        if not lost:
            return fingers
        drone = {f.name: f.drone for f in self.cfg.fingers}
        names = list(fingers) if fingers else list(drone)
        kept = [n for n in names if drone.get(n) not in lost]
        if not kept:
            raise Refused(f"every finger of the contact ({', '.join(names)}) is on a drone whose link is down "
                          f"({', '.join(sorted(lost))})")
        return kept

    def begin(self, surface: str, direction: str = "", velocity_world=(0.0, 0.0, 0.0), q_hand=None,
              fingers: Optional[Sequence[str]] = None, fallback_velocity=None,
              now: Optional[float] = None, tag=None, time_to_contact_s: float = 0.0) -> Outcome:
        try:
            if not (isinstance(time_to_contact_s, (int, float)) and math.isfinite(time_to_contact_s)
                    and time_to_contact_s >= 0):
                raise Refused(f"time_to_contact_s must be a finite number >= 0, got {time_to_contact_s!r}")
            plan = resolve_contact(self.cfg, surface, direction, velocity_world, q_hand,
                                   self._reachable(fingers), fallback_velocity)
        except Refused as exc:
            return Outcome(None, None, str(exc))
        now = self.player.now() if now is None else now
        if time_to_contact_s == 0:
            corrected = self._correct(plan, now)
            if corrected is not None:
                return corrected
        led = lead_plan(plan, time_to_contact_s, self.latency, self.aim_s)
        cid = self.player.begin(led, now=now, tag=tag)
        for o in plan.onsets:
            if time_to_contact_s > 0:
                self._predicted[o.finger] = (cid, plan.name)
            else:
                self._predicted.pop(o.finger, None)
        return Outcome(led, cid)

    def _correct(self, plan: PatternPlan, now: float) -> Optional[Outcome]:
        """The real BEGIN of a predicted contact: retime the fingers not started yet; None if it is not one."""
        preds = {self._predicted.get(o.finger) for o in plan.onsets}
        if len(preds) != 1 or None in preds:
            return None
        cid, name = preds.pop()
        active = set(self.player.active_fingers())
        if name != plan.name or not all(o.finger in active for o in plan.onsets):
            return None
        moved = []
        for o in plan.onsets:
            # The contact is now: felt at now + aim + onset, i.e. sent L earlier, or at once if that has passed
            # (no common delay here: the fingers that started already set the pattern's time).
            due = max(now, now + self.aim_s + o.onset_s - self.latency.latency(o.drone, plan.freq_hz))
            start = self.player.contact_start(o.finger)
            if start is not None and self.player.retime(o.finger, due - start, contact_id=cid):
                moved.append(o.finger)
            self._predicted.pop(o.finger, None)
        return Outcome(plan, cid, corrected=tuple(moved))

    def end(self, fingers: Optional[Sequence[str]] = None) -> Outcome:
        """Stop the named fingers (empty: all); unknown finger names are refused, the rest stop."""
        names = list(fingers or [])
        unknown = [f for f in names if f not in self.cfg.finger_names]
        known = [f for f in names if f in self.cfg.finger_names]
        if names and not known:
            return Outcome(None, None, f"unknown finger(s) {unknown} in END (known: "
                                       f"{', '.join(self.cfg.finger_names)})")
        self.player.end(known or None)
        for f in (known or list(self._predicted)):
            self._predicted.pop(f, None)
        reason = (f"unknown finger(s) {unknown} in END ignored (known: {', '.join(self.cfg.finger_names)})"
                  if unknown else "")
        return Outcome(None, None, reason)
