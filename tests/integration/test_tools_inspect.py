"""rigsync inspect: counts, rates, gaps, sequence drops, health and residuals of a log with known defects."""
import os
import subprocess
import sys

import lcm

from rigsync.commands import inspect as insp
from rigsync.logwrite import write_events

import conftest_tools as ct


def test_inspect_finds_drops_gaps_and_corruption(tmp_path):
    src = str(tmp_path / "rig.lcm")
    truth = ct.make_rig_log(src, duration_s=40.0, seed=11, image_hz=1.0)
    # drop 7 IMU messages in a row (a sequence gap of 7) and 1 s of INS (a gap), then add garbage
    bad = str(tmp_path / "bad.lcm")
    kept = []
    imu_k = ins_k = 0
    for ev in lcm.EventLog(src, "r"):
        if ev.channel == "IMU":
            imu_k += 1
            if 3000 <= imu_k < 3007:
                continue
        if ev.channel == "INS":
            ins_k += 1
            if 200 <= ins_k < 210:
                continue
        kept.append((ev.timestamp * 1000, ev.channel, ev.data))
    write_events(bad, kept, epoch_us=0, sort=False)
    with open(bad, "ab") as f:
        f.write(b"\x00garbage" * 10)
    res = insp.analyse(bad)
    ch = res["channels"]
    assert ch["IMU"]["count"] == truth["counts"]["IMU"] - 7
    assert ch["IMU"]["seq_drops"] == 7 and ch["IMU"]["gaps"] == 1
    assert abs(ch["IMU"]["rate_hz"] - 200.0) < 0.5
    assert ch["INS"]["seq_drops"] == 10 and ch["INS"]["gaps"] == 1
    assert 1.0 < ch["INS"]["largest_gap_s"] < 1.2
    assert ch["IMU"]["sync_fraction"]["FREE"] > 0 and ch["IMU"]["sync_transitions"] == 1
    assert ch["IMU"]["online_minus_refit_ns"]["rms"] > 0
    assert res["health"]["rigsync-dmu11"]["channel"] == "IMU"
    assert len(res["reader"]["skipped"]) == 1
    # the command line writes the one-page report
    out = str(tmp_path / "report")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "inspect", bad, "-o", out, "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "CORRUPT bytes" in r.stdout and "IMU" in r.stdout
    with open(out + ".png", "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.path.getsize(out + ".txt") > 200


def test_inspect_compares_what_each_service_published_with_what_the_log_recorded(tmp_path):
    """The recorder lost 181 IMU messages of a stall and 69 of 70 camera frames (stock socket buffers): inspect
    says so loudly from the services' HEALTH, also for a channel with no row at all in the log."""
    import rigsync
    src = str(tmp_path / "rig.lcm")
    ct.make_rig_log(src, duration_s=30.0, seed=3, image_hz=0.0)
    events, imu_k, h_k = [], 0, 0
    for ev in lcm.EventLog(src, "r"):
        t_ns = ev.timestamp * 1000
        if ev.channel == "IMU":
            imu_k += 1
            if 2000 <= imu_k < 2181:
                continue
        events.append((t_ns, ev.channel, ev.data))
        if ev.channel == "HEALTH":
            # a camera service beside it that published 70 frames in the log's span; the recorder kept none
            hm = rigsync.health_t.decode(ev.data)
            hm.service, hm.channel, hm.device = "rigsync-camera", "CAMERA", "fake"
            hm.samples = 10 + 3 * h_k
            h_k += 1
            events.append((t_ns + 1000, "HEALTH", hm.encode()))
    bad = str(tmp_path / "lossy.lcm")
    write_events(bad, events, epoch_us=0, sort=False)
    res = insp.analyse(bad)
    lost = {x["channel"]: x for x in res["losses"] if x["what"] == "recorder"}
    assert lost["IMU"]["lost"] == 181 and lost["IMU"]["service"] == "rigsync-dmu11"
    assert lost["CAMERA"]["recorded"] == 0 and lost["CAMERA"]["published"] == 3 * (h_k - 1)
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "inspect", bad, "--no-plot", "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "WARNING: IMU: rigsync-dmu11 published" in r.stderr and "181 LOST" in r.stderr
    assert "WARNING: CAMERA: rigsync-camera published" in r.stdout
    # the untouched log: nothing to warn about
    assert insp.analyse(src)["losses"] == []


def test_inspect_counts_gaps_from_seq_drops_per_health_source_and_innovation_rate(tmp_path):
    """Bunched IMU arrivals are no gaps (one missing sample is one); three services on HEALTH, each with its own
    seq, drop nothing; INNOVATION, whose t_host_ns is 0, has its rate from the recorder's times."""
    import numpy as np

    import rigsync
    log = str(tmp_path / "bunched.lcm")
    n = 2000
    seq = np.delete(np.arange(n + 1), 1000)                        # one sample missing
    t = 1_000_000_000 + seq * 5_000_000
    arrive = t + np.where(seq % 4 == 0, 15_000_000, 0)             # every 4th late: arrivals come in bunches
    arrive = np.maximum.accumulate(arrive)
    cols = ct.imu_columns(arrive, np.zeros((n, 3)), np.zeros((n, 3)), t_ns=t)
    cols[("header", "seq")] = seq
    ct.write_fast_log(log, "IMU", rigsync.imu_t, cols, arrive)
    events = []
    for k in range(10):
        for j, svc in enumerate(("rigsync-dmu11", "rigsync-pps", "rigsync-camera")):
            h = rigsync.health_t()
            h.header = ct._header(0, 1_000_000_000 + k * 1_000_000_000 + j, 0, k, 0)
            h.service, h.channel, h.status = svc, "X", "ok"
            events.append((int(h.header.t_host_ns), "HEALTH", h.encode()))
    for k in range(100):
        m = rigsync.innovation_t()
        m.header = ct._header(1_000_000_000 + k * 100_000_000, 0, 0, k, 1)
        events.append((1_000_000_000 + k * 100_000_000 + 1000, "INNOVATION", m.encode()))
    write_events(log, events, append=True)
    ch = insp.analyse(log)["channels"]
    assert ch["IMU"]["gaps"] == 1 and ch["IMU"]["seq_drops"] == 1, ch["IMU"]
    assert ch["IMU"]["arrival_gaps"] > 100                       # what the arrival intervals alone would say
    assert ch["HEALTH"]["seq_drops"] == 0 and ch["HEALTH"]["gaps"] == 0
    assert ch["HEALTH"]["seq_drops_by_source"] == {"rigsync-camera": 0, "rigsync-dmu11": 0, "rigsync-pps": 0}
    assert abs(ch["INNOVATION"]["rate_hz"] - 10.0) < 0.1 and "log_t_us" in ch["INNOVATION"]["arrival_from"]
