"""Cost of turning a dandelion/SwarmState (3 drones) into JSON in each conversion variant of the bridge
(unity_bridge.protocol.convert: stamp form x non-finite choice), and optionally the same with another
checkout's convert.py (`--before path/to/convert.py`, e.g. from `git show <rev>:unity_bridge/protocol/convert.py`).
Best of N interleaved rounds; prints figures and ratios to the default; never fails on time."""
import argparse
import importlib.util
import timeit

import roslib.message

from dandelion.msg import DroneState, SwarmState
from unity_bridge.protocol import convert


def swarm_state(n=3):
    m = SwarmState(state="FOLLOW")
    m.drones = [DroneState(name=f"cf{i}") for i in range(n)]
    return m


def best_us(f, rounds, number=5000):
    return min(timeit.repeat(f, number=number, repeat=rounds)) / number * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--before", help="another convert.py to compare the default variant with")
    a = ap.parse_args()
    resolve = roslib.message.get_message_class
    m = swarm_state()
    c = convert.Converters(resolve)
    variants = [(s, n) for s in convert.STAMP_FORMS for n in convert.NONFINITE_CHOICES]
    for v in variants:
        c.to_json(m, v)
    old = None
    if a.before:
        spec = importlib.util.spec_from_file_location("convert_before", a.before)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        old = mod.Converters(resolve)
        old.to_json(m)
    cases = [("default " + str(convert.DEFAULT_VARIANT), lambda: c.to_json(m))]
    cases += [(str(v), (lambda v=v: c.to_json(m, v))) for v in variants if v != convert.DEFAULT_VARIANT]
    if old is not None:
        cases.append((f"before ({a.before}, default)", lambda: old.to_json(m)))
    # Rounds interleave the cases, so a load swing on this shared machine hits all of them alike.
    best = {name: float("inf") for name, _ in cases}
    for _ in range(a.rounds):
        for name, f in cases:
            best[name] = min(best[name], best_us(f, 1))
    base = best[cases[0][0]]
    print(f"SwarmState, 3 drones, to JSON (best of {a.rounds} interleaved rounds of 5000):")
    for name, _ in cases:
        print(f"  {name}: {best[name]:.2f} us ({best[name] / base:.3f} x default)")

if __name__ == "__main__":
    main()
