"""rigsync-estimator on the independent scenario family (estfamily.py, issue 15): any start heading, an IMU a factor
2 off the tuning, position-only fixes late and off the IMU instants. The suite's share is a few seeds per case;
tests/bench/bench_estimator_family.py runs the big Monte Carlo and prints the table."""
import os
import re
from concurrent.futures import ProcessPoolExecutor

import estfamily as F
import numpy as np
import pytest

SEEDS = int(os.environ.get("RIGSYNC_FAMILY_SEEDS", "10"))

CASES = {
    # hand-held walk, position-only fixes at 15 Hz, a 5 s outage, start heading over the full circle
    "walk15": {"kind": "walk", "duration_s": 30.0, "outages": ((20.0, 25.0),)},
    # trolley on an 8 m circle, position-only fixes at 0.3 Hz
    "trolley03": {"kind": "trolley", "duration_s": 60.0, "fix_rate_hz": 0.3},
    # a lone tag's ambiguous attitude (tens of degrees, stated) at 1 Hz
    "walk1_ambiguous": {"kind": "walk", "duration_s": 30.0, "fix_rate_hz": 1.0, "fix_attitude": "ambiguous"},
}


def _run(job):
    name, seed = job
    return name, seed, F.run(F.Case(**CASES[name]), seed)


@pytest.fixture(scope="module")
def family():
    if not os.path.exists(F.ESTIMATOR):
        pytest.fail(f"{F.ESTIMATOR} not built: run make")
    jobs = [(n, s) for n in CASES for s in range(SEEDS)]
    with ProcessPoolExecutor(max_workers=2) as ex:
        res = list(ex.map(_run, jobs))
    out = {}
    for name, seed, r in res:
        out.setdefault(name, {})[seed] = r
    return out


def anees(runs, t_from):
    """Average NEES over the runs per common instant (2 dof) and the 95 % bounds of that average."""
    grids = [dict(zip(np.round(r["t_s"][r["t_s"] >= t_from], 3), F.nees(r, t_from))) for r in runs]
    common = set(grids[0])
    for g in grids[1:]:
        common &= set(g)
    common = sorted(common)
    avg = np.array([np.mean([g[t] for g in grids]) for t in common])
    m = len(runs)
    return avg, F.chi2_quantile(0.025, 2 * m) / m, F.chi2_quantile(0.975, 2 * m) / m


@pytest.mark.parametrize("name", sorted(CASES))
def test_no_pose_is_reliable_while_the_error_exceeds_the_tolerance(family, name):
    runs = family[name].values()
    misses = [F.misses(r) for r in runs]
    over = sum(int((r["h"] > F.TOL_M).sum()) for r in runs)
    rel = np.mean(np.concatenate([r["reliable"] for r in runs]))
    print(f"{name}: {sum(misses)} reliable poses beyond {F.TOL_M} m ({over} poses beyond it), reliable "
          f"{100 * rel:.0f} % of the time")
    assert sum(misses) == 0, misses
    assert rel > 0.3   # and it does say reliable: a filter that never does would pass the line above


def test_walk_any_heading_outage_end_error(family):
    ends = np.array([F.error_at(r, 25.0) for r in family["walk15"].values()])
    print(f"walk15: error at the 5 s outage's end: median {np.median(ends):.3f} m, p95 "
          f"{np.percentile(ends, 95):.3f} m, worst {ends.max():.3f} m")
    assert np.median(ends) <= 0.15, ends
    assert ends.max() <= 0.6, ends   # none diverges (the start heading was off by up to 180 deg)


def test_trolley_at_0_3_hz_within_tolerance_after_convergence_from_any_heading(family):
    worst = np.array([r["h"][r["t_s"] >= 30.0].max() for r in family["trolley03"].values()])
    print(f"trolley03: worst error after 30 s: median {np.median(worst):.3f} m, worst {worst.max():.3f} m")
    assert (worst <= F.TOL_M).all(), worst


@pytest.mark.parametrize("name", ["walk15", "trolley03"])
def test_nees_within_the_95_percent_bounds(family, name):
    avg, lo, hi = anees(list(family[name].values()), 8.0)
    inside = np.mean((avg >= lo) & (avg <= hi))
    print(f"{name}: ANEES (2 dof) mean {avg.mean():.2f}, bounds [{lo:.2f}, {hi:.2f}], {100 * inside:.0f} % inside")
    assert lo <= avg.mean() <= hi
    assert inside >= 0.6


def test_the_second_fix_of_a_run_is_not_stale(family):
    for name, runs in family.items():
        for seed, r in runs.items():
            m = re.search(r"stale (\d+)", r["summary"])
            assert m and int(m.group(1)) == 0, (name, seed, r["summary"])
