"""Export re-fits camera frame times (passive sync on the frames) and keeps latched and trigger-board times."""
import os

import numpy as np
import pandas as pd
import pytest

import rigsync
from rigsync import export
from rigsync.export import camfit
from rigsync.export.timefit import OnlineClock
from rigsync.logwrite import write_events

import conftest_tools as ct

FPS = 4.0
DURATION_S = 240.0
SKEW = 40e-6                     # camera crystal 40 ppm fast against the host
FLOOR_NS = 20_000_000            # camera -> host: exposure end to first packet, fixed part
JITTER_NS = 5_000_000            # exponential arrival jitter, mean
DEV0 = 987_654_321_000           # camera counter at the first frame, ns
LOCK_S = 20.0                    # PPS lock after the start: the first frames are FREE
TRIGGERED = range(300, 340)      # frames the sync board timed (trigger_seq >= 0)
PTP_FROM = 900                   # from this frame on the camera is a PTP slave (time_source TIME_PTP)

# the names the camera service publishes in its HEALTH extras (logger/camera/camera_health.c), then Aravis' own
CAMERA_EXTRAS = ["completed", "failures", "underruns", "missing_packets", "resent_packets", "resend_requests",
                 "missing_frames", "incomplete_dropped", "publish_errors", "reconnects", "png_cpu_ms",
                 "trigger_matched", "trigger_unmatched", "timestamp_latches", "timestamp_latch_errors",
                 "timestamp_latch_rejected", "n_completed_buffers", "n_failures"]


