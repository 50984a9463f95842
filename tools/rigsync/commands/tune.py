"""`rigsync tune LOG...`: the estimator's noise parameters chosen by scipy on outage replays, scored held apart."""
from __future__ import annotations

import argparse

from .outage_study import _floats, add_replay_options, rig_of


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..tune import PARAMS
    p = sub.add_parser("tune", help="tune the estimator's noise parameters on logs with a reference (scipy, Dask)",
                       description="Chooses " + ", ".join(f"{s}.{k}" for s, k in PARAMS) + " by minimising, "
                                   "with scipy's Nelder-Mead, J = mean(error at the gap's end / tolerance) + 0.5 "
                                   "|ln(mean NEES/2)| + 2 x reliable-miss rate over outage replays of the first half "
                                   "of each log's windows, starting from --config (e.g. the Allan figures of "
                                   "`rigsync allan`); scores the start and the result on the windows of the second "
                                   "half (held apart). Writes OUT/tuning.yaml, OUT/report.md and OUT/report.json.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="LCM logs with IMU, FIX and a reference (TRUTH)")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--rig", help="rig YAML (default: rig.yaml beside the first log)")
    p.add_argument("--config", help="starting tuning YAML (default: the estimator's built-in values)")
    p.add_argument("--gaps", type=_floats, default=[2.0, 5.0, 10.0], help="outage lengths scored, s")
    p.add_argument("--starts", type=int, default=6, help="windows per gap length and log (half tune, half held)")
    p.add_argument("--tolerance", type=float, default=0.25, help="AR tolerance (horizontal), m")
    p.add_argument("--warmup", type=float, default=10.0, help="no outage starts before this many s of the log")
    p.add_argument("--tail", type=float, default=3.0, help="s of log kept after each outage")
    p.add_argument("--max-evals", type=int, default=40, help="objective evaluations of the optimiser")
    p.add_argument("--reference", help="reference channel (default: TRUTH)")
    add_replay_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import tune
    rig = rig_of(args)
    if args.max_evals < 2 or args.starts < 2:
        raise ValueError("--max-evals and --starts must be >= 2")
    r = tune.tune(args.logs, rig, args.out, args.config, args.gaps, args.starts, args.tolerance, args.warmup,
                  args.tail, args.max_evals, args.workers, args.scheduler, args.fix_channel, args.reference,
                  progress=not args.quiet)
    hb, ha = r["held_apart"]["before"], r["held_apart"]["after"]
    print(f"held apart ({hb['cases']} windows): J {hb['J']:.3f} -> {ha['J']:.3f}, median error at gap end "
          f"{hb['err_end_median_m']:.3f} -> {ha['err_end_median_m']:.3f} m, mean NEES {hb['nees_end_mean']:.2f} "
          f"-> {ha['nees_end_mean']:.2f} (2: consistent), misses {hb['reliable_misses']} -> {ha['reliable_misses']}")
    print(f"tuned on: J {r['tuned_on']['J_before']:.3f} -> {r['tuned_on']['J_after']:.3f} in {r['evaluations']} "
          f"evaluations; wrote {args.out}/tuning.yaml, report.md, report.json")
    return 0
