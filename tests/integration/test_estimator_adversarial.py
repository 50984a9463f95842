"""rigsync-estimator where the full ZUPT's stationary detector is fooled (estfamily_adv.py): a trolley that starts
so smoothly, and then glides so evenly, that its IMU looks still. A constant velocity is invisible to the detector;
only the fixes can tell, and they must: the fixes of a still spell that disagree with it veto the spell (the
velocity and position covariance grow, no full ZUPT for zupt_full.veto_s). tests/bench/bench_estimator_adversarial.py
runs the whole adversarial table."""
import os
import tempfile

import estfamily as F
import estfamily_adv as A
import numpy as np
import pytest

SEEDS = int(os.environ.get("RIGSYNC_ADV_SEEDS", "4"))
GLIDE = {"kind": "glide", "platform": "trolley"}
# the veto on its own: the specific-force drift check (which now ends these still spells first) turned off
VETO_ONLY = os.path.join(tempfile.gettempdir(), f"rs_estadv_veto_only_{os.getpid()}.yaml")
with open(VETO_ONLY, "w") as _f:
    _f.write("zupt_full:\n  drift_accel_m_s2: 1000.0\n")
CASES = {
    # a 6 s creep start to a glide, position fixes at 15 Hz: the ZUPTs held the velocity at zero while it crept
    # (before the veto: NEES/dof ~600, 5 resets a run)
    "creep15": {**GLIDE, "duration_s": 30.0, "ramp_s": 6.0, "config": VETO_ONLY},
    # the same with a 5 s outage while gliding (before: NEES/dof ~2000, errors of metres)
    "creep_outage": {**GLIDE, "duration_s": 30.0, "ramp_s": 6.0, "outages": ((20.0, 25.0),), "config": VETO_ONLY},
    # the creep start with fixes 3.3 s apart: the ZUPTs through the smooth start taught the filter a false
    # accelerometer bias before any fix could object, and 8 of the first 12 seeds diverged for good (40-77 m)
    "creep03": {**GLIDE, "duration_s": 60.0, "ramp_s": 6.0, "fix_rate_hz": 0.3},
}


@pytest.fixture(scope="module")
def adv():
    return F.run_cases(CASES, [(n, s) for n in CASES for s in range(SEEDS)], A.run, A.AdvCase)


@pytest.mark.parametrize("name", ["creep15", "creep_outage"])
def test_fixes_veto_a_still_spell_the_trolley_was_creeping_through(adv, name):
    runs = list(adv[name].values())
    ne = np.array([F.nees(r, 8.0).mean() / 2 for r in runs])
    hi = F.chi2_quantile(0.975, 2 * len(runs)) / len(runs) / 2
    worst = max(float(r["h"][r["t_s"] >= 8.0].max()) for r in runs)
    vetoes, resets = [F.summary_count(r, "ZUPT vetoes") for r in runs], [F.summary_count(r, "resets") for r in runs]
    print(f"{name}: NEES/dof per seed {np.round(ne, 2)} (upper bound of their mean {hi:.2f}), worst error after 8 s "
          f"{worst:.3f} m, vetoes {vetoes}, resets {resets}")
    assert sum(vetoes) >= 2   # the detector was fooled, and the fixes said so (not on every seed)
    assert sum(F.misses(r) for r in runs) == 0
    assert ne.mean() <= hi, ne   # it was 300-2000x off
    assert worst <= (0.35 if name == "creep_outage" else 0.1), worst


# The start held in a swaying hand (1-5 mm at 3-10 Hz: the levelling window is not still) with ambiguous single-tag
# attitudes (8 deg 1-sigma on roll and pitch, 35 on yaw, stated): the start once took the fix's tilt at the still
# window's 2 deg and the heading bank then settled on a wrong heading (15 s runs, 20 seeds: 6 ended metres off, up
# to 41 m, NEES/dof 64 and 26). It levels from the window's specific force (rotated to the start's body, its sigma
# from the swing left in the window and the accelerometer bias), weighs the fix's tilt by its stated covariance,
# and the bank prunes no heading before the fixes show the rig moved.
START_SEEDS = int(os.environ.get("RIGSYNC_ADV_START_SEEDS", "20"))
START_CASES = {
    "sway_ambiguous": {"kind": "stopgo", "duration_s": 15.0, "fix_attitude": "ambiguous"},
    "sway_ambiguous_late": {"kind": "stopgo", "duration_s": 15.0, "fix_attitude": "ambiguous",
                            "latency_s": (0.05, 0.3)},
}


