"""rigsync-estimator on the independent scenario family (estfamily.py, issue 15): any start heading, an IMU a factor
2 off the tuning, position-only fixes late and off the IMU instants. The suite's share is a few seeds per case;
tests/bench/bench_estimator_family.py runs the big Monte Carlo and prints the table."""
import os
import re
import tempfile

import estfamily as F
import numpy as np
import pytest

SEEDS = int(os.environ.get("RIGSYNC_FAMILY_SEEDS", "10"))

CASES = {
    # hand-held walk, position-only fixes at 15 Hz, a 5 s outage, start heading over the full circle
    "walk15": {"kind": "walk", "duration_s": 30.0, "outages": ((20.0, 25.0),)},
    # trolley on an 8 m circle, position-only fixes at 0.3 Hz
    "trolley03": {"kind": "trolley", "duration_s": 60.0, "fix_rate_hz": 0.3, "platform": "trolley"},
    # a lone tag's ambiguous attitude (tens of degrees, stated) at 1 Hz
    "walk1_ambiguous": {"kind": "walk", "duration_s": 30.0, "fix_rate_hz": 1.0, "fix_attitude": "ambiguous"},
}
# the faults (fewer seeds each): IMU samples lost while walking, upstream stalls (late bursts), IMU stamps +1 h
WALK = {"kind": "walk", "duration_s": 30.0}
FAULTS = {
    "gap0.2": {**WALK, "imu_gaps": ((15.0, 0.2),)},
    "gap0.5": {**WALK, "imu_gaps": ((15.0, 0.5),)},
    "gap2": {**WALK, "imu_gaps": ((15.0, 2.0),)},
    "gap10": {**WALK, "imu_gaps": ((12.0, 10.0),)},
    "trolley_gap10": {"kind": "trolley", "duration_s": 90.0, "fix_rate_hz": 0.3, "imu_gaps": ((30.0, 10.0),),
                      "platform": "trolley"},
    "trolley_gap0.4": {"kind": "trolley", "duration_s": 60.0, "fix_rate_hz": 0.3, "imu_gaps": ((30.0, 0.4),),
                       "platform": "trolley"},
    "stalls": {**WALK, "stalls": tuple((10.0 + 3 * k, 0.4) for k in range(5))},
    "spike": {**WALK, "imu_spike_s": 15.0},
    "time_step": {**WALK, "time_step_s": 15.0},
}
# the position hold (a full ZUPT found the rig still: the position is not integrated): a static table through a 20 s
# outage (heading unobservable from position-only fixes, so never `reliable`), and a rig that starts walking inside an
# outage with the hold on and off (a tuning file that turns it off)
NO_HOLD = os.path.join(tempfile.gettempdir(), f"rs_estfam_no_hold_{os.getpid()}.yaml")
with open(NO_HOLD, "w") as _f:
    _f.write("zupt_full:\n  position_hold: false\n")
STILL_WALK = {"kind": "walk", "duration_s": 20.0, "still_s": 10.0, "outages": ((8.0, 14.0),), "fix_attitude": "good"}
HOLD = {
    "static20": {"kind": "static", "duration_s": 40.0, "outages": ((15.0, 35.0),)},
    "still_walk": STILL_WALK,
    "still_walk_no_hold": {**STILL_WALK, "config": NO_HOLD},
}
CASES.update(HOLD)
NEVER_RELIABLE = {"static20"}
FAULT_SEEDS = int(os.environ.get("RIGSYNC_FAMILY_FAULT_SEEDS", "4"))
CASES.update(FAULTS)
# the first seed of a case (0 unless said): of the family's first 30 trolley runs with a 10 s gap, seeds 8, 9, 10, 14
# and 15 diverged for good after the restart (up to 37 m) while 0-7 recovered; the suite runs 8 on
FIRST_SEED = {"trolley_gap10": 8}