def make_camera_log(path, latched=False, seed=11, restart_at=None, ptp_from=None, latch_pairs=False):
    """A log of CAMERA frames as rigsync-camera stamps them, with PPS, HEALTH and TAGS; returns the truth.
    restart_at: frame index where the camera powers off for 4 s and comes back with its counter restarted.
    latched: the service's clock is fed by latched counter readings (their quickest of each second in HEALTH
    when latch_pairs, as the service logs them since it does, else absent as from an older service)."""
    rng = np.random.default_rng(seed)
    h_start = 5_000_000_000
    lock_host = h_start + int(LOCK_S * 1e9)
    n = int(DURATION_S * FPS)
    k = np.arange(n)
    # free-running on the camera clock: exposure starts every 250 ms of camera time
    dev = DEV0 + np.round(k * 1e9 / FPS).astype(np.int64)
    start_host = h_start + np.round(k * 1e9 / FPS / (1 + SKEW)).astype(np.int64)
    after = k >= (restart_at if restart_at is not None else n)
    start_host[after] += 4_000_000_000
    dev[after] = 55_000_000 + np.round((k[after] - k[after][0]) * 1e9 / FPS).astype(np.int64) if after.any() else 0
    exp_us = np.float32(5000.0 + 3000.0 * np.sin(2 * np.pi * k / 400.0)).astype(np.float64)   # auto exposure
    exp_ns = np.round(exp_us * 1000.0).astype(np.int64)
    end_host = start_host + np.round(exp_ns / (1 + SKEW)).astype(np.int64)
    arrival = end_host + FLOOR_NS + rng.exponential(JITTER_NS, n).astype(np.int64)
    true_mid_host = start_host + (end_host - start_host) // 2
    trig = np.isin(k, list(TRIGGERED))
    pairs = []
    if latched and latch_pairs:
        # camera_latch.c cam_latch_take: four times a second, host = middle of the latch command's round trip (the
        # camera latches somewhere inside it); rs_clock fed with (latched counter, host); frames mapped with
        # rs_clock_map(t_dev) + exposure/2
        from rigsync.clock import PassiveSync
        clk = PassiveSync(1)
        t_latch = h_start - 200_000_000 + np.arange(int((DURATION_S + 1) * 4)) * 250_000_000 + \
            rng.integers(0, 2_000_000, int((DURATION_S + 1) * 4))
        rtt = 300_000 + rng.exponential(150_000, len(t_latch)).astype(np.int64)
        u = rng.uniform(0.3, 0.7, len(t_latch))
        t0 = t_latch - np.round(rtt * u).astype(np.int64)
        lmid = t0 + rtt // 2
        ldev = DEV0 + np.round((t_latch - h_start) * (1 + SKEW)).astype(np.int64)
        t_mid_host = np.empty(n, np.int64)
        j = 0
        for i in np.argsort(arrival, kind="stable"):
            while j < len(t_latch) and t0[j] + rtt[j] <= arrival[i]:
                clk.update(int(ldev[j]), int(lmid[j]))
                j += 1
            t_mid_host[i] = clk.map(int(dev[i])) + exp_ns[i] // 2
        pairs = list(zip((t0 + rtt).tolist(), ldev.tolist(), lmid.tolist(), rtt.tolist()))
    elif latched:
        # rs_clock fed by latched (counter, host) pairs: frames mapped within ~20 us of the true instant
        t_mid_host = true_mid_host + rng.integers(-20_000, 20_000, n)
    else:
        # camera_time.c camera_time_begin: t_end_host = rs_clock_update(t_dev + exposure_ns, t_host);
        # t_mid = t_end - exposure/2
        env = np.empty(n, np.int64)
        for part in (~after, after):          # the service resets its clock when the camera comes back
            if part.any():
                clk = OnlineClock(1)
                env[part] = clk.update((dev + exp_ns)[part], arrival[part])
                clk.close()
        t_mid_host = env - exp_ns // 2
    locked = t_mid_host >= lock_host
    wander = np.cumsum(rng.normal(0, 30.0, n)).astype(np.int64)          # online host->GPS map error
    t_ns = np.where(locked, ct.host_to_gps(t_mid_host) + wander, t_mid_host)
    sync = np.where(locked, 1, 0)
    # the sync board's frames: t_ns = its trigger time + exposure/2, on GPS time
    t_ns = np.where(trig, ct.host_to_gps(true_mid_host), t_ns)
    sync = np.where(trig, 1, sync)
    # PTP slave frames: the camera's own time of the exposure start on GPS time (within ~200 ns)
    ptp = (k >= ptp_from) & ~trig if ptp_from is not None else np.zeros(n, bool)
    t_ns = np.where(ptp, ct.host_to_gps(true_mid_host) + rng.integers(-200, 200, n), t_ns)
    sync = np.where(ptp, 1, sync)
    source = np.where(trig, rigsync.image_t.TIME_TRIGGER, np.where(ptp, rigsync.image_t.TIME_PTP,
                                                                   rigsync.image_t.TIME_PASSIVE))
    # truth in the service's convention: mid-exposure, plus (passive sync on the frames) the fixed
    # exposure-end-to-first-packet delay that the frames' passive sync (online and re-fitted alike) cannot see
    truth_host = true_mid_host + (0 if latched else FLOOR_NS)
    truth = np.where(sync == 1, ct.host_to_gps(truth_host), truth_host)

    events = []
    for i in range(n):
        im = rigsync.image_t()
        im.header = ct._header(t_ns[i], arrival[i], dev[i], i, sync[i], 300_000)
        im.width, im.height, im.stride, im.pixel_format, im.encoding = 16, 12, 16, "Mono8", 0
        im.data = ((np.add.outer(np.arange(12), np.arange(16)) + i) % 256).astype(np.uint8).tobytes()
        im.size = len(im.data)
        im.frame_id = (i + 1) & 0xFFFF
        im.exposure_us = float(exp_us[i])
        im.trigger_seq = int(k[i]) if trig[i] else -1
        im.time_source = int(source[i])
        events.append((int(arrival[i]), "CAMERA", im.encode()))
        if i % 4 == 0:
            td = rigsync.tag_detections_t()
            td.header = ct._header(t_ns[i], arrival[i], dev[i], i // 4, sync[i], 300_000)
            td.image_seq, td.family, td.ndetections, td.detections = i, "tag36h11", 0, []
            events.append((int(arrival[i]) + 30_000_000, "TAGS", td.encode()))
    for s in range(int(DURATION_S) + 6):
        h = h_start + s * 1_000_000_000 + 3_000_000
        hm = rigsync.health_t()
        hm.header = ct._header(ct.host_to_gps(h) if h >= lock_host else h, h, h, s, 1 if h >= lock_host else 0)
        hm.service, hm.channel, hm.device = "rigsync-camera", "CAMERA", "Aravis-Fake-RS01"
        hm.connected, hm.samples = True, int(min(n, s * FPS))
        values = {name: 0 for name in CAMERA_EXTRAS}
        values["completed"] = values["n_completed_buffers"] = hm.samples
        values["timestamp_latches"] = 4 * s if latched else 0
        values["reconnects"] = int(restart_at is not None and h > start_host[restart_at])
        if latch_pairs:
            # the quickest latch of the last second (camera_health.c: timestamp_latch_*)
            sec = [p for p in pairs if h - 1_000_000_000 < p[0] <= h]
            best = min(sec, key=lambda p: p[3]) if sec else (0, 0, 0, 0)
            values.update(timestamp_latch_t_dev_ns=best[1], timestamp_latch_host_ns=best[2],
                          timestamp_latch_rtt_ns=best[3])
        hm.extra_names = list(values)
        hm.extra_values = list(values.values())
        hm.nextra = len(values)
        hm.status = "streaming"
        events.append((h, "HEALTH", hm.encode()))
    g_first = int(ct.host_to_gps(h_start) // 1_000_000_000 + 1)
    g_last = int(ct.host_to_gps(h_start + int((DURATION_S + 5) * 1e9)) // 1_000_000_000)
    for s, gs in enumerate(range(g_first, g_last + 1)):
        edge = int(ct.gps_to_host(gs * 1_000_000_000)) + int(rng.normal(0, 200))
        m = rigsync.pps_t()
        lk = edge >= lock_host
        m.header = ct._header(gs * 1_000_000_000 if lk else edge, edge, gs, s, 1 if lk else 0)
        m.edge_host_ns, m.gps_s, m.leap_s, m.state, m.source = edge, gs, 18, 1 if lk else 0, "fifo:test"
        events.append((edge + 50_000, "PPS", m.encode()))
    write_events(path, events)
    return {"truth_ns": truth, "online_ns": t_ns, "triggered": trig, "ptp": ptp, "sync": sync, "n": n}


@pytest.fixture(scope="module")
def passive(tmp_path_factory):
    d = tmp_path_factory.mktemp("camfit")
    log = str(d / "cam.lcm")
    truth = make_camera_log(log, ptp_from=PTP_FROM)
    out = str(d / "out")
    man = export.export(log, out, ["parquet", "euroc", "mcap", "rosbag2"])
    return log, out, truth, man


def test_export_refits_passive_camera_frames_better_than_online(passive):
    log, out, truth, man = passive
    cam = pd.read_parquet(os.path.join(out, "parquet", "CAMERA.parquet"))
    assert len(cam) == truth["n"]
    assert np.array_equal(cam["t_ns_online"].to_numpy(), truth["online_ns"])
    p = ~truth["triggered"] & ~truth["ptp"]
    assert cam["t_refit"].to_numpy()[p].all()
    # FREE frames are exported on GPS time through the log's PPS mapping (t_free_mapped), online on the host's
    assert np.array_equal(cam["t_free_mapped"].to_numpy(), truth["sync"] == 0)
    true_ex = np.where(truth["sync"] == 0, ct.host_to_gps(truth["truth_ns"]), truth["truth_ns"])
    e_on = np.abs(cam["t_ns_online"].to_numpy() - truth["truth_ns"])[p]
    e_re = np.abs(cam["t_ns"].to_numpy() - true_ex)[p]
    p99_on, p99_re = np.percentile(e_on, 99), np.percentile(e_re, 99)
    print(f"camera frames, error against truth: online p99 {p99_on / 1e3:.1f} us, re-fit p99 {p99_re / 1e3:.1f} us,"
          f" re-fit median {np.median(e_re) / 1e3:.1f} us")
    assert p99_re < 50_000, p99_re
    assert p99_re < p99_on / 3, (p99_on, p99_re)
    for sync in (0, 1):          # FREE (host base) and LOCKED (GPS through the PPS re-fit) frames alike
        m = p & (truth["sync"] == sync)
        assert m.sum() > 20
        assert np.percentile(np.abs(cam["t_ns"].to_numpy() - true_ex)[m], 99) < 50_000, sync
    c = man["channels"]["CAMERA"]
    assert c["clock_refit"]["refit"] is True
    assert c["t_ns_refitted"] == p.sum() and c["t_ns_online_only"] == (~p).sum()
    assert c["clock_refit"]["modes"] == {camfit.MODE_TRIGGER: int(truth["triggered"].sum()),
                                         camfit.MODE_PTP: int(truth["ptp"].sum()), camfit.MODE_PASSIVE: int(p.sum())}
    assert abs(c["clock_refit"]["online_model_check"]["constant_ns"]) <= 1          # the service's own convention
    assert abs(c["clock_refit"]["skew_ppm_median"] + SKEW * 1e6) < 0.5     # host per camera ns: -40 ppm


def test_export_keeps_trigger_board_and_ptp_frame_times(passive):
    log, out, truth, man = passive
    cam = pd.read_parquet(os.path.join(out, "parquet", "CAMERA.parquet"))
    assert truth["triggered"].sum() == len(TRIGGERED) and truth["ptp"].sum() == truth["n"] - PTP_FROM
    t = truth["triggered"] | truth["ptp"]
    assert np.array_equal(cam["t_ns"].to_numpy()[t], truth["online_ns"][t])
    assert not cam["t_refit"].to_numpy()[t].any()


def test_export_tags_follow_their_frames_refitted_time(passive):
    log, out, truth, man = passive
    cam = pd.read_parquet(os.path.join(out, "parquet", "CAMERA.parquet"))
    tags = pd.read_parquet(os.path.join(out, "parquet", "TAGS.parquet"))
    want = cam.set_index("seq").loc[tags["image_seq"].to_numpy()]
    assert np.array_equal(tags["t_ns"].to_numpy(), want["t_ns"].to_numpy())
    assert np.array_equal(tags["t_refit"].to_numpy(), want["t_refit"].to_numpy())
    assert man["channels"]["TAGS"]["clock_refit"]["refit"] is True


def test_export_euroc_mcap_rosbag2_stamp_images_with_the_refitted_time(passive):
    log, out, truth, man = passive
    cam = pd.read_parquet(os.path.join(out, "parquet", "CAMERA.parquet"))
    t = cam["t_ns"].to_numpy()
    csv = pd.read_csv(os.path.join(out, "euroc", "mav0", "cam0", "data.csv"))
    assert np.array_equal(csv["#timestamp [ns]"].to_numpy(), t)
    assert list(csv["filename"]) == [f"{x}.png" for x in t]
    assert all(os.path.exists(os.path.join(out, "euroc", "mav0", "cam0", "data", f"{x}.png")) for x in t[:20])
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    with open(os.path.join(out, "mcap", "rigsync.mcap"), "rb") as f:
        got = [(m.log_time, d.timestamp) for _, c, m, d in
               make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/CAMERA"])]
    assert [g[0] for g in got] == t.tolist()
    assert [g[1].seconds * 10**9 + g[1].nanos for g in got] == t.tolist()
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    stamps = []
    with Reader(os.path.join(out, "rosbag2")) as r:
        for conn, tt, raw in r.messages():
            if conn.topic == "/rigsync/CAMERA":
                m = ts.deserialize_cdr(raw, conn.msgtype)
                assert tt == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                stamps.append(tt)
    assert stamps == t.tolist()


def test_export_refits_across_a_camera_restart_with_its_counter_reset(tmp_path):
    log = str(tmp_path / "restart.lcm")
    truth = make_camera_log(log, restart_at=500)
    man = export.export(log, str(tmp_path / "out"), ["parquet"])
    cam = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "CAMERA.parquet"))
    p = ~truth["triggered"]
    assert cam["t_refit"].to_numpy()[p].all()
    # FREE frames are exported on GPS time through the log's PPS mapping (t_free_mapped), online on the host's
    assert np.array_equal(cam["t_free_mapped"].to_numpy(), truth["sync"] == 0)
    true_ex = np.where(truth["sync"] == 0, ct.host_to_gps(truth["truth_ns"]), truth["truth_ns"])
    e_on = np.abs(cam["t_ns_online"].to_numpy() - truth["truth_ns"])[p]
    e_re = np.abs(cam["t_ns"].to_numpy() - true_ex)[p]
    # each clock segment has half the frames: the envelope's slope, hence its ends, are less certain (the
    # hull line's error at the ends of n frames with exponential jitter of mean J is a few J / n)
    assert np.percentile(e_re, 99) < 150_000 and np.percentile(e_re, 99) < np.percentile(e_on, 99) / 3
    cr = man["channels"]["CAMERA"]["clock_refit"]
    assert cr["segments"] == 2
    # the online model is replayed with the service's reset at the reconnect: it matches exactly
    assert cr["online_model_check"]["robust_spread_ns"] <= 1


def test_export_keeps_latched_camera_times_and_says_why(tmp_path):
    log = str(tmp_path / "latched.lcm")
    truth = make_camera_log(log, latched=True)
    man = export.export(log, str(tmp_path / "out"), ["parquet"])
    cam = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "CAMERA.parquet"))
    mapped = cam["t_free_mapped"].to_numpy()            # FREE frames: the online times, mapped onto GPS
    assert np.array_equal(mapped, truth["sync"] == 0)
    assert np.array_equal(cam["t_ns"].to_numpy()[~mapped], truth["online_ns"][~mapped])
    assert np.abs(cam["t_ns"].to_numpy()[mapped] - ct.host_to_gps(truth["online_ns"][mapped])).max() < 2_000
    assert not cam["t_refit"].any()
    c = man["channels"]["CAMERA"]
    assert c["t_ns_refitted"] == 0 and c["clock_refit"]["refit"] is False
    assert "timestamp_latches" in c["clock_refit"]["reason"] and "latched" in c["clock_refit"]["reason"]
    assert c["clock_refit"]["modes"][camfit.MODE_LATCH] == (~truth["triggered"]).sum()
    assert man["channels"]["TAGS"]["clock_refit"]["refit"] is False