@pytest.fixture(scope="module")
def adv_start():
    return F.run_cases(START_CASES, [(n, s) for n in START_CASES for s in range(START_SEEDS)], A.run, A.AdvCase)


@pytest.mark.parametrize("name", sorted(START_CASES))
def test_a_swaying_hand_held_start_with_ambiguous_attitude_levels_honestly(adv_start, name):
    runs = adv_start[name]
    worst = {s: float(r["h"][r["t_s"] >= 8.0].max()) for s, r in runs.items()}
    ne = np.array([F.nees(r, 8.0).mean() / 2 for r in runs.values()])
    hi = F.chi2_quantile(0.975, 2 * len(runs)) / len(runs) / 2
    rel = np.mean(np.concatenate([r["reliable"][r["t_s"] >= 8.0] for r in runs.values()]))
    off = sorted(s for s, w in worst.items() if w > 0.25)
    print(f"{name}: worst error after 8 s {max(worst.values()):.3f} m, seeds beyond 0.25 m {off}, NEES/dof "
          f"{ne.mean():.2f} (bound {hi:.2f}), reliable {100 * rel:.0f} % after 8 s")
    assert sum(F.misses(r) for r in runs.values()) == 0
    assert not off, off                      # none diverges (before: 4-6 of 20 metres off, up to 41 m)
    assert max(worst.values()) <= 0.1, worst
    assert ne.mean() <= hi, ne               # it was 26-64
    assert rel >= 0.5, rel                   # honest by being right, not by never being reliable


def test_a_smooth_start_is_motion_to_the_detector(adv):
    """While the detector says still, its window's mean specific force is compared with the one where the still run
    began: a smooth acceleration tilts it without any rotation, and ends the still spell before the ZUPTs pin the
    velocity and turn the acceleration into a bias. Fixes every 3.3 s: none diverges, the NEES stays honest."""
    runs = list(adv["creep03"].values())
    worst = [float(r["h"][r["t_s"] >= 20.0].max()) for r in runs]
    ne = np.array([F.nees(r, 8.0).mean() / 2 for r in runs])
    hi = F.chi2_quantile(0.975, 2 * len(runs)) / len(runs) / 2
    print(f"creep03: worst error after 20 s per seed {np.round(worst, 3)}, NEES/dof {np.round(ne, 2)}")
    assert max(worst) <= 0.5, worst
    assert ne.mean() <= hi, ne
    assert sum(F.misses(r) for r in runs) == 0


def test_after_a_reset_the_zupt_waits_for_the_fixes_to_know_the_velocity():
    """A trolley gliding on a smooth floor with fixes every 3.3 s (seed 27 of the bench's case): fixes gated in a
    row reset the position and leave the velocity unknown, and the detector calls the glide still. A ZUPT then pinned
    the velocity at zero for good (NEES/dof 182, 2DRMS 0.05 m at 4.6 m off); it now waits until the fixes know the
    velocity (1-sigma below zupt_full.max_vel_sigma_m_s)."""
    r = A.run(A.AdvCase(**GLIDE, duration_s=60.0, fix_rate_hz=0.3), 27)
    ne = F.nees(r, 8.0).mean() / 2
    print(f"glide 0.3 Hz seed 27: NEES/dof {ne:.2f}, resets {F.summary_count(r, 'resets')}, worst {r['h'].max():.3f} m")
    assert F.summary_count(r, "resets") >= 1   # the case still resets: what follows is under test
    assert ne <= 30.0, ne
    assert F.misses(r) == 0
