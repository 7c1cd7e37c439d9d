"""What a run of campaign sessions tries, and the plan that makes a run try everything at least once.

A session's random draw (``Scenario.generate``) picks none to five faults; over a few dozen sessions some fault
kinds, and some of the service calls' variants (``SERVICE_VARIANTS``), are never drawn. The coverage plan
fixes that per *block* of ``block`` consecutive sessions (indices ``b*block … (b+1)*block - 1``): every
target variant that no session of the block drew gets one fault added to one session of the block that lacks
it (the one with the fewest added so far, ties in a seeded random order), at a random script time. The plan
of a block depends only on the campaign's seed, the block's number and its size, so ``scenario(seed, index,
block)`` gives session ``index`` the same scenario whether it runs in the whole campaign or alone, and the
drawn faults stay those of the headless campaign's session of that index (the added ones come after them).

Which faults count is the caller's ``takes(fault)``: the ROS bench cannot play a drone's mocap dropout or
freeze, nor clock jitter (``ros_takes``). An added mocap fault goes to the hand when its drone subject would not
be taken; a kind no fault of which is taken (clock_jitter through ROS) is no target.

Where the added faults fall: a takeoff while the drones rest (before Unity reports proximity), an emergency,
a land and set_topology while the swarm follows (after the script's wait for FOLLOW, before proximity goes
off), a reset after a session's emergency stop (0.5–3 s after it: the operator checked the drones), everything
else anywhere in the script, as the random draw places it. A session with an emergency stop (drawn or added)
gets no other added service call but that reset: after the stop nothing flies.
"""
from dataclasses import replace
from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np

from dandelion.faults import scenario as scen
from dandelion.faults.campaign import session_seed

SERVICE_VARIANTS = ("takeoff", "land", "emergency", "reset", "set_topology good", "set_topology bad")
DEFAULT_BLOCK = 10
FLYING_SERVICES = ("emergency", "land", "set_topology good", "set_topology bad")
_STREAM = 0x636F76          # the plan's own random stream, apart from the scenario's
# Faults the ROS stack cannot play: a drone's mocap cannot stop or freeze (the sim node publishes its truth)
# and the stack runs on the host's clock.
ROS_UNMAPPED = {"mocap_dropout": "drone", "mocap_frozen": "drone", "clock_jitter": "all"}


def ros_takes(f: scen.Fault) -> bool:
    """Whether the ROS bench can play fault ``f`` (bench/bench_faults_ros.py says how it plays each)."""
    kind = ROS_UNMAPPED.get(f.kind)
    return not (kind == "all" or (kind == "drone" and f.subject != "hand"))


def takes_all(f: scen.Fault) -> bool:
    return True


def variant(f: scen.Fault) -> str:
    """The fault's kind, or for a service call which one: takeoff … reset, "set_topology good" or "bad"."""
    if f.kind != "service":
        return f.kind
    name, arg = f.value
    if name == "set_topology":
        return "set_topology good" if arg in scen.GOOD_TOPOLOGIES else "set_topology bad"
    return name


def targets(takes: Callable = takes_all) -> Tuple[str, ...]:
    """The variants a covered run draws: every fault kind but "service" (split into SERVICE_VARIANTS), less
    the kinds of which ``takes`` accepts no fault."""
    out = []
    for kind in scen.FAULT_KINDS:
        if kind == "service":
            out += SERVICE_VARIANTS
        elif _takeable(kind, takes):
            out.append(kind)
    return tuple(out)


def _takeable(kind, takes) -> bool:
    probe = scen.Fault(kind, 0.0, 0.0, "hand" if kind.startswith("mocap_") else 0)
    return takes(probe)


def _windows(sc: scen.Scenario) -> Dict[str, Tuple[float, float]]:
    """Script-time windows: "rest" before proximity on, "follow" from the wait for FOLLOW (+0.5 s) to
    proximity off, "all" the whole script."""
    s = sc.session
    on = [e.t_s for e in s.events if e.kind == "proximity" and e.value]
    off = [e.t_s for e in s.events if e.kind == "proximity" and not e.value]
    wait = [b.t_s for b in s.barriers if b.state == "FOLLOW"]
    t_on = on[0] if on else 0.0
    t0 = (wait[0] if wait else t_on) + 0.5
    t1 = off[-1] if off and off[-1] > t0 else s.duration_s
    return {"rest": (0.0, max(t_on, 1e-3)), "follow": (t0, max(t1, t0 + 1e-3)), "all": (0.0, s.duration_s)}


