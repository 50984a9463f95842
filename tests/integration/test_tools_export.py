"""Export round trips: simulated log -> parquet/csv/tum/euroc -> pandas/pyarrow/evo, and the offline time re-fit."""
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

from rigsync import export, logread

import conftest_tools as ct

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    log = str(d / "rig.lcm")
    truth = ct.make_rig_log(log, duration_s=90.0, seed=7, image_hz=1.0)
    out = str(d / "out")
    man = export.export(log, out, ["parquet", "csv", "tum", "euroc"],
                        options={"rig": os.path.join(REPO, "estimator", "rig.example.yaml")})
    return log, out, truth, man


def test_export_parquet_has_every_message_with_units_in_column_names(exported):
    log, out, truth, man = exported
    tables, _, _ = logread.read_log(log)
    for ch, n in truth["counts"].items():
        t = pq.read_table(os.path.join(out, "parquet", ch + ".parquet"))
        assert t.num_rows == n, ch
        assert t.column_names[:3] == ["t_ns", "t_ns_online", "t_refit"]
        assert t.schema.metadata[b"rigsync.channel"] == ch.encode()
        df = t.to_pandas()
        assert np.array_equal(df["t_ns_online"].to_numpy(), tables[ch]["t_ns"]), ch
    imu = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    for c in ("gyro_x_rad_s", "accel_z_m_s2", "dtheta_y_rad", "dvel_x_m_s", "temperature_c"):
        assert c in imu.columns
    assert np.allclose(imu["accel_z_m_s2"], 9.80665)
    fix = pd.read_parquet(os.path.join(out, "parquet", "FIX.parquet"))
    assert list(fix["tag_ids"].iloc[2]) == [1, 2, 3]
    assert man["channels"]["IMU"]["t_ns_refitted"] == truth["counts"]["IMU"]
    assert man["channels"]["POSE"]["t_ns_refitted"] == 0
    assert man["channels"]["POSE"]["clock_refit"]["refit"] is False


def test_export_refit_times_beat_the_online_times(exported):
    log, out, truth, man = exported
    imu = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    assert imu["t_refit"].all()
    # FREE samples (before lock, host clock online) are exported on GPS time through the log's PPS mapping
    true_ns = np.where(truth["imu_sync"] == 1, truth["imu_true_ns"], ct.host_to_gps(truth["imu_true_ns"]))
    assert np.array_equal(imu["t_free_mapped"].to_numpy(), truth["imu_sync"] == 0)
    for sync in (0, 1):
        m = truth["imu_sync"] == sync
        e_on = imu["t_ns_online"].to_numpy()[m] - truth["imu_true_ns"][m]
        e_re = imu["t_ns"].to_numpy()[m] - true_ns[m]
        rms_on, rms_re = np.sqrt(np.mean(e_on ** 2.0)), np.sqrt(np.mean(e_re ** 2.0))
        assert rms_re < 1000.0, (sync, rms_re)           # within 1 us of the true sample instants
        assert rms_re < rms_on / 5, (sync, rms_on, rms_re)
    cr = man["channels"]["IMU"]["clock_refit"]
    assert abs(cr["tick_ns"] - ct.IMU_TICK_NS * (1 + ct.IMU_SKEW)) < 1.0
    assert "delay 400000 ns" in cr["offset_from"]
    assert man["pps_refit"]["ok"] and man["pps_refit"]["residual_rms_ns"] < 400


def test_export_csv_reads_back_like_parquet(exported):
    log, out, truth, man = exported
    for ch in ("IMU", "INS", "HEALTH"):
        c = pd.read_csv(os.path.join(out, "csv", ch + ".csv"))
        p = pd.read_parquet(os.path.join(out, "parquet", ch + ".parquet"))
        assert list(c.columns) == list(p.columns)
        for col in p.columns:
            if p[col].dtype.kind in "if":
                assert np.array_equal(c[col].to_numpy(), p[col].to_numpy(), equal_nan=True), (ch, col)
    ins = pd.read_csv(os.path.join(out, "csv", "INS.csv"))
    assert ins["blocks"].iloc[0] == "attitude;position"


