"""One random session of the fault campaign: the interaction, the swarm's configuration and the faults.

A ``Scenario`` is a pure function of its seed (``Scenario.generate(seed)``), so a session replays exactly
from the one integer the campaign prints. The interaction is a scripted hand (dandelion.sim.session's
builder): approach an object at a random place, Unity reports proximity, wait for the swarm to follow,
one to four touches (random surface, direction, distance and speed), proximity off, leave. Faults are drawn
from FAULT_KINDS, none to five per session, at random times within the script, alone or overlapping.
"""
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from dandelion.sim.session import BEGIN, END, ScriptedSession, SessionBuilder

# Mocap faults name a subject: "hand" or a drone index.
FAULT_KINDS = (
    "mocap_dropout",      # the subject's poses stop arriving for duration_s
    "mocap_frozen",       # the subject's stream goes on with its last pose (a stale stream)
    "mocap_nonfinite",    # NaN or ±Inf poses for duration_s
    "mocap_jump",         # the pose jumps by an offset for duration_s (a marker swap)
    "proximity_flap",     # Unity toggles proximity every 0.03–0.5 s for duration_s
    "contact_storm",      # 20–300 contacts, many malformed, within duration_s
    "link_die",           # the link closes (cflib's connection_lost: the host knows at once)
    "link_hang",          # the link goes silent (the driver's watchdog declares it dead after 0.5 s)
    "link_loss",          # a fraction of the streamed setpoints is lost for duration_s
    "battery_low",
    "battery_critical",
    "service",            # takeoff, land, emergency, reset or set_topology (good and bad names) at any moment
    "clock_jitter",       # the loop's period jitters (×0.5–1.5) and stalls (0.1–0.3 s) all session
)
SERVICES = ("takeoff", "land", "emergency", "reset", "set_topology")
GOOD_TOPOLOGIES = ("star", "ring", "tree", "apf", "rigid")
BAD_TOPOLOGIES = ("pentagram", "", " ", "STAR", "ring;rm -rf", "graph:x", "\x00", "tree" * 40)
SURFACES = ("soft", "rigid", "elastic", "wood", "lava", "")
DIRECTIONS = ("forward", "backward", "right", "left")


@dataclass(frozen=True)
class Fault:
    kind: str
    t_s: float                   # script time it starts
    duration_s: float = 0.0
    subject: object = None       # "hand" or a drone index, for mocap faults; a drone index for link/battery
    value: object = None         # loss fraction, jump offset, service name and argument, ...

    def describe(self) -> str:
        s = f"{self.kind} at {self.t_s:.2f} s"
        if self.duration_s:
            s += f" for {self.duration_s:.2f} s"
        if self.subject is not None:
            s += f" on {'drone %d' % self.subject if isinstance(self.subject, int) else self.subject}"
        if self.value is not None:
            s += f" ({self.value if not isinstance(self.value, np.ndarray) else np.round(self.value, 3).tolist()})"
        return s


@dataclass
class Scenario:
    seed: int
    n_drones: int
    topology: str
    setpoint_mode: str
    link_loss: str
    rate_hz: float
    object_m: np.ndarray
    session: ScriptedSession
    faults: List[Fault] = field(default_factory=list)

    @property
    def jitter(self) -> bool:
        return any(f.kind == "clock_jitter" for f in self.faults)

    @classmethod
    def generate(cls, seed: int, rate_hz: float = 25.0, link_loss: Optional[str] = None,
                 max_faults: int = 5) -> "Scenario":
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 5))
        topology = str(rng.choice(GOOD_TOPOLOGIES))
        mode = str(rng.choice(("position", "full_state")))
        policy = link_loss or str(rng.choice(("land_swarm", "land_drone")))
        obj = np.array([rng.uniform(-0.7, -0.35), rng.uniform(-0.25, 0.25), rng.uniform(0.5, 0.85)])
        session = _interaction(rng, obj)
        t_end = session.duration_s
        k = int(rng.choice([0, 1, 1, 2, 2, 3, 4, 5]))
        faults = [make_fault(rng, str(rng.choice(FAULT_KINDS)), t_end, n) for _ in range(min(k, max_faults))]
        faults.sort(key=lambda f: f.t_s)
        return cls(seed, n, topology, mode, policy, rate_hz, obj, session, faults)

    def describe(self) -> List[str]:
        head = (f"seed {self.seed}: {self.n_drones} drones, {self.topology}, {self.setpoint_mode}, "
                f"link_loss {self.link_loss}, {self.rate_hz:g} Hz, object {np.round(self.object_m, 2).tolist()}, "
                f"script {self.session.duration_s:.1f} s (+ the wait for FOLLOW)")
        return [head] + ["  " + f.describe() for f in self.faults]


