"""rigsync tune on a simulated log with TRUTH: the optimiser does not end worse than its start on what it tuned on,
the held-apart windows are the second half's and their 'before' score is the one a direct replay with the starting
tuning gives, the tuning file is one the estimator accepts, and a log without a reference is refused."""
import json
import os
import subprocess

import numpy as np
import pytest
import rigsync
import yaml
from rigsync import logwrite, outage, paths, tune
from rigsync.sim import logsim

pytest.importorskip("scipy", reason="scipy not installed")
pytest.importorskip("distributed", reason="dask.distributed not installed (tools/requirements.txt)")


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    try:
        paths.service("rigsync-estimator")
    except FileNotFoundError as e:
        pytest.skip(str(e))
    d = tmp_path_factory.mktemp("tune")
    log, rig = str(d / "walk.lcm"), str(d / "rig.yaml")
    logsim.simulate(log, "walk", duration_s=22.0, seed=8)
    logsim.write_rig(rig)
    rep = tune.tune([log], rig, str(d / "out"), gaps=(6.0,), starts=4, warmup_s=8.0, tail_s=2.0, max_evals=6,
                    workers=2, progress=False)
    return d, log, rig, rep


def test_tune_writes_a_tuning_the_estimator_accepts_and_scores_held_apart(tuned):
    d, _, rig, rep = tuned
    assert rep["evaluations"] == 6
    assert rep["tuned_on"]["J_after"] <= rep["tuned_on"]["J_before"]
    assert rep["held_apart"]["before"]["cases"] == 2 and rep["tuned_on"]["cases"] == 2
    cfg = str(d / "out" / "tuning.yaml")
    with open(cfg) as f:
        y = yaml.safe_load(f)
    for k, v in rep["parameters"].items():
        s, n = k.split(".")
        assert y[s][n] == pytest.approx(v["after"])
    r = subprocess.run([paths.service("rigsync-estimator"), "--rig", rig, "--config", cfg, "--check-config"],
                       check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(d / "out" / "report.json") as f:
        assert json.load(f)["held_apart"] == rep["held_apart"]
    assert "| before |" in (d / "out" / "report.md").read_text()
    print(f"tune held apart: J {rep['held_apart']['before']['J']:.3f} -> {rep['held_apart']['after']['J']:.3f}")


def test_held_apart_before_is_a_direct_replay_of_the_second_half(tuned):
    d, log, rig, rep = tuned
    cases = [c for c in outage.plan(log, [6.0], 4, [], 8.0, 2.0, "FIX") if c["kind"] == "gap"]
    held = [c for c in cases if c["a_ns"] >= np.median([x["a_ns"] for x in cases])]
    ref = outage.read_pose(log, "TRUTH")
    rows = []
    for c in held:
        src, out = str(d / f"h{c['a_ns']}.lcm"), str(d / f"o{c['a_ns']}.lcm")
        outage.write_filtered(log, src, "FIX", [(c["a_ns"], c["b_ns"])])
        rows.append(outage.window_metrics(outage.replay(paths.service("rigsync-estimator"), rig, None, src, out),
                                          ref, c["a_ns"], c["b_ns"], 0.25, c["t_end_ns"]))
    assert tune.objective(rows, 0.25) == pytest.approx(rep["held_apart"]["before"]["J"], rel=1e-9)


def test_log_without_reference_is_refused(tuned, tmp_path, capsys):
    from rigsync import cli
    d, *_ = tuned
    log = str(tmp_path / "plain.lcm")
    logsim.simulate(log, "walk", duration_s=12.0, seed=9, truth=False)
    assert cli.main(["tune", log, "--rig", str(d / "rig.yaml"), "-o", str(tmp_path / "o"), "--warmup", "5"]) == 1
    err = capsys.readouterr().err
    assert "tuning needs a reference" in err and "Traceback" not in err
    m = rigsync.pose_t()
    logwrite.write_events(str(tmp_path / "x.lcm"), [(1000, "TRUTH", m.encode())])
    assert cli.main(["tune", str(tmp_path / "x.lcm"), "--rig", str(d / "rig.yaml"), "-o", str(tmp_path / "o")]) == 1
    assert "needs IMU (imu_t) and FIX (camera_fix_t)" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "o" / "tuning.yaml")
