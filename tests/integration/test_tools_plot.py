"""rigsync plot: the trajectory page is drawn and the error it states matches the simulated estimate noise."""
import os
import subprocess
import sys

import conftest_tools as ct

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_plot_draws_trajectory_with_tag_map_and_reports_error(tmp_path):
    log = str(tmp_path / "rig.lcm")
    ct.make_rig_log(log, duration_s=15.0, seed=9, pose_noise_m=0.1, imu=False)
    out = str(tmp_path / "plot.png")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "plot", log, "-o", out,
                        "--rig", os.path.join(REPO, "estimator", "rig.example.yaml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    line = r.stdout.splitlines()[0]
    rms_x = float(line.split("rms x ")[1].split()[0])
    assert 0.08 < rms_x < 0.12, line
    with open(out, "rb") as f:
        assert f.read(4) == b"\x89PNG"


def _plot(log, *extra):
    """rigsync plot in this process (the command line's main, stdout captured): no interpreter start per run."""
    import contextlib
    import io
    import types

    from rigsync import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["plot", log, "-o", log + ".png", *extra])
    return types.SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def test_plot_leaves_out_the_filter_before_start_and_scales_panels_by_the_error(tmp_path):
    import numpy as np

    from rigsync import logread
    from rigsync.commands import plot
    log = str(tmp_path / "pre.lcm")
    ct.make_rig_log(log, duration_s=12.0, seed=4, pose_noise_m=0.05, imu=False, pose_prestart_s=2.0)
    tables, _, _ = logread.read_log(log)
    c = plot.compare(tables, "POSE", "TRUTH")
    assert c["before_start"] == 200 and len(c["t_s"]) == 1000
    lim = plot.error_limit(c["dp"][:, 0])
    assert 0.1 < lim < 0.5, lim                    # the error's scale, not the 2e9 m pre-start sigma
    r = _plot(log)
    assert r.returncode == 0 and "200 POSE samples before the filter started" in r.stdout, r.stdout
    rms_x = float(r.stdout.split("rms x ")[1].split()[0])
    assert 0.035 < rms_x < 0.065 and np.isfinite(rms_x)


def test_plot_never_takes_another_trajectory_as_reference_silently(tmp_path):
    log = str(tmp_path / "notruth.lcm")
    ct.make_rig_log(log, duration_s=8.0, seed=2, imu=False, truth_channel=False)
    r = _plot(log)
    assert r.returncode == 0 and "no TRUTH channel: no error panels" in r.stdout and "rms" not in r.stdout
    r = _plot(log, "--reference", "INS")
    assert r.returncode == 0 and "named with --reference" in r.stdout and "POSE vs INS" in r.stdout, r.stdout
    log = str(tmp_path / "truth_t.lcm")                 # the simulated rig's TRUTH is a truth_t
    ct.make_rig_log(log, duration_s=8.0, seed=2, imu=False, truth_channel="truth_t", pose_noise_m=0.05)
    r = _plot(log)
    assert r.returncode == 0 and "POSE vs TRUTH" in r.stdout, r.stdout + r.stderr
