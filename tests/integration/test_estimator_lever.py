"""rigsync-estimator with the camera's lever arm and ambiguous single-tag fixes (estfamily_adv.py).

The fix is the IMU origin: the front-end moved the camera centre there with the fix's own attitude, and its
covariance holds the lever times that attitude's uncertainty (camera_fix_t, estimator/ekf/aid_camera.cpp). With an
ambiguous single-tag attitude (8, 8, 35 deg) through a 0.3 m lever that term is 0.16 m across the lever, and the
move's second-order error is 5 cm along it, where the stated covariance says 1.5 cm. The filter used to rebuild the
camera centre (cancelling the lever term) and weigh it with the body origin's covariance: at 1 Hz, seeds 14, 15, 18
and 28 of the adversarial bench's "walk lever 0.3 m, ambiguous att., 1 Hz" had 452 poses flagged reliable beyond
0.25 m (up to 0.41 m at a stated 2DRMS of 0.17 m). Taking p_body_m as it stands, the second-order error unmodelled,
gives thousands on that case."""

import estfamily as F
import estfamily_adv as A
import numpy as np
import pytest

LEVER = {"kind": "walk", "duration_s": 30.0, "lever_m": (0.25, 0.05, 0.15), "fix_attitude": "ambiguous",
         "fix_rate_hz": 1.0}
SEEDS = (14, 15, 18, 28, 3, 20)   # the four with misses before, and two whose heading bank settles late


@pytest.fixture(scope="module")
def runs():
    return F.run_cases({"lever": LEVER}, [("lever", s) for s in SEEDS], A.run, A.AdvCase)["lever"]


def test_ambiguous_fixes_through_a_lever_are_never_reliable_beyond_the_tolerance(runs):
    for seed, r in sorted(runs.items()):
        d = A.misses_detail(r)
        assert d is None, (f"seed {seed}: {d[4]} reliable poses beyond {F.TOL_M} m, the worst {d[1]:.3f} m at "
                           f"{d[0]:.2f} s with a stated 2DRMS of {d[2]:.3f} m")


def test_the_stated_covariance_covers_the_error(runs):
    # NEES per dof after the start (8 s): none above 2, their mean under its 97.5 % bound (before: 1.0-3.3 per
    # seed, 3.3 on seed 18; now 0.4-1.3)
    ne = np.array([F.nees(r, 8.0).mean() / 2 for r in runs.values()])
    hi = F.chi2_quantile(0.975, 2 * len(runs)) / len(runs) / 2
    print(f"NEES/dof per seed {np.round(ne, 2)}, their mean {ne.mean():.2f} (upper bound {hi:.2f})")
    assert ne.max() <= 2.0, ne
    assert ne.mean() <= hi, ne
    # and the filter does converge: every run within 0.45 m after 15 s
    worst = max(float(r["h"][r["t_s"] >= 15.0].max()) for r in runs.values())
    assert worst <= 0.45, worst
