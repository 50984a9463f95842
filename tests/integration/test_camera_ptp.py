"""Integration: rigsync-camera's PTP path against our fake PTP-slave camera (its clock on TAI), in a private netns:
exact PTP times, the fall-back to passive sync while the master is away (nothing mislabelled), --ptp off and
require, the trigger board still first."""
import pytest

from test_camera_service import run, last_health, assert_in_order, pytestmark  # noqa: F401  (same fixtures, skips)

TIME_PASSIVE, TIME_TRIGGER, TIME_PTP = 0, 1, 2
SYNC_FREE, SYNC_LOCKED = 0, 1
SMALL = ("--sensor", "640x480")


# the test's sync board is a Python thread tailing the fake's truth file: on a loaded machine its report can come
# later than the service's default 50 ms wait, which a real board on the rig's network does not
BOARD_WAIT = ["--trigger-wait-ms", "300"]


def ptp_truth(s, run_i=0):
    return {int(k): v for k, v in s["ptp_truth"][run_i].items()}


def true_mid_gps_ns(f, pt):
    return pt[f["counter"]]["t_start_gps_ns"] + round(f["exposure_us"] * 500)


def true_mid_mono_ns(f, truth):
    t = truth[f["counter"]]
    return t["t_start_ns"] + t["exposure_us"] * 500


def test_camera_ptp_slave_frames_carry_the_cameras_ptp_time_on_gps(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 3, *SMALL, "--ptp")
    frames = s["frames"]
    assert s["service_alive"], s["service_log"]
    assert len(frames) >= 12 and all(f["exact"] for f in frames)
    assert_in_order(frames)
    pt = ptp_truth(s)
    truth = {r["counter"]: r for r in s["truth"][0]}
    # the first frames may arrive before a poll has seen the camera a slave for long enough: passive, and said so
    ptp = [f for f in frames if f["time_source"] == TIME_PTP]
    assert frames[-1]["time_source"] == TIME_PTP
    assert all(f["time_source"] == TIME_PTP for f in frames[3:]), [f["time_source"] for f in frames]
    errs = []
    for f in ptp:
        assert pt[f["counter"]]["slave"]
        assert f["t_dev"] == truth[f["counter"]]["t_dev"], "t_dev is not the camera's PTP timestamp"
        assert f["sync"] == SYNC_LOCKED, "a PTP time is GPS time: sync must say LOCKED"
        assert 0 < f["t_sigma_ns"] < 10000
        errs.append(f["t_ns"] - true_mid_gps_ns(f, pt))
    print(f"PTP frames: {len(ptp)} of {len(frames)}; t_ns - true middle of exposure (GPS): "
          f"min {min(errs)} ns, max {max(errs)} ns")
    assert max(abs(e) for e in errs) <= 1000, errs
    for f in frames:
        if f["time_source"] == TIME_PASSIVE:  # no PPS here: passive sync is on the host clock, and says so
            assert f["sync"] == SYNC_FREE and abs(f["t_ns"] - true_mid_mono_ns(f, truth)) < 20_000_000
    h = last_health(s)
    assert h["extra"]["ptp_slave"] == 1 and "PTP slave" in h["status"], h
    assert abs(h["extra"]["ptp_offset_ns"]) < 1000, "the camera's offset from master is not in HEALTH"
    assert h["extra"]["ptp_frames"] == len(ptp) and h["extra"]["ptp_losses"] == 0


