"""What following must not cost: jitter at rest and the response to a push (headless, seeded).

- ``jitter_at_rest``: the hand held still under mocap noise; the RMS deviation of the drones' setpoints and
  of their mocap positions from their means, after the start has settled.
- ``disturbance_response``: a step disturbance on one drone (the one most others hang from) while the hand moves on a circle (the
  speed of a hand reaching for an object), a force held from ``push_at_s`` on, or its reference moved by a
  step. The run is flown twice with the same seed, with and without the push; the difference of the two is
  the response alone (the noise draws are the same). Reported for the pushed drone (peak displacement along
  the push, and the time after which it stays within 10 % of the peak of its final value) and for the other
  drones (their peak displacement: how much they yield through the topology).

Both use HeadlessStack.fly with the hand on ``HandOnCircle`` (speed 0: still)."""
from dataclasses import replace
import math

import numpy as np

from dandelion.experiment.stacks import HeadlessStack, SquareConfig
from dandelion.sim.hand import Circle

SETTLE_BAND = 0.10        # settled: within this fraction of the peak displacement of the final value


class HandOnCircle:
    """The hand as the stacks read the square's leader (duration_s, vectorized sample(t) -> pos, vel): on
    dandelion.sim.hand's Circle (radius_m, speed_m_s, ramped in over ramp_s) around start_m, or at rest at
    start_m for speed 0."""

    def __init__(self, speed_m_s=0.25, radius_m=0.15, duration_s=12.0, ramp_s=1.0, start_m=(0.0, 0.0, 1.0)):
        self.duration_s = float(duration_s)
        self.start_m = np.asarray(start_m, float)
        laps = (duration_s + 2 * ramp_s) * speed_m_s / (2 * math.pi * radius_m)
        self._circle = (Circle(center=self.start_m, radius_m=radius_m, speed_m_s=speed_m_s, laps=laps,
                               ramp_s=ramp_s) if speed_m_s > 0 else None)

    def sample(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, float))
        if self._circle is None:
            return np.tile(self.start_m, (len(t), 1)), np.zeros((len(t), 3))
        pv = [self._circle.sample(x) for x in t.tolist()]
        return np.array([p for p, _ in pv]), np.array([v for _, v in pv])


def jitter_at_rest(controller: str, config: SquareConfig, seed: int, duration_s=10.0, settle_s=3.0) -> dict:
    """RMS (m) over time, drones and axes of setpoint and drone mocap positions minus their means."""
    cfg = replace(config, trajectory=HandOnCircle(speed_m_s=0.0, duration_s=duration_s))
    log = HeadlessStack().fly(controller, cfg, seed, on_tick=lambda t, c: None)
    keep = log.t >= settle_s

    def rms(x):
        x = x[keep]
        return float(np.sqrt(np.mean((x - x.mean(axis=0)) ** 2)))
    return {"jitter_setpoint_m": rms(log.setpoints), "jitter_drone_m": rms(log.drones)}


def _settling_s(t, r, push_at_s):
    """Time after push_at_s from which |r − r_final| stays within SETTLE_BAND of max |r|."""
    peak = float(np.max(np.abs(r)))
    final = float(np.mean(r[-20:]))
    out = np.nonzero(np.abs(r - final) > SETTLE_BAND * peak)[0]
    return 0.0 if len(out) == 0 else float(t[out[-1]] - push_at_s)


def disturbance_response(controller: str, config: SquareConfig, seed: int, kind="force", size=2.0,
                         push_at_s=4.0, duration_s=10.0, hand_speed_m_s=0.25) -> dict:
    """kind: "force" (size N along +x on the drone's links, held) or "position" (its reference moved by size
    m along +x). Returns the pushed drone's peak displacement (m) and settling time (s), for its setpoint and
    for the drone, and the other drones' largest peak (m)."""
    if kind not in ("force", "position"):
        raise ValueError(f"disturbance_response: kind must be force or position, got {kind!r}")
    cfg = replace(config, trajectory=HandOnCircle(speed_m_s=hand_speed_m_s, duration_s=duration_s))
    state = {"done": False, "drone": 0}

    def push(t, ctrl):
        if state["done"] or t < push_at_s - 1e-9:
            return
        if not hasattr(ctrl, "push"):
            raise ValueError(f"controller {controller!r} has no impedance links to push")
        n = ctrl.n
        # The drone most others hang from (the most outgoing links; the first on a tie): its push shows
        # how the others yield through the topology.
        par = ctrl.topology.parent
        i = int(np.argmax(np.bincount(par[par >= 0], minlength=n))) if np.any(par >= 0) else 0
        state["drone"] = i
        if kind == "force":
            f = np.zeros((n, 3))
            f[i, 0] = size
            ctrl.push(f)
        else:
            ctrl.displace(i, [size, 0.0, 0.0])
        state["done"] = True

    st = HeadlessStack()
    base = st.fly(controller, cfg, seed, on_tick=lambda t, c: None)
    pushed = st.fly(controller, cfg, seed, on_tick=push)
    after = base.t >= push_at_s - 1e-9
    t = base.t[after]
    d_sp = (pushed.setpoints - base.setpoints)[after]          # (T, N, 3)
    d_dr = (pushed.drones - base.drones)[after]
    i = state["drone"]
    r_sp, r_dr = d_sp[:, i, 0], d_dr[:, i, 0]
    others = np.linalg.norm(np.delete(d_sp, i, axis=1), axis=-1)
    return {"peak_setpoint_m": float(np.max(np.abs(r_sp))), "settle_setpoint_s": _settling_s(t, r_sp, push_at_s),
            "peak_drone_m": float(np.max(np.abs(r_dr))), "settle_drone_s": _settling_s(t, r_dr, push_at_s),
            "peak_others_m": float(others.max()) if others.size else 0.0,
            "drone": i + 1, "kind": kind, "size": size, "expected_final_m": size / config.params.impedance.stiffness_n_m
            if kind == "force" else 0.0}


def response_metrics(controller: str, config: SquareConfig, seed: int) -> dict:
    """Jitter at rest and the force and position step responses, flat (keys prefixed force_ / position_)."""
    out = dict(jitter_at_rest(controller, config, seed))
    for kind, size in (("force", 2.0), ("position", 0.1)):
        try:
            r = disturbance_response(controller, config, seed, kind=kind, size=size)
        except ValueError:            # no impedance links (apf, rigid): nothing to push
            r = {}
        for k in ("peak_setpoint_m", "settle_setpoint_s", "peak_drone_m", "settle_drone_s", "peak_others_m"):
            out[f"{kind}_{k}"] = r.get(k)
    return out


RESPONSE_KEYS = ("jitter_setpoint_m", "jitter_drone_m") + tuple(
    f"{kind}_{k}" for kind in ("force", "position")
    for k in ("peak_setpoint_m", "settle_setpoint_s", "peak_drone_m", "settle_drone_s", "peak_others_m"))
