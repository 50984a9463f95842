#!/usr/bin/env python3
"""Outage-study benchmark: the same study (simulated walk logs with TRUTH, every gap length at many start times)
on a local Dask cluster of 1 worker and of 2 (alternated, twice each, the best of each); prints the wall times, the
speed-up and whether the tables agree."""
import argparse
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tools"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--starts", type=int, default=10)
    a = ap.parse_args()
    import numpy as np
    import pandas as pd
    from rigsync import outage
    from rigsync.sim import logsim
    with tempfile.TemporaryDirectory() as d:
        logs = []
        for k in range(a.logs):
            logs.append(os.path.join(d, f"walk{k}.lcm"))
            logsim.simulate(logs[-1], "walk", duration_s=a.duration, seed=10 + k)
        rig = os.path.join(d, "rig.yaml")
        logsim.write_rig(rig)
        res, walls = {}, {1: [], 2: []}
        # alternated and repeated (1, 2, 1, 2), the best of each: the first run warms the caches, the load moves
        for k, w in enumerate((1, 2, 1, 2)):
            r = outage.study(logs, rig, os.path.join(d, f"w{w}-{k}"), starts=a.starts, rates=(0.3,), workers=w,
                             progress=False, plots=False)
            walls[w].append(r["wall_s"])
            res.setdefault(w, r)
        t1, t2 = min(walls[1]), min(walls[2])
        same = res[1]["table"].drop(columns=["growth"]).equals(res[2]["table"].drop(columns=["growth"]))
        same_growth = all(np.array_equal(np.asarray(x, float), np.asarray(y, float), equal_nan=True)
                          for x, y in zip(res[1]["table"]["growth"], res[2]["table"]["growth"]))
        print(f"outage study: {res[1]['cases']} replays of {a.logs} x {a.duration:.0f} s logs; load "
              f"{os.getloadavg()[0]:.1f}; 1 worker {t1:.2f} s (runs {[round(x, 2) for x in walls[1]]}), "
              f"2 workers {t2:.2f} s (runs {[round(x, 2) for x in walls[2]]}): speed-up {t1 / t2:.2f}x; "
              f"tables identical: {same and same_growth}")
        print(pd.DataFrame(res[2]["curve"]).to_string())
    return 0 if same and same_growth else 1


if __name__ == "__main__":
    sys.exit(main())
