"""Control benchmarks (never pass/fail on time): controller step per tick for N = 3, 10, 50, 100 drones,
and the square experiment's real-time factor.

Targets: controller step p99 < 1 ms at N = 3 and < 5 ms at N = 100; experiment ≥ 100× real time
for one controller run. Prints the measured figures and the ratio against each target."""
import os
import sys
import time

# As in `python -m dandelion.experiment`: one BLAS thread (set before numpy loads; see experiment/__main__.py).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))

from dandelion.core.controllers import make_follow_controller  # noqa: E402
from dandelion.core.dynamics import DroneModelParams  # noqa: E402
from dandelion.core.formation import formation_offsets  # noqa: E402
from dandelion.core.params import ControlParams, SafetyParams  # noqa: E402
from dandelion.core.safety import SafetyFilter  # noqa: E402
from dandelion.experiment.stacks import HeadlessStack, SquareConfig  # noqa: E402

TICKS = 1500
TARGET_P99_MS = {3: 1.0, 100: 5.0}
TARGET_RTF = 100.0
RTF_RUNS = 5


def bench_step(name, n, with_safety):
    params = ControlParams.from_dict({})
    offsets = formation_offsets(n)
    # A geofence that holds the 100-drone grid (2.5 m wide) wherever the hand goes in this bench.
    safety = SafetyFilter(SafetyParams(geofence_min_m=(-4, -4, 0.05), geofence_max_m=(4, 4, 3)))
    c = make_follow_controller(name, params, offsets)
    hand = np.array([0.0, 0.0, 1.0])
    c.reset(0.0, hand, hand + offsets)
    rng = np.random.default_rng(0)
    times = np.empty(TICKS)
    cpu = np.empty(TICKS)
    dp = hand + offsets
    for k in range(TICKS):
        t = (k + 1) * 0.01
        hand = np.array([0.3 * np.sin(t), 0.3 * np.cos(t), 1.0]) + rng.normal(0, 0.001, 3)
        hv = np.array([0.3 * np.cos(t), -0.3 * np.sin(t), 0.0])
        t0, c0 = time.perf_counter(), time.thread_time()
        sp = c.step(t, hand, hv, dp, None)
        if with_safety:
            sp, _ = safety.apply(sp, dp, hand, 0.01)
        times[k] = time.perf_counter() - t0
        cpu[k] = time.thread_time() - c0
        dp = sp.position
    w, wc = times[100:] * 1e3, cpu[100:] * 1e3
    return float(np.median(w)), float(np.percentile(w, 99)), float(np.percentile(wc, 99))


def load_note():
    la = os.getloadavg()[0]
    return f"load average {la:.2f} on {os.cpu_count()} CPUs" + (" (shared machine busy: p99 includes preemption)"
                                                                 if la > (os.cpu_count() or 1) else "")


def main(argv=None):
    """bench_control.py [steps|rtf]: both parts by default."""
    parts = set((argv if argv is not None else sys.argv[1:]) or ("steps", "rtf"))
    if "steps" in parts:
        bench_steps()
    if "rtf" in parts:
        bench_rtf()
    print("\n" + load_note())
    return 0


def bench_steps():
    print("controller step per tick (ms), 100 Hz ticks, 1400 timed; median / p99 of the wall time (includes "
          "preemption by other processes) and p99 of this thread's CPU time; '+safety' includes the safety filter")
    print(load_note())
    print(f"{'controller':>10} {'N':>4} {'median':>7} {'p99':>7} {'+safety':>8} {'p99':>7} {'p99 CPU':>8}  "
          "vs target (p99 with the filter: wall, CPU)")
    for n in (3, 10, 50, 100):
        for name in ("star", "ring", "tree", "apf", "rigid"):
            med, p99, _ = bench_step(name, n, False)
            smed, sp99, scpu = bench_step(name, n, True)
            tgt = TARGET_P99_MS.get(n)
            note = (f"  target {tgt} ms: {sp99 / tgt:.2f}, {scpu / tgt:.2f} of budget" if tgt else "")
            print(f"{name:>10} {n:>4} {med:7.3f} {p99:7.3f} {smed:8.3f} {sp99:7.3f} {scpu:8.3f}{note}", flush=True)


def bench_rtf():
    print("\nsquare experiment, one controller run (3 laps = 28.2 s simulated, headless stack, position setpoints, "
          "5 seeds each; real-time factor = simulated s / wall s, and per CPU second of this process)")
    print(load_note())
    print(f"{'controller':>10} {'drone model step':>17} {'RTF wall':>9} {'best':>6} {'RTF CPU':>8}  runs (wall)"
          f"{'':13}vs target (median wall, CPU)")
    cases = [(name, "2 ms substeps", DroneModelParams()) for name in ("star", "ring", "tree", "apf", "rigid")]
    cases.append(("star", "10 ms (1 substep)", DroneModelParams(max_substep_s=0.01)))
    for name, label, drone in cases:
        cfg = SquareConfig(drone=drone)
        rtfs, cpu_rtfs = [], []
        for seed in range(RTF_RUNS):
            t0, c0 = time.perf_counter(), time.process_time()
            log = HeadlessStack().fly(name, cfg, seed)
            rtfs.append(log.t[-1] / (time.perf_counter() - t0))
            cpu_rtfs.append(log.t[-1] / max(time.process_time() - c0, 1e-9))
        r, rc = float(np.median(rtfs)), float(np.median(cpu_rtfs))
        print(f"{name:>10} {label:>17} {r:8.0f}x {max(rtfs):5.0f}x {rc:7.0f}x  {', '.join(f'{x:.0f}' for x in rtfs):<22} "
              f"target {TARGET_RTF:.0f}x: ratio {r / TARGET_RTF:.2f}, {rc / TARGET_RTF:.2f}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