@pytest.fixture(scope="module")
def family():
    jobs = [(n, FIRST_SEED.get(n, 0) + s) for n in CASES
            for s in range(FAULT_SEEDS if n in FAULTS or n.startswith("still_walk") else SEEDS)]
    return F.run_cases(CASES, jobs)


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
    if name in NEVER_RELIABLE:   # a still rig with position-only fixes: the heading is never observed
        assert rel == 0.0
    else:   # it does say reliable: one that never does passes the line above
        assert rel > (0.05 if name in FAULTS else 0.3)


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


@pytest.mark.parametrize("name", ["walk15", "trolley03", "static20"])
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


@pytest.mark.parametrize("name", ["gap0.2", "gap0.5"])
def test_a_short_imu_gap_is_unknown_motion_recovered_on_the_next_fixes(family, name):
    for seed, r in family[name].items():
        assert F.summary_count(r, "IMU gaps") == 1 and F.summary_count(r, "restarts") == 0, r["summary"]
        after = r["t_s"] > 15.0 + float(name[3:]) + 2.0
        assert r["h"][after].max() <= 0.05, (seed, r["h"][after].max())   # back on the fixes
        assert r["h"].max() <= F.TOL_M, (seed, r["h"].max())               # never far off in the gap either


@pytest.mark.parametrize("name", ["gap2", "gap10", "trolley_gap10"])
def test_a_long_imu_gap_restarts_the_filter_cleanly(family, name):
    for seed, r in family[name].items():
        assert F.summary_count(r, "restarts") == 1, r["summary"]
        assert "gap beyond imu.max_gap_s" in r["summary"]
        assert r["h"][r["t_s"] >= r["t_s"][-1] - 5.0].max() <= F.TOL_M, seed   # converged again by the end


def test_stalls_lose_nothing_and_reset_nothing(family):
    for seed, r in family["stalls"].items():
        assert F.summary_count(r, "resets") == 0 and F.summary_count(r, "IMU stamps rejected") == 0, r["summary"]
        assert F.summary_count(r, "IMU gaps") == 0 and F.summary_count(r, "restarts") == 0, r["summary"]
        assert r["h"][r["t_s"] > 8.0].max() <= 0.1, seed


def test_one_imu_stamp_an_hour_off_is_rejected_and_counted(family):
    for seed, r in family["spike"].items():
        assert F.summary_count(r, "IMU stamps rejected") == 1 and F.summary_count(r, "restarts") == 0, r["summary"]
        assert r["h"][r["t_s"] > 8.0].max() <= 0.1, seed


def test_a_persistent_time_step_restarts_with_a_message_and_never_integrates_it(family):
    for seed, r in family["time_step"].items():
        assert F.summary_count(r, "restarts") == 1, r["summary"]
        assert "time base stepped" in r["summary"], r["summary"]
        assert r["unmatched"] == 0 and r["h"].max() < 1.0, (seed, r["h"].max())


def test_a_trolley_gap_within_its_platform_limit_is_unknown_motion(family):
    for seed, r in family["trolley_gap0.4"].items():
        assert F.summary_count(r, "IMU gaps") == 1 and F.summary_count(r, "restarts") == 0, r["summary"]
        back = (r["t_s"] >= 20.0) & ((r["t_s"] < 30.0) | (r["t_s"] >= 40.0))   # recovered three fixes after it
        assert r["h"][back].max() <= F.TOL_M, (seed, r["h"][back].max())


def test_a_trolley_restarted_while_moving_reconverges(family):
    """After a 10 s gap the trolley is moving on its circle with the heading lost: the restart keeps the IMU's
    biases and starts from the velocity between two fixes; the position converges again without a reset (from a zero
    velocity it diverged for good: the NHC left no heading hypothesis that fitted). Whether it drives forwards or
    backwards can stay open for a long while at 0.3 Hz (two hypotheses 180 deg apart): `reliable` waits for it."""
    for seed, r in family["trolley_gap10"].items():
        after = r["t_s"] >= 40.0
        late = r["t_s"] >= 65.0
        print(f"trolley_gap10 seed {seed}: worst error after the restart {r['h'][after].max():.3f} m, from 65 s "
              f"{r['h'][late].max():.3f} m, reliable {100 * r['reliable'][after].mean():.0f} % of it")
        assert F.summary_count(r, "resets") == 0, r["summary"]
        assert r["h"][late].max() <= F.TOL_M, seed


