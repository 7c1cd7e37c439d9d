"""(hand, finger) -> drone: one pattern config per hand, and contacts routed to their hand's drones
(docs/haptics.md "Hands").

Each hand (dandelion.hands, config/hands.yaml) gets its own HapticsConfig: the fingers its drones serve, at
haptics.yaml's positions (a left hand: mirrored in y). A Contact's `hand` ("" = the default hand) picks the
config, so its `fingers` and the direction order run over that hand's fingers only, and a pattern on one hand
never plays on another hand's drone. Pure: no ROS.

Which drone serves which finger:
- without crazyflies.yaml: the default hand has haptics.yaml's `fingers` with their drones; other hands none;
- with crazyflies.yaml: every drone with a `finger` serves that finger of its `hand`. For the default hand this
  re-maps haptics.yaml's drones (HapticsConfig.with_drones: fingers it does not name keep their haptics.yaml
  drone) and adds the `extra_fingers` it names; another hand has exactly the fingers its drones name.
A drone serves one (hand, finger) at most; a finger with no position in haptics.yaml is an error naming it.
"""
from dataclasses import replace
from typing import Dict, Iterable, Optional, Sequence

from dandelion.config import ConfigError
from dandelion.hands import served_by_hand
from dandelion.haptics.model import Finger, HapticsConfig, Refused, ServedFinger
from dandelion.haptics.renderer import HapticRenderer, Outcome


def mirrored(cfg: HapticsConfig) -> HapticsConfig:
    """The config for a left hand: every finger position mirrored in y (the hand frame's +y stays the hand's
    world left, so "right"/"left" directions keep meaning the world's right and left)."""
    def m(fs):
        return tuple(replace(f, position_m=(f.position_m[0], 0.0 - f.position_m[1], f.position_m[2])) for f in fs)
    return replace(cfg, fingers=m(cfg.fingers), extra_fingers=m(cfg.extra_fingers))


def _placed(cfg: HapticsConfig, s: ServedFinger, source: str) -> Finger:
    pos = cfg.position_m(s.finger)
    if pos is None:
        known = ", ".join(f.name for f in cfg.fingers + cfg.extra_fingers)
        raise ConfigError(source, f"{s.key or s.drone}.finger", f"finger {s.finger!r} has no position in "
                                                                 f"{cfg.source} (fingers there: {known})")
    return Finger(s.finger, pos, s.drone)


def hand_configs(cfg: HapticsConfig, hands, served: Optional[Iterable[ServedFinger]] = None,
                 source: str = "crazyflies.yaml", overrides: Optional[Dict[str, str]] = None,
                 overrides_source: str = "~finger_drones") -> Dict[str, HapticsConfig]:
    """hand name -> its HapticsConfig, for the hands (a dandelion.hands.Hands) that have at least one drone.

    served: the drones of crazyflies.yaml that carry a `finger` (None: no crazyflies.yaml). overrides: finger ->
    cf<id> for the default hand, applied last (the node's ~finger_drones). Raises ConfigError naming the key
    (an unknown hand, a finger without a position, a drone serving two fingers)."""
    by_hand = served_by_hand(hands, served or (), source)
    out = {}
    for i, h in enumerate(hands.hands):
        mine = by_hand[h.name]
        if i == 0:
            c = cfg
            if mine:
                names = set(cfg.finger_names)
                c = cfg.with_drones({s.finger: s.drone for s in mine if s.finger in names}, source)
                added = tuple(_placed(cfg, s, source) for s in mine if s.finger not in names)
                c = replace(c, fingers=c.fingers + added)
            if overrides:
                c = c.with_drones(overrides, overrides_source)
        else:
            c = replace(cfg, fingers=tuple(_placed(cfg, s, source) for s in mine))
        if h.fingers:           # in the hand's own order (hands.yaml), e.g. thumb to little
            order = {n: j for j, n in enumerate(h.fingers)}
            c = replace(c, fingers=tuple(sorted(c.fingers, key=lambda f: order.get(f.name, len(order)))))
        if h.side == "left":
            c = mirrored(c)
        if c.fingers:
            out[h.name] = c
    seen = {}
    for name, c in out.items():
        for f in c.fingers:
            if f.drone in seen:
                raise ConfigError(source, f.drone, f"serves two fingers: {seen[f.drone]} and {name}/{f.name}")
            seen[f.drone] = f"{name}/{f.name}"
    return out


class HandRouter:
    """Contacts to the renderer of their hand (one HapticRenderer, and so one Player, per hand: a finger's job is
    per hand, and one hand's END never stops the other's motors).

    hands: a dandelion.hands.Hands; renderers: hand name -> HapticRenderer, for the hands that have drones.
    A contact naming an unknown hand, or a hand without drones, is refused with the reason (nothing vibrates)."""

    def __init__(self, hands, renderers: Dict[str, HapticRenderer]):
        self.hands = hands
        self.renderers = dict(renderers)
        self._owner = {f.drone: name for name, r in self.renderers.items() for f in r.cfg.fingers}

    def route(self, hand: str):
        """(hand name, its renderer) for a Contact's `hand` field; raises Refused naming an unknown hand."""
        spec = self.hands.get(hand or "")
        if spec is None:
            raise Refused(f"unknown hand {hand!r} (hands in {self.hands.source}: {', '.join(self.hands.names)})")
        r = self.renderers.get(spec.name)
        if r is None:
            raise Refused(f"hand {spec.name!r} has no drones (no drone serves one of its fingers)")
        return spec.name, r

    def begin(self, hand: str, surface: str, **kw) -> Outcome:
        """HapticRenderer.begin on the contact's hand; Outcome.hand names it."""
        try:
            name, r = self.route(hand)
        except Refused as exc:
            return Outcome(None, None, str(exc), hand=hand)
        return replace(r.begin(surface, **kw), hand=name)

    def end(self, hand: str, fingers: Optional[Sequence[str]] = None) -> Outcome:
        """Stop the named fingers (empty: all) of that hand only."""
        try:
            name, r = self.route(hand)
        except Refused as exc:
            return Outcome(None, None, str(exc), hand=hand)
        return replace(r.end(fingers), hand=name)

    def set_link(self, drone: str, up: bool) -> bool:
        """A drone's link went down or came back: told to the renderer of the hand the drone serves."""
        name = self._owner.get(drone)
        return name is not None and self.renderers[name].set_link(drone, up)

    @property
    def drones(self) -> tuple:
        return tuple(self._owner)

    def close(self) -> None:
        for r in self.renderers.values():
            r.player.close()