def test_export_tum_matches_evo_ape(exported):
    log, out, truth, man = exported
    pytest.importorskip("evo", reason="evo not installed (tools/requirements.txt)")
    from evo.core import metrics, sync
    from evo.tools import file_interface
    ape = man["tum"]["ape"]["POSE"]
    assert ape["reference"] == "TRUTH" and ape["pairs"] == truth["counts"]["POSE"]
    assert man["tum"]["ape_reference"]["channel"] == "TRUTH"
    ref = file_interface.read_tum_trajectory_file(os.path.join(out, "tum", "TRUTH.txt"))
    est = file_interface.read_tum_trajectory_file(os.path.join(out, "tum", "POSE.txt"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.005)
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((ref, est))
    rmse = m.get_statistic(metrics.StatisticsType.rmse)
    assert abs(rmse - ape["rmse_m"]) < 1e-6, (rmse, ape)
    assert 0.05 < ape["rmse_m"] < 0.12          # the simulated estimate has 0.05 m per axis of noise
    # the evo_ape command line agrees too
    evo_ape = os.path.join(os.path.dirname(sys.executable), "evo_ape")
    r = subprocess.run([evo_ape, "tum", os.path.join(out, "tum", "TRUTH.txt"), os.path.join(out, "tum", "POSE.txt"),
                        "--t_max_diff", "0.005", "--no_warnings"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("rmse")][0]
    assert abs(float(line.split()[1]) - ape["rmse_m"]) < 1e-5


def _read_cv_yaml(path):
    with open(path) as f:
        text = f.read()
    assert text.startswith("%YAML:1.0")
    return yaml.safe_load(text.split("\n", 1)[1])


def test_export_euroc_layout(exported):
    log, out, truth, man = exported
    from PIL import Image
    mav = os.path.join(out, "euroc", "mav0")
    imu = pd.read_csv(os.path.join(mav, "imu0", "data.csv"))
    assert len(imu) == truth["counts"]["IMU"] and imu.columns[0] == "#timestamp [ns]"
    p = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    assert np.array_equal(imu["#timestamp [ns]"].to_numpy(), p["t_ns"].to_numpy())
    cam = pd.read_csv(os.path.join(mav, "cam0", "data.csv"))
    assert len(cam) == truth["counts"]["IMAGE"]
    img = np.array(Image.open(os.path.join(mav, "cam0", "data", cam["filename"].iloc[4])))
    want = (np.add.outer(np.arange(48), np.arange(64)) * 2 + 4).astype(np.uint8)
    assert np.array_equal(img, want)
    gt = pd.read_csv(os.path.join(mav, "state_groundtruth_estimate0", "data.csv"))
    # the ground truth is the log's TRUTH, not the INS (another body's trajectory is never taken silently)
    assert len(gt) == truth["counts"]["TRUTH"] and man["euroc"]["reference"] == "TRUTH"
    assert gt.columns[1].strip() == "p_RS_R_x [m]"
    s = _read_cv_yaml(os.path.join(mav, "cam0", "sensor.yaml"))
    assert s["sensor_type"] == "camera" and len(s["T_BS"]["data"]) == 16
    # the intrinsics from --rig; the resolution is the frames' own (the rig file says 2452x2056: noted)
    assert s["intrinsics"] == [2400.0, 2400.0, 1226.0, 1028.0] and s["resolution"] == [64, 48]
    assert "2452" in s["comment"]
    T = np.array(s["T_BS"]["data"]).reshape(4, 4)
    assert np.allclose(T[:3, 3], [0.10, 0.0, 0.05]) and np.allclose(T[:3, :3] @ [0, 0, 1], [1, 0, 0])
    si = _read_cv_yaml(os.path.join(mav, "imu0", "sensor.yaml"))
    assert si["sensor_type"] == "imu" and abs(si["rate_hz"] - 200) < 0.5


def test_export_tum_ape_needs_truth_or_a_named_reference(exported, tmp_path):
    """Without TRUTH no APE is computed against some other trajectory (the INS): the manifest says why; a named
    reference is used, and said to be the user's choice."""
    log, out, truth, man = exported
    m1 = export.export(log, str(tmp_path / "a"), ["tum"], channels={"INS", "POSE"})
    assert m1["tum"]["ape"] == {} and "no TRUTH" in m1["tum"]["ape_note"]
    m2 = export.export(log, str(tmp_path / "b"), ["tum"], channels={"INS", "POSE"}, options={"reference": "INS"})
    assert m2["tum"]["ape"]["POSE"]["reference"] == "INS" and "named" in m2["tum"]["ape_reference"]["chosen"]


def test_export_euroc_takes_the_resolution_from_the_log_without_rig(exported, tmp_path):
    """Without --rig the resolution is the frames' own; the log carries no intrinsics (no message type holds
    them), so the sensor file, the manifest and the command's output say that --rig is needed for them."""
    log, out, truth, man = exported
    m = export.export(log, str(tmp_path / "o"), ["euroc"], channels={"IMU", "IMAGE"})
    s = _read_cv_yaml(os.path.join(str(tmp_path / "o"), "euroc", "mav0", "cam0", "sensor.yaml"))
    assert s["resolution"] == [64, 48] and s["intrinsics"] is None and "--camera-yaml" in s["comment"]
    e = m["euroc"]
    assert e["resolution"] == [64, 48] and e["resolution_from"] == "the log's frames"
    assert e["intrinsics_from"] is None and "no camera intrinsics" in e["intrinsics_note"]
    assert "--rig" in e["intrinsics_note"]
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "export", log, "-o", str(tmp_path / "cli"), "-f",
                        "euroc", "--quiet"], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert "euroc: the log carries no camera intrinsics" in r.stderr and "--rig" in r.stderr


def test_export_euroc_takes_the_intrinsics_from_the_rig_file_beside_the_log(exported, tmp_path):
    """A rig.yaml beside the log (as `rigsync sim` and the recorder leave it) gives the intrinsics without --rig;
    the resolution stays the frames' own (the rig file's 2452x2056 is noted as differing)."""
    log, out, truth, man = exported
    d = tmp_path / "run"
    d.mkdir()
    os.symlink(log, d / "rig.lcm")
    with open(os.path.join(REPO, "estimator", "rig.example.yaml")) as f:
        (d / "rig.yaml").write_text(f.read())
    m = export.export(str(d / "rig.lcm"), str(tmp_path / "o"), ["euroc"], channels={"IMU", "IMAGE"})
    s = _read_cv_yaml(os.path.join(str(tmp_path / "o"), "euroc", "mav0", "cam0", "sensor.yaml"))
    assert s["intrinsics"] == [2400.0, 2400.0, 1226.0, 1028.0] and s["resolution"] == [64, 48]
    assert "2452" in s["comment"]
    assert "beside the log" in m["euroc"]["intrinsics_from"] and m["euroc"]["intrinsics_note"] is None


def test_export_of_corrupt_log_keeps_intact_events_and_names_the_skipped(exported, tmp_path):
    log, out, truth, man = exported
    with open(log, "rb") as f:
        b = f.read()
    evs = ct.event_offsets(log)
    cut = evs[4000][0]
    last_off, last_size, last_ch = evs[-1]
    bad = b[:cut] + b"\x5a" * 1234 + b[cut:last_off + last_size - 7]
    p = str(tmp_path / "bad.lcm")
    with open(p, "wb") as f:
        f.write(bad)
    o = str(tmp_path / "out")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "export", p, "-o", o, "-f", "parquet,csv", "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"skipped corrupt bytes {cut}..{cut + 1234}" in r.stderr
    assert f"truncated last event at byte {last_off + 1234}" in r.stderr
    m = json.load(open(os.path.join(o, "rigsync_export.json")))
    want = dict(truth["counts"])
    want[last_ch] -= 1
    assert {ch: c["messages"] for ch, c in m["channels"].items()} == want
    assert m["reader"]["skipped"] == [[cut, cut + 1234]]


def test_export_refit_without_pps_keeps_online_gps_map_and_fixes_the_envelope(tmp_path):
    log = str(tmp_path / "nopps.lcm")
    truth = ct.make_rig_log(log, duration_s=60.0, seed=8, pps=False, image_hz=0, gps_wander_ns=0.0)
    man = export.export(log, str(tmp_path / "out"), ["parquet"])
    imu = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "IMU.parquet"))
    m = truth["imu_sync"] == 1
    e_on = (imu["t_ns_online"].to_numpy() - truth["imu_true_ns"])[m].astype(float)
    e_re = (imu["t_ns"].to_numpy() - truth["imu_true_ns"])[m].astype(float)
    assert imu["t_refit"].all() and man["pps_refit"] is None
    # the online host->GPS map is exact here, so what is left is the causal envelope's error, which goes
    assert np.sqrt(np.mean(e_re ** 2)) < 300, np.sqrt(np.mean(e_re ** 2))
    assert np.sqrt(np.mean(e_re ** 2)) < np.sqrt(np.mean(e_on ** 2)) / 3


