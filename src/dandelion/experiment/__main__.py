"""python -m dandelion.experiment square [options]   (the paper's square-following experiment, headless)

Example: python -m dandelion.experiment square --controllers star,ring,tree,apf,rigid --runs 3 --out out/square
"""
import argparse
from dataclasses import replace
import os
import sys

# Set before numpy loads. The headless loop is single-threaded work on arrays of a few elements: BLAS worker
# threads only spin beside it (~10 % of a core measured on this shared 2-core machine). One thread unless
# the caller chose otherwise; results do not depend on it.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from dandelion.config import ConfigError, load_yaml
from dandelion.core.dynamics import DroneModelParams
from dandelion.core.params import ControlParams, FollowParams
from dandelion.core.setpoint import SetpointMode
from dandelion.core.topology import TopologyError
from dandelion.experiment.stacks import PIPELINES, STACKS, SquareConfig
from dandelion.experiment.trajectory import SquareTrajectory


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m dandelion.experiment", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="experiment", required=True)
    sq = sub.add_parser("square", help="square following (paper §IV.A, Tables I–II, Figs. 6–7)")
    sq.add_argument("--controllers", default="star,ring,tree,apf,rigid",
                    help="comma list: star, ring, tree, apf, rigid or a graph name from --config")
    sq.add_argument("--runs", type=int, default=3)
    sq.add_argument("--out", required=True, help="output directory")
    sq.add_argument("--setpoint", default="position",
                    help="position | full-state | position,full-state (both: full-state rows are extra rows)")
    sq.add_argument("--follow", default="paper",
                    help="paper | feedforward | steady, or a comma list (the others are extra rows): how the "
                         "impedance links' reference follows the hand (follow.tracking, docs/control.md)")
    sq.add_argument("--predict-s", type=float, default=None,
                    help="outside paper mode, predict the hand this far ahead (s), default 0")
    sq.add_argument("--no-response", action="store_true",
                    help="skip the jitter-at-rest and push measurements of each row")
    sq.add_argument("--kv", type=float, default=None, help="velocity gain K_v (N·s/m), default 12.6")
    sq.add_argument("--force-sign", type=float, choices=(-1.0, 1.0), default=None,
                    help="F = sign·K_v·v; -1 (default) lags the hand, +1 as printed in the paper's eq. 2")
    sq.add_argument("--rate-hz", type=float, default=None, help="control loop rate, default 100")
    sq.add_argument("--mocap-noise-m", type=float, default=0.001)
    sq.add_argument("--pipeline", choices=sorted(PIPELINES), default="ideal",
                    help="latency preset: ideal (0, 0) or lab (30 ms mocap→controller, 50 ms setpoint→drone)")
    sq.add_argument("--mocap-latency-s", type=float, default=None, help="overrides the preset")
    sq.add_argument("--setpoint-latency-s", type=float, default=None, help="overrides the preset")
    sq.add_argument("--laps", type=int, default=3)
    sq.add_argument("--seed", type=int, default=0)
    sq.add_argument("--config", default=None, help="a YAML file with control sections (impedance, apf, ...)")
    sq.add_argument("--stack", default="headless", help=f"available: {', '.join(STACKS)}")
    sq.add_argument("--substep-s", type=float, default=None,
                    help="drone model integration step (default the model's 2 ms)")
    sq.add_argument("--no-plots", action="store_true")
    return ap


def config_from_args(a) -> SquareConfig:
    d = load_yaml(a.config) if a.config else {}
    params = ControlParams.from_dict(d, a.config or "defaults", ignore_unknown_sections=True)
    imp = params.impedance
    if a.kv is not None:
        if not a.kv >= 0:
            raise ValueError(f"--kv must be >= 0, got {a.kv}")
        imp = replace(imp, velocity_gain_ns_m=a.kv)
    if a.force_sign is not None:
        imp = replace(imp, force_sign=a.force_sign)
    follow = params.follow
    if a.rate_hz is not None:
        if not 1 <= a.rate_hz <= 2000:
            raise ValueError(f"--rate-hz must be in [1, 2000], got {a.rate_hz}")
        follow = replace(follow, loop_rate_hz=a.rate_hz)
    if a.predict_s is not None:
        if not 0 <= a.predict_s <= 0.5:
            raise ValueError(f"--predict-s must be in [0, 0.5], got {a.predict_s}")
        follow = replace(follow, predict_s=a.predict_s)
    params = replace(params, impedance=imp, follow=follow)
    lat_m, lat_sp = PIPELINES[a.pipeline]
    lat_m = lat_m if a.mocap_latency_s is None else a.mocap_latency_s
    lat_sp = lat_sp if a.setpoint_latency_s is None else a.setpoint_latency_s
    for name, v in (("--mocap-latency-s", lat_m), ("--setpoint-latency-s", lat_sp), ("--mocap-noise-m", a.mocap_noise_m)):
        if not 0 <= v < 10:
            raise ValueError(f"{name} must be in [0, 10), got {v}")
    drone = DroneModelParams() if a.substep_s is None else DroneModelParams(max_substep_s=a.substep_s)
    return SquareConfig(params=params, trajectory=SquareTrajectory(laps=a.laps), drone=drone.validate(),
                        mocap_noise_m=a.mocap_noise_m, mocap_latency_s=lat_m, setpoint_latency_s=lat_sp)


def main(argv=None):
    a = build_parser().parse_args(argv)
    from dandelion.experiment.square import run_experiment
    from dandelion.core.controllers import make_follow_controller
    from dandelion.core.formation import formation_offsets
    try:
        cfg = config_from_args(a)
        controllers = [c.strip() for c in a.controllers.split(",") if c.strip()]
        modes = [SetpointMode.parse(m).value for m in a.setpoint.split(",") if m.strip()]
        follows = [FollowParams.from_dict({"tracking": f}, "--follow").tracking
                   for f in a.follow.split(",") if f.strip()]
        if not controllers or not modes or not follows:
            raise ValueError("--controllers, --setpoint and --follow need at least one name each")
        n = len(cfg.params.formation.offsets_m)
        for c in controllers:   # fail before running anything
            make_follow_controller(c, cfg.params, formation_offsets(n, cfg.params.formation))
        if a.stack not in STACKS:
            raise ValueError(f"unknown --stack {a.stack!r} (available: {', '.join(STACKS)})")
        run_experiment(controllers, modes, a.runs, cfg, a.out, seed=a.seed, stack=a.stack, plots=not a.no_plots,
                       follows=follows, responses=not a.no_response)
    except (ValueError, ConfigError, TopologyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
