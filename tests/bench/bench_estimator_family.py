"""The estimator on the independent scenario family (tests/integration/estfamily.py, issue 15): the Monte Carlo
table per case. Each case runs SEEDS seeds (RIGSYNC_FAMILY_BENCH_SEEDS, default 30) in replay; the columns are the
issue's figures: the error at the outage's end (median, p95, worst), the worst error after convergence, poses
flagged reliable while the true horizontal error exceeds 0.25 m (misses), the time reliable, the horizontal NEES
per degree of freedom averaged over the seeds (mean, and the share of instants inside the 95 % bounds), resets
and restarts, and the replay speed (x real time, from the estimator's own summary line)."""
import os
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "integration"))
import estfamily as F  # noqa: E402

SEEDS = int(os.environ.get("RIGSYNC_FAMILY_BENCH_SEEDS", "30"))
WALK = {"kind": "walk", "duration_s": 30.0}
TROLLEY = {"kind": "trolley", "duration_s": 60.0, "fix_rate_hz": 0.3, "platform": "trolley"}
# name: (case, instant of the outage's end or None, convergence instant for the worst-after column)
CASES = {
    "walk 15 Hz pos-only, 5 s outage": ({**WALK, "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "walk 15 Hz pos-only, 20 s outage": ({**WALK, "duration_s": 40.0, "outages": ((12.0, 32.0),)}, 32.0, 8.0),
    "walk 15 Hz pos-only, 1 s outage, IMU 2x": ({**WALK, "outages": ((20.0, 21.0),), "imu_factor": "high"},
                                                21.0, 8.0),
    "walk 15 Hz pos-only, IMU 0.5x": ({**WALK, "outages": ((20.0, 25.0),), "imu_factor": "low"}, 25.0, 8.0),
    "walk 15 Hz 0.5 deg attitude, 5 s outage": ({**WALK, "outages": ((20.0, 25.0),), "fix_attitude": "good"},
                                                25.0, 8.0),
    "walk 1 Hz ambiguous attitude": ({**WALK, "fix_rate_hz": 1.0, "fix_attitude": "ambiguous"}, None, 15.0),
    "walk 1 Hz pos-only, 0-150 ms late": ({**WALK, "fix_rate_hz": 1.0}, None, 15.0),
    "trolley 0.3 Hz pos-only": (TROLLEY, None, 30.0),
    "trolley 0.3 Hz, handheld preset": ({**TROLLEY, "platform": None}, None, 30.0),
    "static 15 Hz pos-only, 20 s outage": ({"kind": "static", "duration_s": 40.0, "outages": ((15.0, 35.0),)},
                                           35.0, 8.0),
    "walk IMU gap 0.2 s": ({**WALK, "imu_gaps": ((15.0, 0.2),)}, None, 18.0),
    "walk IMU gap 0.5 s": ({**WALK, "imu_gaps": ((15.0, 0.5),)}, None, 18.0),
    "walk IMU gap 2 s (restart)": ({**WALK, "imu_gaps": ((15.0, 2.0),)}, None, 25.0),
    "walk IMU gap 10 s (restart)": ({**WALK, "duration_s": 40.0, "imu_gaps": ((15.0, 10.0),)}, None, 35.0),
    "trolley IMU gap 10 s (restart)": ({**TROLLEY, "duration_s": 90.0, "imu_gaps": ((30.0, 10.0),)}, None, 70.0),
    "walk 5 stalls of 0.4 s": ({**WALK, "stalls": tuple((10.0 + 3 * k, 0.4) for k in range(5))}, None, 8.0),
    "walk one IMU stamp +1 h": ({**WALK, "imu_spike_s": 15.0}, None, 8.0),
    "walk all stamps +1 h from 15 s": ({**WALK, "time_step_s": 15.0}, None, 25.0),
}


def _run(job):
    name, seed = job
    case = F.Case(**CASES[name][0])
    t0 = time.perf_counter()
    r = F.run(case, seed)
    r["wall_s"] = time.perf_counter() - t0
    return name, seed, r


def anees(runs, t_from):
    grids = [dict(zip(np.round(r["t_s"][r["t_s"] >= t_from], 3), F.nees(r, t_from))) for r in runs]
    common = set(grids[0])
    for g in grids[1:]:
        common &= set(g)
    common = sorted(common)
    if not common:
        return float("nan"), float("nan")
    avg = np.array([np.mean([g[t] for g in grids]) for t in common])
    m = len(runs)
    lo, hi = F.chi2_quantile(0.025, 2 * m) / m, F.chi2_quantile(0.975, 2 * m) / m
    return avg.mean() / 2, float(np.mean((avg >= lo) & (avg <= hi)))


def count(r, what):
    m = re.search(what + r" (\d+)", r["summary"])
    return int(m.group(1)) if m else 0


# the columns after the case's name (bench_estimator_adversarial prints the same)
HEADER = (f"{'end med':>7s} {'p95':>6s} {'worst':>6s} {'conv.worst':>10s} {'misses':>6s} {'rel %':>5s} "
          f"{'NEES/dof':>8s} {'in 95%':>6s} {'resets':>6s} {'restarts':>8s} {'x real':>7s}")


def row(runs, t_end, t_conv):
    """One case's columns (HEADER's) over its runs, and its misses."""
    miss = sum(F.misses(r) for r in runs)
    rel = 100 * np.mean(np.concatenate([r["reliable"] for r in runs]))
    if t_end is not None:
        ends = np.array([F.error_at(r, t_end) for r in runs])
        end = f"{np.median(ends):7.3f} {np.percentile(ends, 95):6.3f} {ends.max():6.3f}"
    else:
        end = f"{'-':>7s} {'-':>6s} {'-':>6s}"
    conv = max(float(r["h"][r["t_s"] >= t_conv].max()) if (r["t_s"] >= t_conv).any() else np.nan
               for r in runs)
    ne, inside = anees(runs, 8.0)
    speed = np.median([float(re.search(r"([0-9.]+)x real time", r["summary"]).group(1)) for r in runs])
    return (f"{end} {conv:10.3f} {miss:6d} {rel:5.0f} {ne:8.2f} {100 * inside:5.0f}% "
            f"{sum(count(r, 'resets') for r in runs):6d} {sum(count(r, 'restarts') for r in runs):8d} "
            f"{speed:7.0f}"), miss


def run_all(job, names, seeds, what):
    """job((name, seed)) -> (name, seed, run) for every case and seed on 2 workers; the runs by case's name, after
    a line saying how many took how long."""
    jobs = [(n, s) for n in names for s in range(seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as ex:
        res = list(ex.map(job, jobs))
    by = {}
    for name, _seed, r in res:
        by.setdefault(name, []).append(r)
    print(f"estimator on the {what}: {seeds} seeds per case, {len(jobs)} runs in {time.perf_counter() - t0:.0f} s "
          f"(load average {os.getloadavg()[0]:.1f})")
    return by


def main():
    if not os.path.exists(F.ESTIMATOR):
        print(f"bench_estimator_family: {F.ESTIMATOR} not built", file=sys.stderr)
        return 1
    by = run_all(_run, CASES, SEEDS, "independent family")
    print(f"{'case':44s} {HEADER}")
    total_miss = 0
    for name, (_kw, t_end, t_conv) in CASES.items():
        cols, miss = row(by[name], t_end, t_conv)
        total_miss += miss
        print(f"{name:44s} {cols}")
    print(f"reliable poses beyond 0.25 m over every case: {total_miss}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