def covering_fault(rng, v: str, sc: scen.Scenario, takes: Callable = takes_all, after_s=None) -> scen.Fault:
    """One fault of variant ``v`` for scenario ``sc`` (random values as the random draw makes them); a reset
    with ``after_s`` (an emergency stop's script time) comes 0.5–3 s after it."""
    win = _windows(sc)
    if v in SERVICE_VARIANTS:
        lo, hi = win["rest" if v == "takeoff" else "follow" if v in FLYING_SERVICES else "all"]
        if v == "reset" and after_s is not None:
            hi = min(after_s + 3.0, sc.session.duration_s - 0.05)     # still inside the script
            lo = min(after_s + 0.5, hi)
        t = float(rng.uniform(lo, hi))
        if v.startswith("set_topology"):
            pool = scen.GOOD_TOPOLOGIES if v.endswith("good") else scen.BAD_TOPOLOGIES
            return scen.Fault("service", t, 0.0, None, ("set_topology", str(rng.choice(pool))))
        return scen.Fault("service", t, 0.0, None, (v, None))
    f = scen.make_fault(rng, v, sc.session.duration_s, sc.n_drones)
    if not takes(f) and v.startswith("mocap_"):
        f = replace(f, subject="hand")
    return f


def _emergency_s(faults):
    """The script time of the first emergency stop among ``faults``, or None."""
    return min((f.t_s for f in faults if variant(f) == "emergency"), default=None)


def plan_block(seed: int, block: int, size: int = DEFAULT_BLOCK, takes: Callable = takes_all,
               scenarios: Dict[int, scen.Scenario] = None) -> Dict[int, List[scen.Fault]]:
    """{session index: the faults added to it} for block ``block`` of ``size`` sessions of campaign ``seed``."""
    idx = list(range(block * size, (block + 1) * size))
    scs = scenarios or {}
    scs = {k: scs.get(k) or scen.Scenario.generate(session_seed(seed, k)) for k in idx}
    drawn = {k: {variant(f) for f in scs[k].faults if takes(f)} for k in idx}
    rng = np.random.default_rng([_STREAM, seed, block, size])
    order = [idx[j] for j in rng.permutation(len(idx))]
    added: Dict[int, List[scen.Fault]] = {k: [] for k in idx}
    for v in targets(takes):
        if any(v in drawn[k] for k in idx):
            continue

        def lacks(k):
            return v not in drawn[k] and all(variant(f) != v for f in added[k])

        def stopped(k):
            return _emergency_s(list(scs[k].faults) + added[k])

        def fits(k):
            if not lacks(k) or v not in SERVICE_VARIANTS:
                return lacks(k)
            if v == "reset":
                return stopped(k) is not None
            if stopped(k) is not None:
                return False
            return v != "emergency" or not any(f.kind == "service" for f in added[k])
        pool = [k for k in order if fits(k)] or [k for k in order if lacks(k)] or order
        k = min(pool, key=lambda j: len(added[j]))          # min keeps the first of equals: the seeded order
        after = stopped(k) if v == "reset" else None
        added[k].append(covering_fault(rng, v, scs[k], takes, after))
    return added


def scenario(seed: int, index: int, block: int = DEFAULT_BLOCK,
             takes: Callable = takes_all) -> Tuple[scen.Scenario, List[scen.Fault]]:
    """Session ``index`` of campaign ``seed`` with its block's coverage faults (block 0: none added); returns
    (the scenario, the faults added to it)."""
    sc = scen.Scenario.generate(session_seed(seed, index))
    if block <= 0:
        return sc, []
    add = plan_block(seed, index // block, block, takes, {index: sc})[index]
    return replace(sc, faults=sorted(list(sc.faults) + add, key=lambda f: f.t_s)), add


def counts(faults_per_session: Sequence[Sequence[scen.Fault]], takes: Callable = takes_all) -> dict:
    """How many sessions drew each fault kind and each service variant (taken faults only), and how many
    drew a kind only as faults ``takes`` refuses ("not_taken")."""
    kinds = {k: 0 for k in scen.FAULT_KINDS}
    services = {v: 0 for v in SERVICE_VARIANTS}
    not_taken = {}
    for faults in faults_per_session:
        taken = [f for f in faults if takes(f)]
        for k in {f.kind for f in taken}:
            kinds[k] += 1
        for v in {variant(f) for f in taken if f.kind == "service"}:
            services[v] += 1
        for k in {f.kind for f in faults if not takes(f)} - {f.kind for f in taken}:
            not_taken[k] = not_taken.get(k, 0) + 1
    missing = [v for v in targets(takes) if not (services.get(v) if v in services else kinds.get(v))]
    return {"sessions_per_kind": kinds, "sessions_per_service": services, "sessions_not_taken": not_taken,
            "missing": missing}
