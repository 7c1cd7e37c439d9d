"""`python -m dandelion.study run|simulate|analyze` (docs/study.md).

  run --participant ID --out DIR [--seed S] [--dry-run] [--no-demo] [--config haptics.yaml] [--sweeps K]
      the protocol: demonstration, then 24 blind trials; answers typed on stdin; resumable.
      Patterns are played by publishing Contact BEGIN/END to the haptics node (ROS, through the presenter
      factory that `python -m dandelion.study` passes in: dandelion.ros.study_presenter), or not at all
      with --dry-run.
  simulate --confusion FILE --participants N --seed S --out DIR [--prefix sim]
      synthetic participants whose answers follow a 12x12 row-stochastic matrix (JSON).
  analyze DIR --out OUT
      OUT/analysis.json, OUT/confusion.md, OUT/confusion.png over every participant in DIR.
"""
import argparse
import os
import sys

from dandelion.config import ConfigError
from dandelion.study.protocol import DryRunPresenter, StudyError, run_session

DEFAULT_HAPTICS = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                "..", "..", "..", "config", "haptics.yaml"))


def _ask(prompt):
    try:
        return input(prompt)
    except EOFError:
        return None


def _parser():
    ap = argparse.ArgumentParser(prog="python -m dandelion.study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run or resume one participant's session")
    r.add_argument("--participant", required=True)
    r.add_argument("--out", required=True, help="directory of participant_<ID>.jsonl files")
    r.add_argument("--seed", type=int, default=None, help="trial-order seed (default: from the id)")
    r.add_argument("--dry-run", action="store_true", help="no ROS; nothing vibrates")
    r.add_argument("--no-demo", action="store_true", help="skip the demonstration")
    r.add_argument("--config", default=DEFAULT_HAPTICS, help="haptics.yaml (for the pattern durations)")
    r.add_argument("--sweeps", type=int, default=2, help="sweeps per presentation (default 2)")
    s = sub.add_parser("simulate", help="synthetic participants from a confusion matrix")
    s.add_argument("--confusion", required=True)
    s.add_argument("--participants", type=int, required=True)
    s.add_argument("--seed", type=int, required=True)
    s.add_argument("--out", required=True)
    s.add_argument("--prefix", default="sim")
    a = sub.add_parser("analyze", help="confusion matrix, recognition and ANOVAs")
    a.add_argument("dir")
    a.add_argument("--out", required=True)
    return ap


def main(argv=None, ros_presenter=None) -> int:
    """ros_presenter(haptics_config, sweeps) -> Presenter plays the patterns for `run` without --dry-run
    (this module stays pure; the entry point passes the ROS one in)."""
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "run":
            if args.sweeps < 1:
                raise StudyError(f"--sweeps must be >= 1, got {args.sweeps}")
            if args.dry_run:
                presenter = DryRunPresenter()
            elif ros_presenter is None:
                raise StudyError("no presenter to play patterns with; use --dry-run or `python -m dandelion.study`")
            else:
                from dandelion.haptics import load_config
                presenter = ros_presenter(load_config(args.config), args.sweeps)
            st = run_session(args.out, args.participant, presenter, _ask, print, seed=args.seed,
                             demo=not args.no_demo)
            return 0 if st.complete else 3
        if args.cmd == "simulate":
            from dandelion.study.simulate import load_confusion, simulate
            paths = simulate(load_confusion(args.confusion), args.participants, args.seed, args.out, args.prefix)
            print(f"wrote {len(paths)} synthetic participants to {args.out}")
            return 0
        if args.cmd == "analyze":
            from dandelion.study.analysis import run_analysis
            res = run_analysis(args.dir, args.out)
            for n in res["notes"]:
                print(f"warning: {n}", file=sys.stderr)
            print(f"{res['n_participants']} participants, {res['n_trials']} trials: recognition "
                  f"{100 * res['recognition']:.1f} %; wrote {args.out}/analysis.json, confusion.md, confusion.png")
            return 0
    except (StudyError, ConfigError) as exc:
        print(f"study: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nstudy: interrupted; every answer so far is saved, run the same command to resume", file=sys.stderr)
        return 3
    return 2