@pytest.mark.parametrize("style, enable, offset", [
    ("gev", "GevIEEE1588=true", True),   # GigE Vision 1.2 / older Basler names, with latch and offset
    ("avt", "PtpMode=Slave", False),     # Allied Vision: PtpMode and a live PtpStatus, no offset
])
def test_camera_ptp_other_models_feature_names_are_found_and_turned_on(tmp_path, style, enable, offset):
    # these fakes power up with PTP off: the service turns it on, the camera locks 300 ms later
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 2.5, *SMALL, "--ptp", "--ptp-style", style)
    frames = s["frames"]
    assert s["service_alive"], s["service_log"]
    assert f"PTP on ({enable})" in s["service_log"], s["service_log"]
    pt = ptp_truth(s)
    truth = {r["counter"]: r for r in s["truth"][0]}
    assert not pt[0]["slave"], "the fake was a slave before the service turned PTP on"
    for f in frames:
        if f["time_source"] == TIME_PTP:
            assert pt[f["counter"]]["slave"] and abs(f["t_ns"] - true_mid_gps_ns(f, pt)) <= 1000
        else:  # before the lock the camera clock free-runs off TAI: passive sync, on the host clock
            assert f["time_source"] == TIME_PASSIVE and f["sync"] == SYNC_FREE
            assert abs(f["t_ns"] - true_mid_mono_ns(f, truth)) < 20_000_000
    assert all(f["time_source"] == TIME_PTP for f in frames[6:]), [f["time_source"] for f in frames]
    h = last_health(s)
    assert h["extra"]["ptp_slave"] == 1 and ("ptp_offset_ns" in h["extra"]) == offset, h


def test_camera_ptp_lost_master_falls_back_to_passive_sync_and_returns(tmp_path):
    # the master goes away 1.5 s after the first frame, for 2 s: the camera free-runs (40 ppm) and reads Listening
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 5.5, *SMALL, "--ptp",
            "--ptp-drop-at", 1.5, "--ptp-drop-for", 2)
    frames = s["frames"]
    assert s["service_alive"], s["service_log"]
    assert len(frames) >= 22 and all(f["exact"] for f in frames)
    assert_in_order(frames)
    pt = ptp_truth(s)
    truth = {r["counter"]: r for r in s["truth"][0]}
    away = [f for f in frames if not pt[f["counter"]]["slave"]]
    assert len(away) >= 7, "the drop did not happen while frames came"
    # none mislabelled: every frame with a PTP time was exposed while the camera was a slave, and is exact
    for f in frames:
        if f["time_source"] == TIME_PTP:
            assert pt[f["counter"]]["slave"], f"frame {f['counter']} took a PTP time while the master was away"
            assert f["sync"] == SYNC_LOCKED and abs(f["t_ns"] - true_mid_gps_ns(f, pt)) <= 1000
        else:
            assert f["time_source"] == TIME_PASSIVE
            assert f["sync"] == SYNC_FREE, "a passive-sync time without PPS must not claim GPS time"
            assert abs(f["t_ns"] - true_mid_mono_ns(f, truth)) < 20_000_000, (
                f"passive-sync time of frame {f['counter']} off by "
                f"{(f['t_ns'] - true_mid_mono_ns(f, truth)) / 1e6:.1f} ms")
    # while the master is away (after one poll period at most) frames are stamped by passive sync
    assert all(f["time_source"] == TIME_PASSIVE for f in away)
    # before the drop and after it (past the poll and the guard), frames take the PTP time again
    first_away, last_away = away[0]["counter"], away[-1]["counter"]
    before = [f for f in frames if 3 <= f["counter"] < first_away - 1]
    after = [f for f in frames if f["counter"] > last_away + 2]
    assert len(before) >= 3 and len(after) >= 5, (len(before), len(after))
    assert all(f["time_source"] == TIME_PTP for f in before + after), \
        [(f["counter"], f["time_source"]) for f in before + after]
    assert "no longer a PTP slave" in s["service_log"] and "fall back to passive sync" in s["service_log"]
    assert any(x["extra"]["ptp_slave"] == 0 and x["connected"] for x in s["health"]), "HEALTH never said so"
    h = last_health(s)
    assert h["extra"]["ptp_slave"] == 1 and h["extra"]["ptp_losses"] == 1, h
    assert h["extra"]["ptp_fallback_frames"] >= len(away)


