"""`rigsync allan LOG`: Allan deviation per IMU axis (PNG) and the noise file the estimator's tuning takes."""
from __future__ import annotations

import argparse
import os
import sys

import yaml


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("allan", help="Allan deviation per axis, random walks and bias instability",
                              description="Allan deviation of a static IMU recording, per axis (PNG), with "
                                          "angle/velocity random walk, bias instability and rate random walk "
                                          "read off the curves; writes the estimator's `imu:` noise block.")
    p.add_argument("log", help="rigsync LCM log of a static IMU recording (an hour or more)")
    p.add_argument("-o", "--out", help="output prefix (default: LOG.allan): PREFIX.png, PREFIX.yaml (detail), "
                                       "PREFIX.noise.yaml (estimator tuning block)")
    p.add_argument("--channel", default="IMU", help="IMU channel, imu_t (default: %(default)s)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..calib import allan, imu
    t, g, a = imu.read_imu(args.log, args.channel)
    if len(t) < 1000:
        raise ValueError(f"{args.log}: only {len(t)} IMU samples: record a long static stretch (an hour or more)")
    res = allan.analyse(t, g, a)
    pre = args.out or args.log + ".allan"
    allan.plot(res, pre + ".png")
    detail = {k: v for k, v in res.items() if k != "curves"}
    detail["curves"] = {k: {"tau_s": tau.tolist(), "adev": ad.tolist()} for k, (tau, ad) in res["curves"].items()}
    with open(pre + ".yaml", "w") as f:
        f.write("# rigsync allan: per-axis noise terms (white_density in unit*sqrt(s), i.e. unit/sqrt(Hz))\n")
        yaml.safe_dump(detail, f, sort_keys=False)
    noise = allan.estimator_noise_file(res)
    with open(pre + ".noise.yaml", "w") as f:
        f.write(f"# rigsync allan from {os.path.basename(args.log)} ({res['duration_s']:.0f} s, worst axis): "
                "pass to rigsync-estimator --config\n")
        for w in res["warnings"]:
            f.write(f"# WARNING: {w}\n")
        yaml.safe_dump(noise, f, sort_keys=False)
    for k, v in res["axes"].items():
        if k.startswith("gyro"):
            print(f"{k}: ARW {v['arw_deg_sqrt_h']:.4f} deg/sqrt(h), bias instability "
                  f"{v['bias_instability_deg_h']:.3f} deg/h at {v['bias_tau_s']:.1f} s")
        else:
            print(f"{k}: VRW {v['vrw_m_s_sqrt_h']:.5f} m/s/sqrt(h), bias instability "
                  f"{v['bias_instability_mg']:.4f} mg at {v['bias_tau_s']:.1f} s")
    for w in res["warnings"]:
        print(f"WARNING: {w}", file=sys.stderr)
    print(f"wrote {pre}.png, {pre}.yaml, {pre}.noise.yaml")
    return 0