def test_export_refits_latched_camera_times_from_the_logged_latch_pairs(tmp_path):
    log = str(tmp_path / "latched_pairs.lcm")
    truth = make_camera_log(log, latched=True, latch_pairs=True)
    man = export.export(log, str(tmp_path / "out"), ["parquet"])
    cam = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "CAMERA.parquet"))
    p = ~truth["triggered"]
    assert cam["t_refit"].to_numpy()[p].all() and not cam["t_refit"].to_numpy()[~p].any()
    # FREE frames are exported on GPS time through the log's PPS mapping (t_free_mapped), online on the host's
    assert np.array_equal(cam["t_free_mapped"].to_numpy(), truth["sync"] == 0)
    true_ex = np.where(truth["sync"] == 0, ct.host_to_gps(truth["truth_ns"]), truth["truth_ns"])
    e_on = np.abs(cam["t_ns_online"].to_numpy() - truth["truth_ns"])[p]
    e_re = np.abs(cam["t_ns"].to_numpy() - true_ex)[p]
    p99_on, p99_re = np.percentile(e_on, 99), np.percentile(e_re, 99)
    print(f"latched camera, error against truth: online p99 {p99_on / 1e3:.1f} us (median "
          f"{np.median(e_on) / 1e3:.1f}), re-fit p99 {p99_re / 1e3:.1f} us (median {np.median(e_re) / 1e3:.1f})")
    assert p99_re < 25_000 and p99_re < p99_on / 3, (p99_on, p99_re)
    c = man["channels"]["CAMERA"]["clock_refit"]
    assert c["refit"] is True and c["modes"][camfit.MODE_LATCH] == p.sum()
    assert c["latch_pairs"] >= DURATION_S - 2


def test_camfit_envelope_ignores_a_point_far_below_the_rest():
    rng = np.random.default_rng(3)
    x = np.sort(rng.uniform(0, 200e9, 800))
    y = 1e-6 * x + rng.exponential(5e6, 800)
    a0, b0, t0 = camfit.robust_envelope_line(x, y)
    assert t0 == 0
    y[400] = 1e-6 * x[400] - 3e6     # one frame 3 ms below the floor (a wrong exposure in the log)
    a, b, t = camfit.robust_envelope_line(x, y)
    assert t >= 1
    xc = x.mean()
    assert abs((a + b * xc) - (a0 + b0 * xc)) < 20_000
