"""The estimator on adversarial scenarios beyond the independent family (tests/integration/estfamily_adv.py): stops,
a table, a trolley gliding on a smooth floor, creep starts, jogging, figure-8s, IMU scale factors, misalignment and
a gyro bias step, fix outliers, fix noise above the stated one, late fixes, 30 Hz fixes and the camera's lever arm.

Each case runs SEEDS seeds (RIGSYNC_ADV_BENCH_SEEDS, default 30) in replay on 2 workers; the columns are
bench_estimator_family's (the error at the outage's end, the worst after convergence, reliable poses beyond
0.25 m, the time reliable, NEES per dof and its share inside the 95 % bounds, resets, restarts, replay speed) and
`div`: runs whose error over their last 2 s stays above 1 m (diverged for good). Under the table, for each case with
misses, the worst one: seed, instant, error and the stated 2DRMS there, and the first miss's instant."""
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "integration"))
sys.path.insert(0, HERE)
import bench_estimator_family as B  # noqa: E402
import estfamily as F  # noqa: E402
import estfamily_adv as A  # noqa: E402

SEEDS = int(os.environ.get("RIGSYNC_ADV_BENCH_SEEDS", "30"))
WALK = {"kind": "walk", "duration_s": 30.0}
STOPGO = {"kind": "stopgo", "duration_s": 40.0}
GLIDE = {"kind": "glide", "duration_s": 60.0, "platform": "trolley"}
STILL = {"sway_mm": (0.05, 0.3), "sway_hz": (1.0, 3.0)}    # standing so still the GLRT calls it still
# name: (case, instant of the outage's end or None, convergence instant for the worst-after column)
CASES = {
    "stop-go walk, sway 1-5 mm 3-10 Hz": ({**STOPGO, "stops": ((10.0, 6.0), (22.0, 4.0), (30.0, 8.0))}, None, 8.0),
    "stop-go, 5 s outage while standing": ({**STOPGO, "stops": ((14.0, 10.0),), "outages": ((15.0, 20.0),)},
                                           20.0, 8.0),
    "stop-go, tremor <0.3 mm, 8 s outage": ({**STOPGO, **STILL, "stops": ((14.0, 10.0),),
                                             "outages": ((15.0, 23.0),)}, 23.0, 8.0),
    "stop-go, tremor, creep 3 cm/s, outage": ({**STOPGO, **STILL, "stops": ((14.0, 10.0),), "creep_m_s": 0.03,
                                               "outages": ((15.0, 23.0),)}, 23.0, 8.0),
    "stop-go, tremor, creep 1 cm/s, outage": ({**STOPGO, **STILL, "stops": ((14.0, 10.0),), "creep_m_s": 0.01,
                                               "outages": ((15.0, 23.0),)}, 23.0, 8.0),
    "stop-go, tremor, creep 3 cm/s, 1 Hz": ({**STOPGO, **STILL, "stops": ((14.0, 10.0),), "creep_m_s": 0.03,
                                             "fix_rate_hz": 1.0}, None, 15.0),
    "hand-held start (sway), ambiguous att.": ({**STOPGO, "fix_attitude": "ambiguous"}, None, 15.0),
    "hand-held start, ambiguous, 0.05-0.3 s late": ({**STOPGO, "fix_attitude": "ambiguous",
                                                     "latency_s": (0.05, 0.3)}, None, 15.0),
    "table 8 s mid-walk, outage on it + 3 s": ({**STOPGO, "kind": "table", "stops": ((14.0, 8.0),),
                                                "outages": ((15.0, 25.0),)}, 25.0, 8.0),
    "trolley glide, 1 Hz": ({**GLIDE, "fix_rate_hz": 1.0}, None, 20.0),
    "trolley glide, 0.3 Hz": ({**GLIDE, "fix_rate_hz": 0.3}, None, 30.0),
    "trolley glide, creep start 6 s, 15 Hz": ({**GLIDE, "duration_s": 30.0, "ramp_s": 6.0}, None, 8.0),
    "trolley glide, creep start, 5 s outage": ({**GLIDE, "duration_s": 30.0, "ramp_s": 6.0,
                                                "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "trolley glide, creep start 6 s, 0.3 Hz": ({**GLIDE, "ramp_s": 6.0, "fix_rate_hz": 0.3}, None, 30.0),
    "trolley glide, stop-go 5 s, 1 Hz": ({**GLIDE, "fix_rate_hz": 1.0, "ramp_s": 3.0,
                                          "stops": ((20.0, 5.0), (40.0, 5.0))}, None, 20.0),
    "trolley glide, stop-go 5 s, 0.3 Hz": ({**GLIDE, "fix_rate_hz": 0.3, "ramp_s": 3.0,
                                            "stops": ((20.0, 5.0), (40.0, 5.0))}, None, 30.0),
    "trolley glide, vibration x3, 0.3 Hz": ({**GLIDE, "fix_rate_hz": 0.3, "vib": (0.01, 0.03)}, None, 30.0),
    "jog 3 m/s, 90 deg/s turns, 2 s outage": ({**WALK, "kind": "jog", "outages": ((20.0, 22.0),)}, 22.0, 8.0),
    "figure-8, 5 s outage": ({**WALK, "kind": "fig8", "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "walk scale 5000 ppm, 3 mrad, 5 s outage": ({**WALK, "scale_ppm": 5000.0, "misalign_mrad": 3.0,
                                                 "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "jog scale 5000 ppm, 3 mrad, 2 s outage": ({**WALK, "kind": "jog", "scale_ppm": 5000.0, "misalign_mrad": 3.0,
                                                "outages": ((20.0, 22.0),)}, 22.0, 8.0),
    "walk gyro bias step 0.2 deg/s, outage": ({**WALK, "gyro_step": (15.0, 0.2), "outages": ((16.0, 21.0),)},
                                              21.0, 8.0),
    "walk gyro step 0.05 deg/s at 8 s, outage": ({**WALK, "gyro_step": (8.0, 0.05), "outages": ((20.0, 25.0),)},
                                                 25.0, 8.0),
    "walk gyro ramp 0.05 deg/s in 10 s, outage": ({**WALK, "gyro_step": (8.0, 0.05, 10.0),
                                                  "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "trolley 0.3 Hz, gyro step 0.05 deg/s": ({"kind": "trolley", "duration_s": 60.0, "fix_rate_hz": 0.3,
                                              "platform": "trolley", "gyro_step": (20.0, 0.05)}, None, 30.0),
    "walk 3 % outliers 0.3-2 m, 15 Hz": ({**WALK, "outliers": 0.03}, None, 8.0),
    "walk 5 % outliers, 1 Hz": ({**WALK, "outliers": 0.05, "fix_rate_hz": 1.0}, None, 15.0),
    "walk fix noise 1.5x stated, outage": ({**WALK, "noise_factor": 1.5, "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "walk fixes 0.2-0.4 s late, outage": ({**WALK, "latency_s": (0.2, 0.4), "outages": ((20.0, 25.0),)},
                                          25.0, 8.0),
    "walk 30 Hz fixes, 5 s outage": ({**WALK, "fix_rate_hz": 30.0, "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "walk lever 0.1 m, 0.5 deg attitude": ({**WALK, "lever_m": (0.10, 0.0, 0.05), "fix_attitude": "good",
                                            "outages": ((20.0, 25.0),)}, 25.0, 8.0),
    "walk lever 0.3 m, ambiguous att., 1 Hz": ({**WALK, "lever_m": (0.25, 0.05, 0.15),
                                                "fix_attitude": "ambiguous", "fix_rate_hz": 1.0}, None, 15.0),
    "walk lever 0.1 m, ambiguous att., 1 Hz": ({**WALK, "lever_m": (0.10, 0.0, 0.05),
                                                "fix_attitude": "ambiguous", "fix_rate_hz": 1.0}, None, 15.0),
    # the field at once: stops, ambiguous single-tag fixes through a lever arm, late, noisier than stated,
    # outliers, an IMU with scale and misalignment errors, an outage after a stop
    "field mix: stops, lever, outliers, late, ...": ({**STOPGO, "stops": ((10.0, 4.0), (20.0, 6.0)),
                                                       "outages": ((25.0, 29.0),), "lever_m": (0.10, 0.0, 0.05),
                                                       "fix_attitude": "ambiguous", "latency_s": (0.05, 0.3),
                                                       "noise_factor": 1.5, "outliers": 0.02, "scale_ppm": 2000.0,
                                                       "misalign_mrad": 1.0}, 29.0, 8.0),
}


def _run(job):
    name, seed = job
    t0 = time.perf_counter()
    r = A.run(A.AdvCase(**CASES[name][0]), seed)
    r["wall_s"] = time.perf_counter() - t0
    r["seed"] = seed
    return name, seed, r


def diverged(r, tail_s=2.0, limit_m=1.0):
    m = r["t_s"] >= r["t_s"][-1] - tail_s
    return bool(m.any() and r["h"][m].min() > limit_m)


def main():
    if not os.path.exists(F.ESTIMATOR):
        print(f"bench_estimator_adversarial: {F.ESTIMATOR} not built", file=sys.stderr)
        return 1
    by = B.run_all(_run, CASES, SEEDS, "adversarial family")
    print(f"{'case':42s} {B.HEADER} {'div':>3s}")
    total_miss, notes = 0, []
    for name, (_kw, t_end, t_conv) in CASES.items():
        runs = by[name]
        cols, miss = B.row(runs, t_end, t_conv)
        total_miss += miss
        print(f"{name:42s} {cols} {sum(diverged(r) for r in runs):3d}")
        worst = [(d, r["seed"]) for r in runs if (d := A.misses_detail(r)) is not None]
        if worst:
            (t_s, h, drms2, t_first, _), seed = max(worst, key=lambda w: w[0][1])
            seeds = ",".join(str(w[1]) for w in worst)
            notes.append(f"  {name}: worst seed {seed} at {t_s:.2f} s: error {h:.3f} m, stated 2DRMS {drms2:.3f} m "
                         f"(first miss {t_first:.2f} s); seeds with misses: {seeds}")
    print(f"reliable poses beyond 0.25 m over every case: {total_miss}")
    for line in notes:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
