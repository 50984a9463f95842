"""`rigsync export LOG -o OUT --format ...`: synchronised datasets in analysis formats, after the offline re-fit."""
from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("export", help="export a log to parquet, csv, euroc, tum, mcap, rosbag2",
                              description="Export a rigsync LCM log. Every clock model is re-fitted over the "
                                          "whole log first (two-sided); t_ns holds the re-fitted time where "
                                          "t_refit is true, t_ns_online the time the service stamped.")
    p.add_argument("log", help="LCM log file")
    p.add_argument("-o", "--out",
                   help="output directory (one sub-directory per format; default: none, required unless --dataset)")
    p.add_argument("--dataset", metavar="DIR",
                   help="append the log to the campaign dataset DIR instead: parquet partitioned "
                        "campaign=/run=/channel= (hive), one schema per channel; query it with `rigsync query DIR` "
                        "(default: none, export to -o)")
    p.add_argument("--campaign", default="default", help="the campaign partition of --dataset")
    p.add_argument("--run", help="the run partition of --dataset (default: the log's file name without extension)")
    p.add_argument("--overwrite", action="store_true", help="--dataset: replace a run of that name")
    p.add_argument("-f", "--format", action="append", default=None,
                   help="parquet, csv, euroc, tum, mcap, rosbag2 (repeat or comma-separate; default parquet)")
    p.add_argument("--no-refit", action="store_true", help="keep the online times only")
    p.add_argument("--channel", action="append", help="export only this channel (repeat; default: every channel)")
    p.add_argument("--camera-yaml", help="camera intrinsics/extrinsics for euroc (keys intrinsics, "
                                         "distortion_coefficients, T_BS, resolution; default: none, the "
                                         "resolution from the log's frames)")
    p.add_argument("--rig", help="rig YAML of the estimator (camera intrinsics and extrinsics for euroc; "
                                 "default: none)")
    p.add_argument("--reference", help="reference trajectory channel (the same body's) for euroc's ground truth "
                                       "and the TUM APE (default: the log's TRUTH; without it, none)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    if args.dataset:
        return run_dataset(args)
    if not args.out:
        raise ValueError("give -o OUT (or --dataset DIR)")
    from .. import export as ex
    fmts = []
    for f in args.format or ["parquet"]:
        fmts += [x.strip() for x in f.split(",") if x.strip()]
    opts = {"camera_yaml": args.camera_yaml, "reference": args.reference, "rig": args.rig}
    man = ex.export(args.log, args.out, fmts, refit=not args.no_refit, progress=not args.quiet,
                    options=opts, channels=set(args.channel) if args.channel else None)
    rep = man["reader"]
    for ch, c in sorted(man["channels"].items()):
        print(f"{ch:12s} {c['type']:18s} {c['messages']:9d} messages, {c['t_ns_refitted']:9d} re-fitted times")
    if rep["skipped"]:
        for s, e in rep["skipped"]:
            print(f"skipped corrupt bytes {s}..{e} ({e - s} bytes)", file=sys.stderr)
    if rep["truncated"]:
        off, have, want = rep["truncated"]
        print(f"truncated last event at byte {off} ({have} of {want} bytes) not exported", file=sys.stderr)
    note = (man.get("euroc") or {}).get("intrinsics_note")
    if note:
        print(f"euroc: {note}", file=sys.stderr)
    print(f"wrote {', '.join(fmts)} to {args.out}")
    return 0


def run_dataset(args: argparse.Namespace) -> int:
    from .. import dataset
    if args.format:
        raise ValueError("--dataset writes parquet only: leave out --format")
    r = dataset.append(args.log, args.dataset, args.campaign, args.run, overwrite=args.overwrite,
                       refit=not args.no_refit, progress=not args.quiet,
                       channels=set(args.channel) if args.channel else None)
    for ch, n in sorted(r["channels"].items()):
        print(f"{ch:12s} {n:9d} rows")
    print(f"appended {args.log} to {args.dataset} as campaign={r['campaign']} run={r['run']}")
    return 0
