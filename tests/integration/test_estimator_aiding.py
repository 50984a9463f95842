"""rigsync-estimator aiding sources on simulated logs: full ZUPT (GLRT) when still, INS heading, median window."""
import os
import subprocess

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ESTIMATOR = os.path.join(REPO, "build", "bin", "rigsync-estimator")


def run(tmp_path, name, config_text=None, **sim):
    from rigsync.sim import logsim
    if not os.path.exists(ESTIMATOR):
        pytest.fail(f"{ESTIMATOR} not built: run make")
    log, out, rig = (str(tmp_path / f"{name}.lcm"), str(tmp_path / f"{name}_out.lcm"), str(tmp_path / "rig.yaml"))
    logsim.write_rig(rig)
    meta = logsim.simulate(log, **sim)
    cmd = [ESTIMATOR, "--rig", rig, "--replay", log, "--out", out]
    if config_text:
        cfg = tmp_path / f"{name}.yaml"
        cfg.write_text(config_text)
        cmd += ["--config", str(cfg)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    c = logsim.compare(logsim.read_poses(out, "POSE"), logsim.read_poses(log, "TRUTH"))
    return meta, c, logsim.read_innovations(out), r.stderr


def test_full_zupt_holds_a_still_rig_through_a_long_fix_outage(tmp_path):
    meta, c, innov, _ = run(tmp_path, "static", scenario="static", duration_s=40.0, seed=4, outages=[(5.0, 40.0)])
    h = np.hypot(c["err"][:, 0], c["err"][:, 1])
    zf = [r for r in innov if r.source == "zupt_full"]
    assert len(zf) > 300 and all(r.accepted for r in zf)
    late = c["t_s"] > 10.0
    assert (c["aiding"][late] == 2).all()          # AIDING_ZUPT once the last fix is old
    print(f"static, 35 s without fixes: final horizontal error {h[-1] * 1000:.1f} mm")
    assert h.max() < 0.03
    assert c["reliable"][late].all()


def test_ins_heading_aiding_uses_the_ixblue_conventions(tmp_path):
    meta, c, innov, _ = run(tmp_path, "ins", "ins: {heading: true}\n", scenario="walk", duration_s=20.0, seed=6,
                            ins_rate_hz=25.0, outages=[(10.0, 15.0)])
    ins = [r for r in innov if r.source == "ins_heading"]
    assert len(ins) > 300
    acc = [r for r in ins if r.accepted]
    assert len(acc) >= 0.99 * len(ins)
    res_deg = np.degrees([r.innovation[0] for r in acc])
    print(f"INS heading innovations: RMS {np.sqrt(np.mean(res_deg ** 2)):.3f} deg")
    assert np.sqrt(np.mean(res_deg ** 2)) < 0.3     # a wrong sign or a 90 deg offset would be obvious


def test_median_window_option_rejects_outliers_before_the_gate(tmp_path):
    meta, c, innov, _ = run(tmp_path, "median", "camera: {median_window: 7, median_max_dev_m: 0.5}\n",
                            scenario="walk", duration_s=15.0, seed=8, outlier_fraction=0.1)
    outliers = {t for t, o in zip(meta["fix_t_ns"], meta["fix_outlier"]) if o}
    cam = [r for r in innov if r.source == "camera"]
    by_median = [r for r in cam if r.reason == "median"]
    assert len(outliers) > 5
    assert {r.header.t_ns for r in by_median} <= outliers | set()   # only outliers are thrown out by the median
    assert len(by_median) >= 0.8 * len(outliers)
    assert not any(r.accepted for r in cam if r.header.t_ns in outliers)
