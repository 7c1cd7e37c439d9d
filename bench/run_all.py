"""`make bench`: run every bench/bench_*.py in turn; each prints its own measured figures and ratios.

Usage: python bench/run_all.py [substring ...]   (only the benchmarks whose file name contains one)
Benchmarks never pass or fail on time; a non-zero exit means a benchmark crashed.
A benchmark listed in ARGS runs with those arguments: bench_scale.py in its short --quick mode (a few
minutes) unless BENCH_SCALE_ARGS says otherwise (e.g. BENCH_SCALE_ARGS="--plot docs/scaling.png" for the
600 s state figure, about 45 minutes for 4 sizes); bench_faults_ros.py in its --quick mode (3 sessions).
"""
import glob
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ARGS = {"bench_scale.py": os.environ.get("BENCH_SCALE_ARGS", "--quick").split(),
        "bench_faults_ros.py": ["--quick"]}     # 3 sessions; the 30 of docs/safety.md take ~25 minutes


def main(argv):
    files = sorted(glob.glob(os.path.join(HERE, "bench_*.py")))
    if argv:
        files = [f for f in files if any(a in os.path.basename(f) for a in argv)]
    failed = []
    for i, f in enumerate(files, 1):
        name = os.path.basename(f)
        print(f"\n=== [{i}/{len(files)}] {name} ===", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, f, *ARGS.get(name, [])])
        print(f"=== {name}: exit {rc} after {time.monotonic() - t0:.1f} s ===", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print("benchmarks that crashed: " + ", ".join(failed))
        return 1
    print(f"\n{len(files)} benchmarks ran")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
