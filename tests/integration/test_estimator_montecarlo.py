"""Monte Carlo tests of rigsync-estimator on simulated logs (>= 20 seeds): the accuracy bounds of issue 7."""
import math
import os
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ESTIMATOR = os.path.join(REPO, "build", "bin", "rigsync-estimator")
SEEDS = list(range(int(os.environ.get("RIGSYNC_MC_SEEDS", "20"))))
TOL_M = 0.25
WALK = dict(scenario="walk", duration_s=36.0, fix_rate_hz=15.0, outages=[(25.0, 30.0)])
TROLLEY = dict(scenario="trolley", duration_s=60.0, fix_rate_hz=0.3)
# a long outage, so that the true error does exceed the tolerance and the reliable flag is put to the test
WALK_LONG = dict(scenario="walk", duration_s=28.0, fix_rate_hz=15.0, outages=[(8.0, 26.0)])


def chi2_quantile(p, k):
    """Chi-square quantile (Wilson-Hilferty; good to ~1 % for k >= 10)."""
    # inverse normal by bisection on erf
    lo, hi = -10.0, 10.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p:
            lo = mid
        else:
            hi = mid
    z = 0.5 * (lo + hi)
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def replay(rig, log, out, config=None):
    r = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", log, "--out", out, "--quiet"]
                       + (["--config", config] if config else []),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def run_case(args):
    """Simulates one log, replays it, returns the per-epoch errors and covariances (small arrays)."""
    name, seed, kw, workdir = args
    from rigsync.sim import logsim
    log = os.path.join(workdir, f"{name}_{seed}.lcm")
    out = os.path.join(workdir, f"{name}_{seed}_out.lcm")
    rig = os.path.join(workdir, "rig_trolley.yaml" if kw["scenario"] == "trolley" else "rig.yaml")
    meta = logsim.simulate(log, seed=seed, **kw)
    replay(rig, log, out)
    est = logsim.read_poses(out, "POSE")
    truth = logsim.read_poses(log, "TRUTH")
    c = logsim.compare(est, truth)
    innov = [(r.header.t_ns, r.accepted, r.reason) for r in logsim.read_innovations(out) if r.source == "camera"]
    os.remove(log)
    os.remove(out)
    return name, seed, meta, c, innov


def write_rigs(workdir):
    """The rig files run_case replays with: rig.yaml, and rig_trolley.yaml (its trolley preset: NHC on, tight
    vertical ZUPT)."""
    from rigsync.sim import logsim
    logsim.write_rig(os.path.join(workdir, "rig.yaml"))
    with open(os.path.join(workdir, "rig_trolley.yaml"), "w") as f:
        f.write(open(os.path.join(workdir, "rig.yaml")).read() + "platform: trolley\n")


@pytest.fixture(scope="module")
def mc():
    if not os.path.exists(ESTIMATOR):
        pytest.fail(f"{ESTIMATOR} not built: run make")
    workdir = tempfile.mkdtemp(prefix="rs_est_mc_")
    write_rigs(workdir)
    jobs = []
    for s in SEEDS:
        jobs.append(("walk", s, WALK, workdir))
        jobs.append(("walk_outliers", s, dict(WALK, outlier_fraction=0.05), workdir))
        jobs.append(("trolley", s, TROLLEY, workdir))
        jobs.append(("walk_long", s, WALK_LONG, workdir))
    with ProcessPoolExecutor(max_workers=2) as ex:
        res = list(ex.map(run_case, jobs))
    out = {}
    for name, seed, meta, c, innov in res:
        out.setdefault(name, {})[seed] = (meta, c, innov)
    return out


def horiz(c):
    return np.hypot(c["err"][:, 0], c["err"][:, 1])


def test_walk_outage_end_error_within_tolerance_for_95_percent_of_seeds(mc):
    ends = []
    for seed, (meta, c, _) in sorted(mc["walk"].items()):
        i = np.searchsorted(c["t_s"], 30.0) - 1   # the last pose before fixes return
        ends.append(horiz(c)[i])
    ends = np.array(ends)
    print(f"walk: horizontal error at the end of the 5 s outage: median {np.median(ends):.3f} m, "
          f"95th pct {np.percentile(ends, 95):.3f} m, max {ends.max():.3f} m over {len(ends)} seeds")
    assert np.mean(ends <= TOL_M) >= 0.95, ends


def test_walk_back_within_5_cm_within_2_s_after_fixes_return(mc):
    worst = []
    for seed, (meta, c, _) in sorted(mc["walk"].items()):
        m = c["t_s"] >= 32.0
        worst.append(horiz(c)[m].max())
    worst = np.array(worst)
    print(f"walk: worst horizontal error from 2 s after the outage to the end: max {worst.max():.3f} m")
    assert (worst <= 0.05).all(), worst