def test_export_keeps_online_times_when_the_device_clock_does_not_advance(tmp_path):
    import rigsync
    n = 30000
    t = 1_000_000_000 + np.arange(n) * 5_000_000
    cols = ct.imu_columns(t, np.zeros((n, 3)), np.zeros((n, 3)), t_ns=t - 1000)
    cols[("header", "t_dev")] = 0                    # a service that stamps host time only
    log = str(tmp_path / "nodev.lcm")
    ct.write_fast_log(log, "IMU", rigsync.imu_t, cols, t)
    man = export.export(log, str(tmp_path / "out"), ["parquet"])
    assert man["channels"]["IMU"]["t_ns_refitted"] == 0
    assert man["channels"]["IMU"]["clock_refit"]["refit"] is False
    p = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "IMU.parquet"))
    assert np.array_equal(p["t_ns"].to_numpy(), t - 1000)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """A log with two flipped bits in IMU t_dev (a high one, and the lowest: one tick), a 150 ms host stall (30
    IMU samples arrive at once after it: no step, no outlier) and 4 INS counter steps."""
    d = tmp_path_factory.mktemp("faulty")
    log = str(d / "faulty.lcm")
    steps = [(50, 7000), (120, -3000), (260, 15000), (330, 900)]
    truth = ct.make_rig_log(log, duration_s=40.0, seed=7, image_hz=0, imu_flip=[(3000, 40), (5000, 0)],
                            ins_steps=steps, imu_stall=(6000, 150_000_000))
    out = str(d / "out")
    man = export.export(log, out, ["parquet"])
    return out, truth, man


