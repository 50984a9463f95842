"""rigsync outage-study on simulated logs: the fixes of each window are the ones removed, the error at a gap's end is
the one computed directly from a replay of the same filtered log against TRUTH, error grows with the outage,
the full-aiding reference is used without TRUTH, one worker or two give the same table, and a log without the
channels it needs is refused by name."""
import os
import subprocess

import numpy as np
import pandas as pd
import pytest
import rigsync
from rigsync import logwrite, outage, paths
from rigsync.sim import logsim

pytest.importorskip("distributed", reason="dask.distributed not installed (tools/requirements.txt)")

STUDY = {"gaps": (1.0, 8.0), "starts": 3, "rates": (0.3,), "warmup_s": 8.0, "tail_s": 3.0}


@pytest.fixture(scope="module")
def studied(tmp_path_factory):
    try:
        paths.service("rigsync-estimator")
    except FileNotFoundError as e:
        pytest.skip(str(e))
    d = tmp_path_factory.mktemp("outage")
    truth_log, plain_log, rig = str(d / "walk.lcm"), str(d / "plain.lcm"), str(d / "rig.yaml")
    other = str(d / "other.lcm")           # a second log with TRUTH: each log's cases scored on its own truth
    logsim.simulate(other, "walk", duration_s=22.0, seed=7)
    meta = logsim.simulate(truth_log, "walk", duration_s=22.0, seed=5)
    logsim.simulate(plain_log, "walk", duration_s=22.0, seed=6, truth=False)
    logsim.write_rig(rig)
    s2 = outage.study([other, truth_log, plain_log], rig, str(d / "two"), workers=2, progress=False, **STUDY)
    return d, truth_log, plain_log, rig, meta, s2


def test_windows_remove_their_fixes_and_error_grows_with_the_outage(studied):
    d, truth_log, plain_log, _rig, meta, s2 = studied
    df = s2["table"]
    fix_t = np.array(meta["fix_t_ns"])
    g = df[(df["kind"] == "gap") & (df["log"] == truth_log)]
    assert len(g) == 6 and set(g["reference"]) == {"TRUTH"}
    for _, r in g.iterrows():
        assert r["fixes_removed"] == np.count_nonzero((fix_t >= r["a_ns"]) & (fix_t < r["b_ns"])) > 0
        assert r["fixes_removed"] + r["fixes_kept"] == len(fix_t)
    med = g.groupby("gap_s")["err_end_m"].median()
    assert med[8.0] > 3 * med[1.0], med
    assert (df[df["kind"] == "gap"].groupby("gap_s")["err_end_m"].max() < 2.0).all()     # no log scored on another's
    rate = df[(df["kind"] == "rate") & (df["log"] == truth_log)].iloc[0]
    assert abs(rate["fixes_kept"] - 0.3 * len(fix_t)) <= 1
    assert set(df[df["log"] == plain_log]["reference"]) == {"full-aiding"}
    for f in ("cases.csv", "cases.parquet", "curve.csv", "growth.png", "summary.json"):
        assert os.path.getsize(os.path.join(str(d / "two"), f)) > 0
    curve = pd.read_csv(os.path.join(str(d / "two"), "curve.csv"))
    c8 = curve[(curve["kind"] == "gap") & (curve["gap_s"] == 8.0)].iloc[0]
    assert c8["err_end_p2_5_m"] <= c8["err_end_median_m"] <= c8["err_end_p97_5_m"]


def test_error_at_gap_end_is_the_one_computed_directly_from_truth(studied, tmp_path):
    _d, truth_log, _plain_log, rig, _meta, s2 = studied
    r = s2["table"][(s2["table"]["kind"] == "gap") & (s2["table"]["log"] == truth_log)].iloc[-1]
    # the same window removed by hand, replayed, and compared with TRUTH at the gap's end
    import lcm
    evs = [(e.timestamp * 1000, e.channel, e.data) for e in lcm.EventLog(truth_log, "r")
           if not (e.channel == "FIX" and r["a_ns"] <= rigsync.camera_fix_t.decode(e.data).header.t_ns < r["b_ns"])]
    src, out = str(tmp_path / "cut.lcm"), str(tmp_path / "out.lcm")
    logwrite.write_events(src, evs, epoch_us=0, sort=False)
    subprocess.run([paths.service("rigsync-estimator"), "--rig", rig, "--replay", src, "--out", out, "--quiet"],
                   check=True, timeout=120)
    est, tru = logsim.read_poses(out, "POSE"), logsim.read_poses(truth_log, "TRUTH")
    c = logsim.compare(est, tru)
    t_end = (r["b_ns"] - logsim.T0_NS) / 1e9
    e_end = np.hypot(np.interp(t_end, c["t_s"], c["err"][:, 0]), np.interp(t_end, c["t_s"], c["err"][:, 1]))
    assert abs(e_end - r["err_end_m"]) < 0.002 + 0.02 * e_end, (e_end, r["err_end_m"])


def test_one_worker_gives_the_same_table(studied):
    d, _, _, rig, _, s2 = studied
    s1 = outage.study(s2["logs"], rig, str(d / "one"), workers=1, progress=False, plots=False, **STUDY)
    a, b = s1["table"].drop(columns=["growth"]), s2["table"].drop(columns=["growth"])
    pd.testing.assert_frame_equal(a, b)
    assert s1["workers"] == 1 and s2["workers"] == 2
    print(f"outage study: {len(a)} replays, 1 worker {s1['wall_s']:.2f} s, 2 workers {s2['wall_s']:.2f} s")


def test_log_without_fixes_is_refused(studied, tmp_path, capsys):
    from rigsync import cli
    d, *_ = studied
    log = str(tmp_path / "nofix.lcm")
    m = rigsync.pose_t()
    logwrite.write_events(log, [(1000, "TRUTH", m.encode())])
    assert cli.main(["outage-study", log, "--rig", str(d / "rig.yaml"), "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "needs IMU (imu_t) and FIX (camera_fix_t)" in err and "Traceback" not in err