def test_trolley_with_fixes_at_0_3_hz_stays_within_tolerance_after_convergence(mc):
    # issue 15's goal: within the tolerance after convergence (at 0.3 Hz, the first six fixes: 20 s), with the
    # trolley preset's constraints loose enough to hold on a trolley this simulator did not make
    worst, start = [], []
    for seed, (meta, c, _) in sorted(mc["trolley"].items()):
        worst.append(horiz(c)[c["t_s"] >= 20.0].max())
        start.append(horiz(c).max())
    worst = np.array(worst)
    print(f"trolley 0.3 Hz: worst horizontal error per seed after 20 s: median {np.median(worst):.3f} m, max "
          f"{worst.max():.3f} m (from the start: max {max(start):.3f} m)")
    assert (worst <= TOL_M).all(), worst


def test_outliers_of_1_7_m_are_all_rejected_and_rms_within_10_percent(mc):
    ratios = []
    missed = 0
    n_out = 0
    sq_out, sq_clean = [], []
    for seed, (meta, c, innov) in sorted(mc["walk_outliers"].items()):
        outliers = {t for t, o in zip(meta["fix_t_ns"], meta["fix_outlier"]) if o}
        n_out += len(outliers)
        for t, acc, reason in innov:
            if t in outliers and acc:
                missed += 1
        clean = mc["walk"][seed][1]
        sq_out.append(horiz(c) ** 2)
        sq_clean.append(horiz(clean) ** 2)
        ratios.append(np.sqrt(np.mean(sq_out[-1]) / np.mean(sq_clean[-1])))
    # the Monte Carlo RMS over all seeds (one seed's RMS is dominated by its own outage drift)
    ratio = np.sqrt(np.mean(np.concatenate(sq_out)) / np.mean(np.concatenate(sq_clean)))
    print(f"outliers: {n_out} injected, {missed} accepted; Monte Carlo RMS ratio outliers/clean {ratio:.3f} "
          f"(per seed {min(ratios):.2f}..{max(ratios):.2f})")
    assert n_out > 0
    assert missed == 0
    assert abs(ratio - 1.0) <= 0.10, ratio


def test_nees_is_within_the_95_percent_chi_square_bounds(mc):
    for name in ("walk", "trolley"):
        runs = mc[name]
        t_common = None
        nees = []
        for seed, (meta, c, _) in sorted(runs.items()):
            e = c["err"][:, :2]
            P = c["cov_p"][:, :2, :2]
            n = np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e)
            keep = c["t_s"] >= 3.0
            nees.append(dict(zip(np.round(c["t_s"][keep], 3), n[keep])))
            ts = set(nees[-1])
            t_common = ts if t_common is None else t_common & ts
        t_common = sorted(t_common)
        M = len(runs)
        avg = np.array([np.mean([r[t] for r in nees]) for t in t_common])   # average over seeds, per epoch
        lo, hi = chi2_quantile(0.025, 2 * M) / M, chi2_quantile(0.975, 2 * M) / M
        inside = np.mean((avg >= lo) & (avg <= hi))
        print(f"{name}: ANEES (2 dof) mean over epochs {avg.mean():.2f}, per-epoch 95 % bounds [{lo:.2f}, {hi:.2f}], "
              f"{100 * inside:.0f} % of epochs inside")
        assert lo <= avg.mean() <= hi


def test_reliable_flag_is_false_whenever_the_true_error_exceeds_the_tolerance(mc):
    misses = 0
    over = 0
    total = 0
    for name in ("walk", "walk_outliers", "trolley", "walk_long"):
        for seed, (meta, c, _) in sorted(mc[name].items()):
            h = horiz(c)
            bad = h > TOL_M
            over += bad.sum()
            misses += (bad & c["reliable"]).sum()
            total += len(h)
    print(f"reliable flag: {over} of {total} poses beyond {TOL_M} m, {misses} of them flagged reliable (misses)")
    assert over > 0    # the long outage does drift beyond the tolerance
    assert misses == 0


def test_replay_is_deterministic(tmp_path):
    from rigsync.sim import logsim
    log = str(tmp_path / "det.lcm")
    rig = str(tmp_path / "rig.yaml")
    logsim.write_rig(rig)
    logsim.simulate(log, seed=5, truth=False, **dict(WALK, duration_s=15.0, outages=[(8.0, 10.0)],
                                                     outlier_fraction=0.05))
    outs = []
    for k in range(2):
        o = str(tmp_path / f"out{k}.lcm")
        replay(rig, log, o)
        outs.append(open(o, "rb").read())
    assert len(outs[0]) > 100000
    assert outs[0] == outs[1]