def test_export_refit_an_outlier_t_dev_moves_no_other_sample(faulty):
    out, truth, man = faulty
    imu = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    bad = np.zeros(len(imu), bool)
    bad[[3000, 5000]] = True
    m = truth["imu_sync"] == 1
    e = (imu["t_ns"].to_numpy() - truth["imu_true_ns"]).astype(float)
    assert np.abs(e[m & ~bad]).max() < 5_000, np.abs(e[m & ~bad]).max()
    assert np.sqrt(np.mean(e[m & ~bad] ** 2)) < 1000
    assert not imu["t_refit"][bad].any() and imu["t_refit"][~bad].all()
    cr = man["channels"]["IMU"]["clock_refit"]
    assert cr["outlier_samples"] == 2 and cr["segments_refitted"] == 1, cr


def test_export_refit_is_segmented_at_counter_steps_and_checked_per_segment(faulty):
    out, truth, man = faulty
    ins = pd.read_parquet(os.path.join(out, "parquet", "INS.parquet"))
    true_gps = np.where(truth["ins_sync"] == 1, truth["ins_true_ns"], ct.host_to_gps(truth["ins_true_ns"]))
    assert ins["t_free_mapped"].to_numpy().sum() == (truth["ins_sync"] == 0).sum() > 0
    e = np.abs(ins["t_ns"].to_numpy() - true_gps)[20:] / 1e3
    e_on = np.abs(ins["t_ns_online"].to_numpy() - truth["ins_true_ns"])[20:] / 1e3
    assert np.percentile(e, 99) < 300 and e.max() < 1000, (np.percentile(e, 99), e.max())
    assert np.percentile(e, 99) <= np.percentile(e_on, 99)
    cr = man["channels"]["INS"]["clock_refit"]
    assert cr["segments"] == 5 and len(cr["segment_checks"]) == 5
    assert abs(cr["tick_ns"] / (100_000 / (1 - 25e-6)) - 1) < 20e-6, cr["tick_ns"]
    assert all("refit" in c and ("reason" in c or "floor_wander_p95_ns" in c) for c in cr["segment_checks"])


