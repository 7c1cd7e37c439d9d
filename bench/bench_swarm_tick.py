"""Cost of one swarm-node control tick (dandelion.core.supervisor.Supervisor.tick) per state, 3 and 10 drones,
against the 10 ms budget of the 100 Hz loop. Prints figures and ratios; never fails on time.

The node's loop period is measured, so it jitters from tick to tick (±10 % here, as on a loaded host). A
second table runs FOLLOW on such a jittering period twice in the same run: with the impedance links as the
node runs them (dandelion.core.impedance: the matrices of every period met kept, a new period computed in
closed form) and with a peer, the rule before them: only the last period's matrices kept, recomputed through
scipy's matrix exponential whenever the period moves more than the tolerance from it."""
from contextlib import contextmanager
import time

import numpy as np

import dandelion.core.controllers as controllers
from dandelion.core.impedance import ImpedanceLinks, zoh_discretize
from dandelion.core.state_machine import Event, EventKind, SwarmState
from dandelion.core.supervisor import Supervisor, SwarmParams

BUDGET_S = 0.010
JITTER = 0.10


class LastPeriodLinks(ImpedanceLinks):
    """The peer: one cached period; a period more than the tolerance from it recomputes the matrices (expm)."""

    def matrices(self, period_s):
        last = getattr(self, "_last", None)
        if last is None or abs(period_s - last[0]) > self.params.period_tolerance * last[0]:
            p = self.params
            last = self._last = (period_s,) + zoh_discretize(p.mass_kg, p.damping_ns_m, p.stiffness_n_m, period_s)
            self.recomputations += 1
        return last[1], last[2]


@contextmanager
def links_class(cls):
    saved = controllers.ImpedanceLinks
    controllers.ImpedanceLinks = cls
    try:
        yield
    finally:
        controllers.ImpedanceLinks = saved


def bench(n, state_target, ticks=400, jitter=0.0, seed=1):
    p = SwarmParams.from_dict({}, "bench")
    sup = Supervisor(p, n)
    rng = np.random.default_rng(seed)
    start = np.column_stack([np.zeros(n), np.linspace(0.3 * (n - 1) / 2, -0.3 * (n - 1) / 2, n), np.zeros(n)])
    t = 0.0
    hand = np.array([-0.5, 0.0, 0.7])
    pos = start.copy()

    def feed():
        sup.set_hand(hand + [0.1 * np.sin(t), 0, 0], t)
        for i in range(n):
            sup.set_drone(i, pos[i], t)
    feed()
    sup.post(Event(EventKind.TAKEOFF_REQUEST), t)
    sup.tick(t)
    pos[:, 2] = 0.5
    for _ in range(30):            # takeoff done
        t += 0.01
        feed()
        sup.tick(t)
    if state_target is SwarmState.FOLLOW:
        pos = hand + sup.offsets
        for _ in range(30):
            t += 0.01
            feed()
            sup.tick(t)
    assert sup.machine.state is state_target, sup.machine.state
    costs = []
    for _ in range(ticks):
        t += 0.01 * (1 + rng.uniform(-jitter, jitter))
        feed()
        c0 = time.perf_counter()
        sup.tick(t)
        costs.append(time.perf_counter() - c0)
    return np.array(costs)


def main():
    print("| drones | state | median tick (ms) | p99 (ms) | p99 / 10 ms budget |")
    print("|---|---|---|---|---|")
    for n in (3, 10):
        for st in (SwarmState.APPROACH, SwarmState.FOLLOW):
            c = bench(n, st)
            print(f"| {n} | {st.value} | {np.median(c) * 1e3:.2f} | {np.percentile(c, 99) * 1e3:.2f} | "
                  f"{np.percentile(c, 99) / BUDGET_S:.2f} |")
    print(f"\nFOLLOW on a period jittering ±{JITTER:.0%} (1,000 ticks), the same run:\n")
    print("| drones | impedance matrices | median tick (ms) | p99 (ms) | mean (ms) | mean / peer's |")
    print("|---|---|---|---|---|---|")
    for n in (3, 10):
        with links_class(LastPeriodLinks):
            peer = bench(n, SwarmState.FOLLOW, ticks=1000, jitter=JITTER)
        ours = bench(n, SwarmState.FOLLOW, ticks=1000, jitter=JITTER)
        for name, c in (("last period, expm (peer)", peer), ("every period, closed form (the node's)", ours)):
            print(f"| {n} | {name} | {np.median(c) * 1e3:.2f} | {np.percentile(c, 99) * 1e3:.2f} | "
                  f"{c.mean() * 1e3:.3f} | {c.mean() / peer.mean():.2f} |")


if __name__ == "__main__":
    main()
