"""The tools on the shared rig simulator's log (rigsync.sim.logsim): export, TUM against evo, calibrate-free."""
import os

import numpy as np
import pandas as pd
import pytest

from rigsync import export, logread


@pytest.fixture(scope="module")
def simlog(tmp_path_factory):
    logsim = pytest.importorskip("rigsync.sim.logsim", reason="rigsync.sim.logsim not present")
    d = tmp_path_factory.mktemp("logsim")
    log = str(d / "walk.lcm")
    logsim.simulate(log, scenario="walk", duration_s=20.0, seed=3, ins_rate_hz=10.0)
    return log, d


def test_export_of_simulator_log_keeps_every_message_and_the_truth(simlog):
    log, d = simlog
    tables, rep, dec = logread.read_log(log)
    assert rep.skipped == [] and rep.truncated is None and not dec.undecodable
    out = str(d / "out")
    man = export.export(log, out, ["parquet", "tum", "euroc"])
    for ch, t in tables.items():
        assert man["channels"][ch]["messages"] == len(t["t_ns"]), ch
        p = pd.read_parquet(os.path.join(out, "parquet", ch + ".parquet"))
        assert np.array_equal(p["t_ns_online"].to_numpy(), t["t_ns"])
    # the simulator stamps IMU t_ns at the true instants: the re-fit must not move them by more than 1 us
    imu = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    moved = np.abs(imu["t_ns"].to_numpy() - imu["t_ns_online"].to_numpy())
    assert np.percentile(moved, 99) < 1000, np.percentile(moved, 99)
    assert os.path.exists(os.path.join(out, "tum", "TRUTH.txt"))
    assert man["euroc"]["imu"] == "IMU"
    gt = pd.read_csv(os.path.join(out, "euroc", "mav0", "state_groundtruth_estimate0", "data.csv"))
    assert len(gt) > 0