def test_camera_ptp_off_ignores_the_cameras_ptp(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 2, *SMALL, "--ptp", service_args=["--ptp", "off"])
    frames = s["frames"]
    assert len(frames) >= 8 and all(f["exact"] for f in frames)
    truth = {r["counter"]: r for r in s["truth"][0]}
    for f in frames:
        assert f["time_source"] == TIME_PASSIVE and f["sync"] == SYNC_FREE
        assert abs(f["t_ns"] - true_mid_mono_ns(f, truth)) < 20_000_000
    h = last_health(s)
    assert "PTP off" in h["status"] and h["extra"]["ptp_slave"] == 0 and h["extra"]["ptp_frames"] == 0, h
    assert "ptp_offset_ns" not in h["extra"]


def test_camera_ptp_trigger_board_time_still_comes_first(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 2, *SMALL, "--ptp", "--triggers",
            service_args=["--exposure-us", "20000", *BOARD_WAIT])
    frames = s["frames"]
    assert len(frames) >= 8
    truth = {r["counter"]: r for r in s["truth"][0]}
    for f in frames[1:]:
        assert f["time_source"] == TIME_TRIGGER and f["trigger_seq"] == 1000 + f["counter"]
        assert f["t_ns"] == truth[f["counter"]]["t_start_ns"] + 10_000_000
    assert last_health(s)["extra"]["ptp_slave"] == 1


@pytest.mark.parametrize("report_after_stop_ms", [30, -1])
def test_camera_ptp_a_frame_waiting_for_its_report_at_the_stop_still_takes_it(tmp_path, report_after_stop_ms):
    # issue 18: the service stopped while the last frame waited for its report, and that frame went out with its
    # PTP time. Here the board holds frame 5's report back, the service is stopped 100 ms after that frame was
    # sent, and the report comes 30 ms after the stop (or never): the frame still takes its trigger (or, without
    # a report, goes out on PTP and is counted)
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 4, *SMALL, "--ptp", "--triggers",
            "--stop-at-report", 5, "--report-after-stop-ms", report_after_stop_ms,
            service_args=["--exposure-us", "20000", "--trigger-wait-ms", "500"])
    frames = s["frames"]
    assert s["service_rc"] == 0, s["service_log"]
    truth = {r["counter"]: r for r in s["truth"][0]}
    by_counter = {f["counter"]: f for f in frames}
    assert 5 in by_counter and len(frames) >= 5, [f["counter"] for f in frames]
    for f in frames[1:]:
        if f["counter"] < 5:
            assert f["time_source"] == TIME_TRIGGER and f["trigger_seq"] == 1000 + f["counter"], f
    last, h = by_counter[5], last_health(s)
    if report_after_stop_ms >= 0:
        assert last["time_source"] == TIME_TRIGGER and last["trigger_seq"] == 1005, last
        assert last["t_ns"] == truth[5]["t_start_ns"] + 10_000_000
        assert h["extra"]["frames_without_trigger"] == 0, h
    else:
        assert last["time_source"] == TIME_PTP and last["trigger_seq"] == -1, last
        assert h["extra"]["frames_without_trigger"] == 1 and h["extra"]["trigger_unmatched"] >= 1, h
    assert h["samples"] == len(frames), "the final HEALTH does not count the frames that went out at the stop"


def test_camera_ptp_require_exits_when_the_camera_has_no_ptp(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 0.5, *SMALL, service_args=["--ptp", "require"])
    assert not s["service_alive"] and s["service_rc"] == 1, s["service_log"]
    assert "--ptp require" in s["service_log"] and "no PTP features" in s["service_log"] and not s["frames"]


@pytest.mark.parametrize("args, words", [
    (["--ptp", "on"], "off, auto or require"),
    (["--ptp-timescale", "utc"], "tai or gps"),
    (["--ptp-poll-ms", "1"], "--ptp-poll-ms"),
])
def test_camera_ptp_rejects_bad_arguments(args, words):
    import subprocess
    from rigsync import paths
    r = subprocess.run([paths.service("rigsync-camera"), *args], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and words in r.stderr, (r.returncode, r.stderr)
