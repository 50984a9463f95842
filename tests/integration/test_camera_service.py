"""Integration: fake GigE Vision cameras (ours and Aravis') -> rigsync-camera -> LCM udpm, in a private netns:
exact pixels, order, times against the fake's truth, packet loss with resend, failures counted, reconnects."""
import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from rigsync import paths

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NETNS = os.path.join(REPO, "tests", "camera", "netns.sh")
SCENARIO = os.path.join(REPO, "tests", "camera", "scenario.py")
PORT = 7730
URL = f"udpm://239.255.76.67:{PORT}?ttl=0"


# the test's sync board is a Python thread tailing the fake's truth file: on a loaded machine its report can come
# later than the service's default 50 ms wait, which a real board on the rig's network does not
BOARD_WAIT = ["--trigger-wait-ms", "300"]


def _netns_works():
    try:
        r = subprocess.run([NETNS, "true"], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def _built():
    try:
        paths.service("rigsync-camera")
    except FileNotFoundError:
        return False
    return os.path.exists(os.path.join(paths.BUILD, "tests", "rs_fake_camera"))


pytestmark = [
    pytest.mark.skipif(not _built(), reason="rigsync-camera or rs_fake_camera not built (aravis-0.8 missing?)"),
    pytest.mark.skipif(not _netns_works(), reason="cannot create a private network namespace (needs root)"),
]


def run(tmp_path, *args, service_args=()):
    out = str(tmp_path / "scenario")
    cmd = [NETNS, sys.executable, SCENARIO, "--out", out, "--url", URL, *map(str, args)]
    if service_args:
        cmd += ["--", *service_args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"scenario failed: {r.stdout}\n{r.stderr}"
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    return s


def last_health(s):
    assert s["health"], "no HEALTH from rigsync-camera"
    return s["health"][-1]


def next_id(i):
    return 1 if i == 65535 else i + 1


def assert_in_order(frames):
    for a, b in zip(frames, frames[1:]):
        assert b["seq"] == a["seq"] + 1, f"seq {a['seq']} -> {b['seq']}"
        assert b["frame_id"] == next_id(a["frame_id"]), f"frame id {a['frame_id']} -> {b['frame_id']}"


def test_camera_frames_arrive_in_order_with_exact_pixels_and_true_times(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 5)
    frames = s["frames"]
    assert s["service_alive"], s["service_log"]
    assert len(frames) >= 18, f"only {len(frames)} frames in 5 s at 5 fps"
    assert all(f["exact"] for f in frames), "a frame's pixels differ from what the fake sent"
    assert all(f["width"] == 2452 and f["height"] == 2056 and f["pixel_format"] == "Mono8" for f in frames)
    assert all(f["size"] == 2452 * 2056 and f["encoding"] == 0 for f in frames)
    assert frames[0]["seq"] == 0
    assert_in_order(frames)
    counters = [f["counter"] for f in frames]
    assert counters == list(range(counters[0], counters[0] + len(counters))), "counters in the pixels skip"
    truth = {r["counter"]: r for r in s["truth"][0]}
    errs_us = []
    for f in frames:
        t = truth[f["counter"]]
        assert f["t_dev"] == t["t_dev"], "t_dev is not the camera timestamp the fake set"
        assert f["frame_id"] == t["frame_id"]
        assert abs(f["exposure_us"] - t["exposure_us"]) < 1
        mid = t["t_start_ns"] + t["exposure_us"] * 500
        errs_us.append((f["t_ns"] - mid) / 1e3)
        assert t["t_start_ns"] + t["exposure_us"] * 1000 <= f["t_host_ns"] <= f["t_rx_ns"], \
            "t_host_ns is not between the end of exposure and the subscriber's reception"
    # the passive sync is causal: until it has seen a quick frame, early frames carry their own delay
    assert max(abs(e) for e in errs_us) < 20000, f"t_ns off the truth by up to {max(map(abs, errs_us)):.0f} us"
    settled = sorted(errs_us[5:])
    print(f"t_ns - true middle of exposure after 1 s: min {settled[0]:.0f} us, median "
          f"{settled[len(settled) // 2]:.0f} us, max {settled[-1]:.0f} us over {len(settled)} frames")
    # settled within 1.5 ms quiet (`make bench` prints it); on a loaded machine a few ms, which still rules out an
    # arrival stamp (a full frame takes tens of ms on the wire) or the exposure's start for its middle
    assert max(abs(e) for e in settled) < 5000, f"t_ns off the truth by up to {max(map(abs, settled)):.0f} us"
    assert abs(settled[len(settled) // 2]) < 500
    h = last_health(s)
    assert h["samples"] == len(frames)
    assert h["dropped"] == 0 and h["extra"]["missing_frames"] == 0


def test_camera_png_encoding_is_lossless(tmp_path, monkeypatch):
    # receive buffers that hold the frames (the appliance's 64 MB): HEALTH says nothing about them
    fake = tmp_path / "sys" / "net" / "core"
    fake.mkdir(parents=True)
    (fake / "rmem_max").write_text("67108864\n")
    monkeypatch.setenv("RIGSYNC_PROC_SYS", str(tmp_path / "sys"))
    s = run(tmp_path, "--fake", "ours", "--fps", 4, "--duration", 2, "--sensor", "640x480",
            service_args=["--encoding", "png"])
    h = last_health(s)
    assert h["extra"]["rx_buffers_short"] == 0 and "RECEIVERS" not in h["status"], h
    frames = s["frames"]
    assert len(frames) >= 5
    assert all(f["encoding"] == 1 for f in frames)
    assert all(f["exact"] for f in frames), "PNG round trip changed pixels"
    assert all(f["size"] < 640 * 480 for f in frames)


def test_camera_says_loudly_when_no_receiver_can_hold_its_frames(tmp_path, monkeypatch):
    # the stock net.core.rmem_max (208 KB) against 300 KB frames: the recorder kept 1 frame of 70 while HEALTH said
    # dropped 0; now HEALTH says the receivers cannot hold them, and the log warns
    fake = tmp_path / "sys" / "net" / "core"
    fake.mkdir(parents=True)
    (fake / "rmem_max").write_text("212992\n")
    monkeypatch.setenv("RIGSYNC_PROC_SYS", str(tmp_path / "sys"))
    s = run(tmp_path, "--fake", "ours", "--fps", 4, "--duration", 2, "--sensor", "640x480")
    h = last_health(s)
    assert h["extra"]["rx_buffers_short"] == 1 and h["extra"]["net_rmem_max"] == 212992, h
    assert h["extra"]["largest_frame_bytes"] == 640 * 480
    assert "RECEIVERS LOSE FRAMES" in h["status"], h["status"]
    assert "no receiver can hold two of them" in s["service_log"], s["service_log"][-2000:]


def test_camera_aravis_fake_frames_exact_and_in_order(tmp_path):
    if not shutil.which("arv-fake-gv-camera-0.8"):
        pytest.skip("arv-fake-gv-camera-0.8 (aravis-tools) not installed")
    s = run(tmp_path, "--fake", "aravis", "--fps", 5, "--duration", 3, service_args=["--roi", "0,0,1024,768"])
    frames = s["frames"]
    assert s["service_alive"], s["service_log"]
    assert len(frames) >= 10
    assert all(f["exact"] for f in frames), "pixels differ from Aravis' diagonal ramp"
    assert all(f["width"] == 1024 and f["height"] == 768 for f in frames)
    assert_in_order(frames)
    # the stock fake has no PTP features: frames are timed by passive sync, as before PTP support
    assert all(f["time_source"] == 0 for f in frames)
    h = last_health(s)
    assert "PTP none on this camera" in h["status"] and h["extra"]["ptp_slave"] == 0, h
    # Aravis' fake stamps its frames with CLOCK_REALTIME (us) when it starts filling them: t_dev is that stamp.
    # Read as a camera, its exposure ends at that instant and the leader leaves once the fill is done, so the
    # middle of exposure is the stamp - exposure / 2, and t_ns may lag it by the fill time and the transport.
    rt_minus_mono = time.clock_gettime_ns(time.CLOCK_REALTIME) - time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    for f in frames[3:]:
        fill_mono = f["t_dev"] - rt_minus_mono
        lag_us = (f["t_ns"] - (fill_mono - f["exposure_us"] * 500)) / 1e3
        assert -1000 < lag_us < 10000, f"t_ns {lag_us:.0f} us from the fake's stamp"


def resend_recovery(s):
    """(frames the camera sent while the service ran, frames published) of a scenario's summary."""
    frames = s["frames"]
    sent = [r for r in s["truth"][0] if frames and frames[0]["counter"] <= r["counter"] <= frames[-1]["counter"]]
    return len(sent), len(frames)


def test_camera_resend_recovers_frames_at_5_per_thousand_lost(tmp_path):
    # 0.5 % of some 3400 packets a full frame: without resends hardly any frame would arrive whole. Quiet, every
    # frame is recovered (`make bench` prints the figure); a loaded machine may answer a resend too late, and the
    # frame is then counted, never published corrupt or silently lost
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 4, "--loss", 5)
    frames = s["frames"]
    h = last_health(s)
    assert s["service_alive"], s["service_log"]
    assert all(f["exact"] for f in frames), "a corrupt frame was published"
    assert [f["seq"] for f in frames] == list(range(len(frames)))
    assert h["extra"]["resent_packets"] > 0, "no packet was resent: was any lost?"
    sent, published = resend_recovery(s)
    assert sent >= 10, f"the camera sent only {sent} frames in 4 s at 5 fps"
    lost = sent - published
    print(f"resend at 0.5 % loss: {published} of {sent} frames recovered, {h['extra']['resent_packets']} packets "
          f"resent, {h['extra']['incomplete_dropped']} counted incomplete, {h['extra']['missing_frames']} missing")
    assert h["extra"]["incomplete_dropped"] + h["extra"]["missing_frames"] >= lost, "a frame was lost uncounted"
    assert published >= 0.5 * sent, f"resend recovered only {published} of {sent} frames"


def test_camera_at_50_per_thousand_lost_counts_failures_and_publishes_nothing_corrupt(tmp_path):
    # ours: resends recover most; every frame the camera sent is published, counted incomplete, or counted missing
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 4, "--loss", 50)
    frames = s["frames"]
    h = last_health(s)
    assert s["service_alive"], s["service_log"]
    assert frames and all(f["exact"] for f in frames), "a corrupt frame was published"
    assert h["extra"]["resent_packets"] > 0
    sent = [r for r in s["truth"][0] if frames[0]["counter"] <= r["counter"] <= frames[-1]["counter"]]
    accounted = len(frames) + h["extra"]["incomplete_dropped"] + h["extra"]["missing_frames"]
    assert accounted >= len(sent), f"{len(sent)} frames sent, only {accounted} published or counted"


def test_camera_without_resend_counts_failed_frames_and_keeps_running(tmp_path):
    # Aravis' own fake (0.8) drops packets on request but ignores resend requests: frames fail
    if not shutil.which("arv-fake-gv-camera-0.8"):
        pytest.skip("arv-fake-gv-camera-0.8 (aravis-tools) not installed")
    s = run(tmp_path, "--fake", "aravis", "--fps", 10, "--duration", 3, "--loss", 50,
            service_args=["--roi", "0,0,256,64"])
    frames = s["frames"]
    h = last_health(s)
    assert s["service_alive"], s["service_log"]
    assert all(f["exact"] for f in frames), "a corrupt frame was published"
    assert h["extra"]["failures"] > 0 and h["extra"]["incomplete_dropped"] > 0, h
    assert h["errors"] >= h["extra"]["incomplete_dropped"]
    assert len(frames) == h["samples"]


def test_camera_reconnects_after_the_camera_is_killed_and_restarted(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 11, "--kill-at", 2, "--down-s", 3,
            "--sensor", "640x480")
    assert s["killed"] and s["restarted"]
    assert s["service_alive"], s["service_log"]
    h = last_health(s)
    assert h["reconnects"] == 1, h
    assert any(not x["connected"] for x in s["health"]), "health never said the camera was gone"
    assert h["connected"]
    before = [f for f in s["frames"] if f["run"] == 0]
    after = [f for f in s["frames"] if f["run"] == 1]
    assert len(before) >= 5 and len(after) >= 10, (len(before), len(after))
    assert all(f["exact"] for f in s["frames"])
    truth = {r["counter"]: r for r in s["truth"][1]}
    # re-learnt: within 2 ms quiet (`make bench`); 20 ms on a loaded machine still rules out the old clock's map
    # (the restarted camera's counter starts again: seconds off)
    for f in after[2:]:
        t = truth[f["counter"]]
        assert f["t_dev"] == t["t_dev"]
        assert abs(f["t_ns"] - (t["t_start_ns"] + t["exposure_us"] * 500)) < 20_000_000, \
            "after the reconnect the camera clock was not re-learnt"
    seqs = [f["seq"] for f in s["frames"]]
    assert seqs == list(range(len(seqs))), "the image sequence must continue across a reconnect"


def test_camera_frames_take_the_trigger_boards_time_and_sequence(tmp_path):
    # the board's report of each exposure start arrives on TRIGGER; frames take its time and sequence
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 3, "--sensor", "640x480", "--triggers",
            service_args=["--exposure-us", "20000", *BOARD_WAIT])
    frames = s["frames"]
    assert len(frames) >= 10
    truth = {r["counter"]: r for r in s["truth"][0]}
    for f in frames[1:]:
        t = truth[f["counter"]]
        assert t["exposure_us"] == 20000 and abs(f["exposure_us"] - 20000) < 1
        assert f["trigger_seq"] == 1000 + f["counter"], "frame matched to the wrong trigger"
        assert f["t_ns"] == t["t_start_ns"] + 10_000_000, "t_ns is not the trigger time + exposure / 2"
    h = last_health(s)
    assert h["extra"]["trigger_matched"] >= len(frames) - 1



def _busy_processes(n):
    """n processes that spin on a CPU each (the load of a rig's box: camera, tag detection, the recorder)."""
    code = "import time\nend = time.monotonic() + 120\nwhile time.monotonic() < end:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def test_camera_frames_keep_their_own_trigger_on_a_busy_machine(tmp_path):
    # issue 13: under load a frame took another trigger's time. Two busy processes per core, and the fake camera
    # and the service stopped for up to 250 ms at a time (frames bunch, reports come late): every frame that takes
    # a trigger must take its own, and the seqs must strictly increase. (tests/camera/test_camera_frames.c has the
    # deterministic reproduction that the time-only match fails)
    busy = _busy_processes(2 * (os.cpu_count() or 2))
    try:
        s = run(tmp_path, "--fake", "ours", "--fps", 10, "--duration", 8, "--sensor", "640x480", "--triggers",
                "--stall-ms", 250, service_args=["--exposure-us", "20000", *BOARD_WAIT])
    finally:
        for p in busy:
            p.kill()
            p.wait()
    frames = s["frames"]
    assert len(frames) >= 20, f"only {len(frames)} frames"
    truth = {r["counter"]: r for r in s["truth"][0]}
    taken = [f for f in frames if f["trigger_seq"] >= 0]
    wrong = [(f["counter"], f["trigger_seq"]) for f in taken if f["trigger_seq"] != 1000 + f["counter"]]
    assert not wrong, f"{len(wrong)} of {len(taken)} frames matched to the wrong trigger (counter, seq): {wrong[:5]}"
    for f in taken:
        assert f["t_ns"] == truth[f["counter"]]["t_start_ns"] + 10_000_000, \
            "t_ns is not the trigger time + exposure / 2"
    seqs = [f["trigger_seq"] for f in taken]
    assert all(b > a for a, b in zip(seqs, seqs[1:])), "trigger seqs do not strictly increase"
    # a frame whose report comes later than its wait, or that the service stalled past, goes without: most do not
    assert len(taken) >= 0.7 * len(frames), f"only {len(taken)} of {len(frames)} frames took a trigger"
    h = last_health(s)
    # (a frame message the subscriber lost under load is still counted by the service)
    assert h["extra"]["trigger_matched"] >= len(taken)

def test_camera_serves_a_rendered_tag_scene_pixel_exact(tmp_path):
    pytest.importorskip("cv2")
    from rigsync.sim import camera as simcam
    pgm = str(tmp_path / "scene.pgm")
    img, _, _, _ = simcam.render_tag_scene(pgm, seed=3)
    assert img.shape == (2056, 2452)
    s = run(tmp_path, "--fake", "ours", "--fps", 4, "--duration", 2, "--scene", pgm)
    frames = s["frames"]
    assert len(frames) >= 5
    assert all(f["exact"] for f in frames), "the tag scene did not arrive pixel-exact"
    assert all(f["width"] == 2452 and f["height"] == 2056 for f in frames)


def test_camera_serves_the_scene_cropped_to_its_region_of_interest_pixel_exact(tmp_path):
    pytest.importorskip("cv2")
    from rigsync.sim import camera as simcam
    pgm = str(tmp_path / "scene.pgm")
    simcam.render_tag_scene(pgm, seed=4)
    s = run(tmp_path, "--fake", "ours", "--fps", 4, "--duration", 2, "--scene", pgm, "--scene-offset", "320,96",
            service_args=("--roi", "320,96,1600,1200"))
    frames = s["frames"]
    assert len(frames) >= 5
    assert all(f["width"] == 1600 and f["height"] == 1200 for f in frames)
    assert all(f["exact"] for f in frames), "the scene's region did not arrive pixel-exact"


def test_camera_times_from_the_latched_counter_have_no_transport_delay(tmp_path):
    # our fake offers GevTimestampControlLatch/GevTimestampValue like the Manta: the service latches the counter
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 4, "--latch")
    frames = s["frames"]
    assert len(frames) >= 15 and all(f["exact"] for f in frames)
    h = last_health(s)
    assert h["extra"]["timestamp_latches"] >= 10 and "timestamp latch" in h["status"]
    truth = {r["counter"]: r for r in s["truth"][0]}
    errs_us = sorted((f["t_ns"] - (truth[f["counter"]]["t_start_ns"] + truth[f["counter"]]["exposure_us"] * 500)) / 1e3
                     for f in frames)
    print(f"latched clock: t_ns - true middle of exposure: min {errs_us[0]:.0f} us, median "
          f"{errs_us[len(errs_us) // 2]:.0f} us, max {errs_us[-1]:.0f} us over {len(errs_us)} frames")
    assert max(abs(e) for e in errs_us) < 500, errs_us
    assert abs(errs_us[len(errs_us) // 2]) < 100, errs_us


@pytest.mark.parametrize("args, words", [
    (["--roi", "1,2,3"], "--roi"),
    (["--fps", "5", "--trigger", "Line1"], "not both"),
    (["--encoding", "jpeg"], "raw or png"),
    (["--exposure-us", "-3"], "--exposure-us"),
    (["--bogus"], "unknown"),
])
def test_camera_rejects_bad_arguments_with_a_clear_error(args, words):
    r = subprocess.run([paths.service("rigsync-camera"), *args], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and words in r.stderr, (r.returncode, r.stderr)


def test_camera_exits_with_a_clear_error_when_the_camera_lacks_the_trigger_line(tmp_path):
    s = run(tmp_path, "--fake", "ours", "--fps", 5, "--duration", 0.5, "--sensor", "640x480", "--no-fps",
            service_args=["--trigger", "Line1"])
    assert not s["service_alive"] and s["service_rc"] == 1, s["service_log"]
    assert "--trigger" in s["service_log"] and not s["frames"]
