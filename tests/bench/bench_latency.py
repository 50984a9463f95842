"""`rigsync calibrate latency` on simulated logs: the achievable accuracy of the IMU's delivery latency against the
INS, by motion and INS output rate (a known 150 us floor with 20 us of jitter on the IMU's stamps).

For each motion and rate, over seeds: the mean error, its rms, the mean stated 1-sigma, and how often the true
latency lies within 2 stated sigmas; a still rig must be refused.
Usage: python tests/bench/bench_latency.py [--seeds N] [--duration S]
"""
import argparse
import math
import os
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(here)), "tools"))

from rigsync.calib import latency  # noqa: E402
from rigsync.sim import logsim  # noqa: E402

TRUE_US = 150.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=40.0, help="seconds of log per run (default 40)")
    a = ap.parse_args()
    print(f"IMU latency {TRUE_US:.0f} us (+20 us jitter) against the INS, {a.duration:.0f} s logs, {a.seeds} seeds")
    print(f"{'motion':<9} {'INS Hz':>6} {'mean err us':>11} {'rms err us':>10} {'stated 1s us':>12} "
          f"{'within 2s':>9} {'ang acc rad/s2':>14}")
    bad = 0
    with tempfile.TemporaryDirectory() as d:
        log = os.path.join(d, "lat.lcm")
        for motion in ("rock", "walk", "trolley", "static"):
            for hz in (10.0, 100.0):
                errs, sig, acc, inside, refused = [], [], [], 0, 0
                for seed in range(a.seeds):
                    logsim.simulate(log, scenario=motion, duration_s=a.duration, seed=seed, ins_rate_hz=hz,
                                    imu_latency_us=TRUE_US, imu_jitter_us=20.0, truth=False)
                    try:
                        r = latency.calibrate_log(log)
                    except latency.LatencyError:
                        refused += 1
                        continue
                    e = r["latency_us"] - TRUE_US
                    errs.append(e)
                    sig.append(r["sigma_us"])
                    acc.append(r["ang_accel_rms_rad_s2"])
                    inside += abs(e) <= 2 * r["sigma_us"]
                if not errs:
                    print(f"{motion:<9} {hz:6.0f}   refused in {refused} of {a.seeds} runs (the rig did not rotate)")
                    bad += motion != "static"
                    continue
                n = len(errs)
                print(f"{motion:<9} {hz:6.0f} {sum(errs) / n:11.1f} {math.sqrt(sum(x * x for x in errs) / n):10.1f} "
                      f"{sum(sig) / n:12.1f} {inside:>5}/{n:<3} {sum(acc) / n:14.2f}"
                      + (f"  ({refused} refused)" if refused else ""))
                bad += motion == "static"
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