def test_export_refit_follows_a_crystal_whose_rate_swings(tmp_path):
    """An IMU crystal whose rate swings by 20 ppm over 40 s: the longest fit window would smooth it away (worse
    than the online fit); the re-fit takes the shorter window whose residual floor is flat."""
    log = str(tmp_path / "wobble.lcm")
    truth = ct.make_rig_log(log, duration_s=60.0, seed=3, image_hz=0, imu_wobble=(20, 40))
    man = export.export(log, str(tmp_path / "out"), ["parquet"], channels={"IMU", "PPS"})
    imu = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "IMU.parquet"))
    true = np.where(truth["imu_sync"] == 1, truth["imu_true_ns"], ct.host_to_gps(truth["imu_true_ns"]))
    e = np.abs(imu["t_ns"].to_numpy() - true)[1000:]
    e_on = np.abs(imu["t_ns_online"].to_numpy() - truth["imu_true_ns"])[1000:]
    assert np.percentile(e, 99) < np.percentile(e_on, 99) / 3, (np.percentile(e, 99), np.percentile(e_on, 99))
    c = man["channels"]["IMU"]["clock_refit"]["segment_checks"][0]
    assert c["refit"] and c["fit_window_s"] < 180, c


def test_export_csv_quotes_what_needs_quoting(tmp_path):
    """Commas, quotes and newlines in strings and in variable-length fields survive the CSV (pyarrow's writer)."""
    import rigsync
    from rigsync.logwrite import write_events
    events = []
    texts = ['plain', 'a,b', 'say "hi"', 'two\nlines', '']
    for k, txt in enumerate(texts):
        h = rigsync.health_t()
        h.header = ct._header(1_000_000_000 + k, 1_000_000_000 + k, 0, k, 0)
        h.service, h.channel, h.status = "rigsync-test", "X", txt
        h.extra_names, h.extra_values, h.nextra = [txt + ",x", 'q"'], [1, 2], 2
        events.append((1_000_000_000 + k, "HEALTH", h.encode()))
    log = str(tmp_path / "quotes.lcm")
    write_events(log, events)
    export.export(log, str(tmp_path / "out"), ["csv"])
    c = pd.read_csv(os.path.join(str(tmp_path / "out"), "csv", "HEALTH.csv"), keep_default_na=False)
    assert list(c["status"]) == texts
    assert list(c["extra_names"]) == [f'{t},x;q"' for t in texts]
    assert list(c["extra_values"]) == ["1;2"] * len(texts)


