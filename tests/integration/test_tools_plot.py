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