def test_the_heading_bank_states_the_spread_of_its_hypotheses(family):
    """While the bank is open its pose covariance is the mixture's (the members' offsets weighted by their
    likelihood): the start transient's NEES stays inside the upper 95 % bound (the best member's own covariance gave
    an ANEES of ~2 over the first seconds of the walk and up to 18 after a trolley restart)."""
    for name, t0, t1 in (("walk15", 0.0, 8.0), ("trolley_gap10", 44.0, 55.0)):
        runs = list(family[name].values())
        avg = np.array([F.nees(r, t0)[r["t_s"][r["t_s"] >= t0] < t1].mean() for r in runs])
        hi = F.chi2_quantile(0.975, 2 * len(runs)) / len(runs)
        print(f"{name}: ANEES (2 dof) over {t0:.0f}-{t1:.0f} s: {avg.mean():.2f}, upper bound {hi:.2f}")
        assert avg.mean() <= hi, avg


def test_a_moving_restart_with_fixes_far_apart_still_starts():
    """Fixes 12.5 s apart (beyond the 10 s a mean velocity is good for) after a restart while moving: the filter
    starts from a zero velocity with its wide sigma instead of waiting for two fixes close enough (for ever)."""
    case = F.Case(kind="trolley", duration_s=70.0, fix_rate_hz=0.08, imu_gaps=((20.0, 10.0),), platform="trolley")
    r = F.run(case, 1)
    assert F.summary_count(r, "restarts") == 1, r["summary"]
    after = r["t_s"] >= 55.0
    assert after.sum() > 1000, r["summary"]   # poses again
    assert F.misses(r) == 0


def test_a_still_rig_holds_its_position_through_an_outage(family):
    """A full ZUPT holds the position: through 20 s without fixes the error stays what it was when they stopped, and
    so does the stated covariance (integrating the velocity estimate's errors made it walk ~3 mm/sqrt(s), an ANEES of
    0.27 per dof where the position did not move)."""
    for seed, r in family["static20"].items():
        before, end = F.error_at(r, 15.0), F.error_at(r, 35.0)
        i0, i1 = (np.searchsorted(r["t_s"], t) - 1 for t in (15.0, 35.0))
        s0, s1 = (np.sqrt(np.trace(r["cov_h"][i])) for i in (i0, i1))
        print(f"static20 seed {seed}: error {1e3 * before:.2f} -> {1e3 * end:.2f} mm, stated {1e3 * s0:.2f} -> "
              f"{1e3 * s1:.2f} mm")
        assert abs(end - before) <= 0.5e-3 and end <= 0.01, (seed, before, end)
        assert s1 <= 1.1 * s0, (seed, s0, s1)
        assert F.summary_count(r, "resets") == 0, r["summary"]


def test_the_position_hold_lets_go_when_the_rig_starts_moving(family):
    """Walking off inside an outage after 10 s on a table: the hold lets go as the walk starts, so the position at
    the outage's end is the one the filter without the hold reaches, to millimetres (a hold that stayed would leave
    the position metres behind). The walk starts smoothly: a release at the next due ZUPT step instead of at the first
    moving sample would pass too; test_estimator's abrupt start tells them apart."""
    for seed, r in family["still_walk"].items():
        free = family["still_walk_no_hold"][seed]
        held_end, free_end = F.error_at(r, 14.0), F.error_at(free, 14.0)
        print(f"still_walk seed {seed}: error at the outage's end {held_end:.4f} m with the hold, {free_end:.4f} m "
              "without")
        assert abs(held_end - free_end) <= 0.005, (seed, held_end, free_end)
        assert held_end <= F.TOL_M, seed