def test_export_keeps_the_online_times_where_the_refit_is_worse_and_says_why(tmp_path, monkeypatch):
    """A broken offline envelope (the C fit's map and the one-line envelope tilted by 500 ppm, as a fit across an
    unseen step would be): its residual floor wanders far more than the online times', so every segment keeps
    its online times and the manifest gives the reason."""
    from rigsync import clock as rclock
    from rigsync.export import timefit
    good = rclock.two_sided_map

    def tilted(d, h, tick, **kw):
        out = good(d, h, tick, **kw)
        return out + np.round((np.asarray(d) - d[0]) * tick * 500e-6).astype(np.int64)
    monkeypatch.setattr(timefit.clock, "two_sided_map", tilted)
    hull = timefit._hull_line
    calls = []

    def tilted_line(x, y):                  # the one-line envelope of a segment the longest window holds
        a, b = hull(x, y)
        if not calls:                       # the envelope (the check's own reference line stays right)
            calls.append(1)
            return a, b + 500e-6
        return a, b
    monkeypatch.setattr(timefit, "_hull_line", tilted_line)
    log = str(tmp_path / "tilt.lcm")
    truth = ct.make_rig_log(log, duration_s=30.0, seed=2, image_hz=0)
    man = export.export(log, str(tmp_path / "out"), ["parquet"], channels={"IMU", "PPS"})
    imu = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "IMU.parquet"))
    assert not imu["t_refit"].any()
    locked = truth["imu_sync"] == 1
    assert np.array_equal(imu["t_ns"].to_numpy()[locked], truth["imu_online_ns"][locked])
    cr = man["channels"]["IMU"]["clock_refit"]
    assert cr["segments_online_kept"] == len(cr["segment_checks"]) >= 1
    assert all("online times kept" in c["reason"] for c in cr["segment_checks"]), cr["segment_checks"]


def test_export_refit_is_never_worse_than_online_where_the_delivery_floor_rises(tmp_path):
    """Two spells of host load lift the IMU's and the INS's delivery floor by 40 and 30 us for about 20 s each,
    and no FREE start gives the service's delay (locked from the first sample; the online host->GPS map within
    0.2 us, as the simulated rig's services have it). The re-fit must not follow the lifted floor (a shorter fit
    window, or rs_clock's least-squares slope over the bins near the hull, did: IMU 13/38/38.5 us against the
    online 1.9/35.6/36.4), nor take the online fit's wander as its offset: against the truth it is no worse than
    the online times on median, p99 and max, for each channel."""
    log = str(tmp_path / "busy.lcm")
    truth = ct.make_rig_log(log, duration_s=60.0, seed=5, lock_after_s=0.0, image_hz=0, gps_wander_ns=2.0,
                            ins_steps=[], busy=[(8, 26, 40_000), (34, 56, 30_000)])
    man = export.export(log, str(tmp_path / "out"), ["parquet"], channels={"IMU", "INS", "PPS"})
    for ch, key, skip in (("IMU", "imu", 400), ("INS", "ins", 20)):
        df = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", ch + ".parquet"))
        assert (truth[key + "_sync"] == 1).all()
        e = np.abs(df["t_ns"].to_numpy() - truth[key + "_true_ns"])[skip:] / 1e3
        e_on = np.abs(df["t_ns_online"].to_numpy() - truth[key + "_true_ns"])[skip:] / 1e3
        q, q_on = (np.array([np.median(a), np.percentile(a, 99), a.max()]) for a in (e, e_on))
        cr = man["channels"][ch]["clock_refit"]
        assert df["t_refit"].to_numpy()[skip:].mean() > 0.99, (ch, cr["segment_checks"])
        assert (q <= q_on).all(), (ch, q, q_on, cr["segment_checks"])
        assert "least arrival - online time" in cr["offset_from"], ch
        if ch == "IMU":               # 200 Hz: the idle floor is well sampled, the lifts are all the online error
            assert q[1] < 10.0, q