def _interaction(rng, obj) -> ScriptedSession:
    approach = np.array([0.3, 0.0, 0.0])
    b = SessionBuilder("campaign", obj - approach)
    b.rest(rng.uniform(0.2, 1.0)).move(approach, v_max_m_s=rng.uniform(0.15, 0.35)).proximity(True)
    b.wait_for("FOLLOW", 15.0).rest(rng.uniform(0.3, 1.5))
    for _ in range(int(rng.integers(1, 5))):
        surface = str(rng.choice(SURFACES[:3]))
        b.touch(surface, str(rng.choice(DIRECTIONS)), rng.uniform(0.04, 0.18), v_max_m_s=rng.uniform(0.08, 0.3))
        b.rest(rng.uniform(0.1, 1.0))
    b.proximity(False).move(-approach, v_max_m_s=rng.uniform(0.15, 0.35)).rest(1.0)
    return b.build()


def make_fault(rng, kind: str, t_end: float, n: int) -> Fault:
    """One fault of ``kind`` at a random time in [0, t_end) of a session of ``n`` drones."""
    t = float(rng.uniform(0.0, t_end))
    dur = float(rng.uniform(0.1, 4.0))
    drone = int(rng.integers(n))
    if kind.startswith("mocap_"):
        subject = "hand" if rng.random() < 0.5 else drone
        value = None
        if kind == "mocap_jump":
            d = rng.normal(size=3)
            value = d / np.linalg.norm(d) * rng.uniform(0.05, 0.5)
        elif kind == "mocap_nonfinite":
            value = str(rng.choice(("nan", "inf", "-inf")))
        return Fault(kind, t, dur, subject, value)
    if kind == "proximity_flap":
        return Fault(kind, t, dur, None, float(rng.uniform(0.03, 0.5)))
    if kind == "contact_storm":
        return Fault(kind, t, min(dur, 2.0), None, int(rng.integers(20, 300)))
    if kind in ("link_die", "link_hang"):
        # A hang may come back (the driver reconnects); a closed link does not within a session.
        back = float(rng.uniform(0.5, 6.0)) if kind == "link_hang" and rng.random() < 0.5 else 0.0
        return Fault(kind, t, back, drone)
    if kind == "link_loss":
        return Fault(kind, t, dur, drone, float(rng.uniform(0.05, 0.5)))
    if kind in ("battery_low", "battery_critical"):
        return Fault(kind, t, 0.0, drone)
    if kind == "service":
        name = str(rng.choice(SERVICES))
        arg = None
        if name == "set_topology":
            arg = str(rng.choice(GOOD_TOPOLOGIES)) if rng.random() < 0.5 else str(rng.choice(BAD_TOPOLOGIES))
        return Fault(kind, t, 0.0, None, (name, arg))
    if kind == "clock_jitter":
        return Fault(kind, 0.0, 0.0, None, float(rng.uniform(0.002, 0.02)))   # stall probability per tick
    raise ValueError(f"unknown fault kind {kind!r}")


def contact_storm(rng, count: int) -> List[Tuple[int, str, str]]:
    """(event, surface, direction) triples, about a third of them malformed."""
    out = []
    for _ in range(count):
        ev = int(rng.choice([BEGIN, END, BEGIN, 7]))
        out.append((ev, str(rng.choice(SURFACES)), str(rng.choice(DIRECTIONS + ("up", "")))))
    return out
