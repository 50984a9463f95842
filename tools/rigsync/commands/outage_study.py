"""`rigsync outage-study LOG...`: position drift during camera outages, from offline replays on Dask."""
from __future__ import annotations

import argparse
import os


def _floats(s: str) -> list[float]:
    try:
        v = [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected comma-separated numbers") from None
    if not v or any(x <= 0 for x in v):
        raise argparse.ArgumentTypeError(f"{s!r}: expected positive numbers")
    return v


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("outage-study", help="replay logs with camera fixes removed: error growth against outage "
                                            "length, time to exceed the AR tolerance, reconvergence, reliable misses",
                       description="Replays each log through rigsync-estimator --replay with the camera fixes "
                                   "removed in windows (every --gaps length at --starts start times) or decimated "
                                   "(--fix-rate), and compares each replay with the log's TRUTH (or --reference), "
                                   "else with the full-aiding replay. The replays run on Dask: a local cluster of "
                                   "--workers processes, or --scheduler ADDRESS. Writes OUT/cases.csv and "
                                   "cases.parquet (one row per replay), curve.csv (median and 95 %% band per gap "
                                   "length), growth.png and summary.json.")
    p.add_argument("logs", nargs="+", metavar="LOG", help="LCM logs with IMU and FIX (and TRUTH for a truth study)")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--rig", help="rig YAML (default: rig.yaml beside the first log)")
    p.add_argument("--config", help="estimator tuning YAML (default: the estimator's built-in values)")
    p.add_argument("--gaps", type=_floats, default=[1.0, 2.0, 5.0, 10.0, 20.0], help="outage lengths, s")
    p.add_argument("--starts", type=int, default=10, help="start times per gap length, evenly along each log")
    p.add_argument("--fix-rate", type=_floats, default=[], action="extend",
                   help="also replay with this fraction of the fixes kept (e.g. 0.3; comma-separated; default: none)")
    p.add_argument("--tolerance", type=float, default=0.25, help="AR tolerance (horizontal), m")
    p.add_argument("--warmup", type=float, default=10.0, help="no outage starts before this many s of the log")
    p.add_argument("--tail", type=float, default=5.0, help="s of log kept after each outage (reconvergence)")
    p.add_argument("--reference", help="reference channel (pose_t/truth_t; default: TRUTH when the log has it, "
                                       "else the full-aiding replay)")
    add_replay_options(p)
    p.add_argument("--no-plots", action="store_true", help="no PNG")
    p.set_defaults(func=run)


def add_replay_options(p: argparse.ArgumentParser) -> None:
    """The options every command that replays logs on Dask shares (outage-study, tune)."""
    p.add_argument("--fix-channel", default="FIX", help="camera fix channel")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local Dask worker processes (default: every core, %(default)s here)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://HOST:8786; its workers must "
                                       "see the same files) instead of a local cluster (default: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def rig_of(args: argparse.Namespace) -> str:
    """--rig, or rig.yaml beside the first log; a ValueError when there is none."""
    rig = args.rig or os.path.join(os.path.dirname(os.path.abspath(args.logs[0])), "rig.yaml")
    if not os.path.exists(rig):
        raise ValueError(f"no rig file {rig}: give --rig")
    return rig


def run(args: argparse.Namespace) -> int:
    from .. import outage
    rig = rig_of(args)
    if args.starts < 1 or args.workers < 1:
        raise ValueError("--starts and --workers must be >= 1")
    s = outage.study(args.logs, rig, args.out, args.gaps, args.starts, args.fix_rate, args.config, args.tolerance,
                     args.warmup, args.tail, args.workers, args.scheduler, args.fix_channel, args.reference,
                     progress=not args.quiet, plots=not args.no_plots)
    print(f"{s['cases']} replays on {s['workers']} Dask workers in {s['wall_s']:.1f} s; reference: "
          + ", ".join(sorted(set(s["reference"].values()))))
    for c in s["curve"]:
        if c["kind"] == "gap":
            print(f"gap {c['gap_s']:5.1f} s: error at its end median {c['err_end_median_m']:.3f} m "
                  f"(95 % {c['err_end_p2_5_m']:.3f}..{c['err_end_p97_5_m']:.3f}), exceeded {c['exceeded']}/"
                  f"{c['cases']}, t_exceed {c['t_exceed_median_s']:.2f} s, reconverge "
                  f"{c['t_reconverge_median_s']:.2f} s, reliable misses {c['reliable_misses']}")
        else:
            print(f"fix rate {c['rate']:.2f}: rms {c['err_end_median_m']:.3f} m, p95 {c['err_end_p97_5_m']:.3f} m, "
                  f"runs with reliable misses {c['reliable_misses']}")
    print(f"wrote {args.out}/cases.csv, cases.parquet, curve.csv" + ("" if args.no_plots else ", growth.png"))
    return 0
