"""The moving rig of `rigsync sim` (make demo): one motion drives every simulator, its truth is in the log (TRUTH).

One sim run for the module (a hand-held walk, the faster preset, so a short run covers more than 20 m), then: the
path, the INS against TRUTH at its mounting point, the IMU's increments alone against TRUTH's motion, the camera's
frames (new views of a moving rig) and every detected tag against its projection from the true camera pose.
"""
import math
import subprocess
import sys

import numpy as np
import pytest

from rigsync import netns

PORT = 7795
DURATION_S = 26          # the walk covers 21.9 m by then


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    why = netns.available()
    if why:
        pytest.skip(f"the camera part needs a private network namespace: {why}")
    out = tmp_path_factory.mktemp("demo") / "rig"
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", str(DURATION_S), "--motion", "walk",
                        "--out", str(out), "--lcm", f"udpm://239.255.76.67:{PORT}?ttl=0"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    from rigsync.sim import scoring
    msgs = scoring.read_log(str(out / "rig.lcm"))
    return {"out": out, "stdout": r.stdout, "msgs": msgs, "truth": scoring.Truth(msgs["TRUTH"]),
            "rig": str(out / "rig.yaml")}


def test_truth_is_in_the_log_on_gps_time_and_its_path_is_longer_than_20_m(walk):
    tr = walk["truth"]
    assert len(tr) > 190 * DURATION_S
    assert all(m.header.sync == 1 for m in walk["msgs"]["TRUTH"]), "TRUTH not on GPS time"
    # at the DMU-11's sample instants (5 ms, its clock 35 ppm off; GPS time 30 ppm off the host's)
    assert np.all(np.diff(tr.t_ns) > 0) and abs(np.median(np.diff(tr.t_ns)) - 5_000_000) < 1000
    path = float(np.linalg.norm(np.diff(tr.p, axis=0), axis=1).sum())
    assert path > 20.0, path
    # the camera's outages are in the truth too, and the summary reports the pose against it with its plots
    assert len(tr.intervals_out_of_view()) >= 1
    s = walk["stdout"]
    assert "POSE vs TRUTH:" in s and "INS vs TRUTH" in s and "outage 1" in s, s[-3000:]
    for name in ("demo-top.png", "demo-error.png", "demo-attitude.png"):
        assert (walk["out"] / name).stat().st_size > 10_000
    assert not (walk["out"] / "views").exists(), "the rendered views were left behind"


def test_inspect_lists_the_truth_channel(walk):
    from rigsync.commands import inspect
    st = inspect.analyse(str(walk["out"] / "rig.lcm"))
    assert st["channels"]["TRUTH"]["type"] == "truth_t" and st["channels"]["TRUTH"]["count"] == len(walk["truth"])


def test_ins_agrees_with_truth_at_its_mounting_point_within_its_simulated_error(walk):
    from rigsync.sim import motion, scoring
    res = scoring.score(walk["msgs"], walk["rig"])["ins"]
    keep = walk["truth"].dense(res["t_ns"])        # (TRUTH dropped by the loaded bus: no straight line across)
    res = {k: (v[keep] if isinstance(v, np.ndarray) and len(v) == len(keep) else v) for k, v in res.items()}
    assert len(res["t_ns"]) > 7 * DURATION_S
    # the INS's own errors (motion.INS_*) are at most 0.008 m horizontal, 0.015 m vertical, 0.02 deg heading
    # (1 sigma); its timestamps add ~1 cm at 1.2 m/s per 10 ms. A missing lever arm (0.2 m) or a lag fails this.
    e = res["e"]
    # and its timestamps' stated uncertainty (t_sigma_ns) times the motion: the walk turns at up to 20 deg/s
    tr = walk["truth"]
    ins = {m.header.t_ns: m for m in walk["msgs"]["INS"]}
    t_sig = np.array([ins[t].header.t_sigma_ns for t in res["t_ns"]]) * 1e-9
    i = np.clip(np.searchsorted(tr.t_ns, res["t_ns"]), 1, len(tr) - 1)
    speed = np.linalg.norm(tr.v[i], axis=1)
    yaw_rate = np.degrees(np.maximum(np.abs(tr.w[i, 2]), np.abs(tr.w[i - 1, 2])))
    bound_h = 4 * math.hypot(motion.INS_POS_SIGMA_M[0], motion.INS_POS_SIGMA_M[1]) + 0.01 + 4 * t_sig * speed
    eh = np.linalg.norm(e[:, :2], axis=1)
    assert np.all(eh < bound_h), (eh.max(), (eh / bound_h).max())
    assert np.max(np.abs(e[:, 2])) < 4 * motion.INS_POS_SIGMA_M[2] + 0.01
    dh = np.abs(res["heading_err_deg"])
    bound_hdg = 4 * motion.INS_ATT_SIGMA_DEG[2] + 0.01 + 4 * t_sig * yaw_rate
    assert np.all(dh < bound_hdg), (dh.max(), (dh / bound_hdg).max())


def _strapdown(imu, R, v, p, g):
    """Integrates the IMU's increments alone (first order, Earth rate and Coriolis left out: < 1e-4 over 1 s)."""
    from rigsync.sim.logsim import rotvec_to_matrix
    for prev, m in zip(imu, imu[1:]):
        dt = (m.header.t_ns - prev.header.t_ns) / 1e9
        dR = rotvec_to_matrix(np.array([m.dtheta_rad]))[0]
        R_mid = R @ rotvec_to_matrix(np.array([m.dtheta_rad]) / 2)[0]
        v_new = v + R_mid @ np.array(m.dvel_m_s) + g * dt
        p = p + 0.5 * (v + v_new) * dt
        v, R = v_new, R @ dR
    return R, v, p


def test_imu_increments_integrated_alone_over_1_s_follow_truths_motion(walk):
    from rigsync.sim import imu_model, scoring
    tr = walk["truth"]
    imu = sorted((m for m in walk["msgs"]["IMU"] if m.header.sync == 1 and tr.covers(m.header.t_ns)),
                 key=lambda m: m.header.t_ns)
    t = np.array([m.header.t_ns for m in imu], np.int64)
    g = np.array([0.0, 0.0, -imu_model.normal_gravity(45.0, 201.4)])
    seq = np.array([m.header.seq for m in imu], np.int64)
    # windows in motion with every sample recorded (a message the loaded bus dropped is a lost increment)
    moving, k = [], 0
    while k < len(imu) - 201:
        if (tr.moving[min(len(tr) - 1, np.searchsorted(tr.t_ns, t[k]))] and seq[k + 200] - seq[k] == 200
                and tr.dense([t[k], t[k + 200]]).all()):
            moving.append(k)
            k += 400
        else:
            k += 10
    gaps = int(np.sum(np.diff(seq) != 1))
    assert len(moving) >= 3, f"{len(moving)} whole 1 s windows in motion (IMU sequence gaps: {gaps})"
    for k in moving:
        win = imu[k:k + 201]
        p0, v0, R0 = tr.at([t[k]])
        R, v, p = _strapdown(win, R0[0], v0[0], p0[0], g)
        p1, v1, R1 = tr.at([t[k + 200]])
        att = scoring.rot_angle_deg(R1, R[None])[0]
        moved = np.linalg.norm(p1[0] - p0[0])
        # DMU-11-class errors over 1 s: gyro bias ~0.03 deg, accel bias ~0.01 m/s; a wrong axis or sign, a missing
        # gravity or a lost rotation is metres per second
        assert att < 0.2, (k, att)
        assert np.linalg.norm(v - v1[0]) < 0.05, (k, v, v1[0])
        assert np.linalg.norm(p - p1[0]) < 0.03 + 0.02 * moved, (k, p, p1[0])


def _frames(log, t_from_ns, t_to_ns, n):
    """Up to n CAMERA frames (t_ns, pixels) with t_ns in [t_from_ns, t_to_ns]."""
    import lcm

    import rigsync
    from rigsync.sim import camera as simcam
    from rigsync.sim.rig import _image_head
    out = []
    for ev in lcm.EventLog(log, "r"):
        if ev.channel == "CAMERA" and t_from_ns <= _image_head(rigsync, ev.data).header.t_ns <= t_to_ns:
            m = rigsync.image_t.decode(ev.data)
            out.append((m.header.t_ns, simcam.frame_pixels(m)))
            if len(out) == n:
                break
    return out


def test_consecutive_camera_frames_are_new_views_of_the_moving_rig(walk):
    import cv2
    tr = walk["truth"]
    t_moving = int(tr.t_ns[np.argmax(tr.moving)])
    frames = _frames(str(walk["out"] / "rig.lcm"), t_moving, int(tr.t_ns[-1]), 10)
    assert len(frames) >= 5
    # a frame the renderer could not serve in time is blank (counted by the fake, said in the summary), never a view
    # of another instant; on a machine at its usual load there are none
    served = [(t, x) for t, x in frames if float(np.std(x[1:])) > 1.0]
    assert len(served) >= len(frames) - 2, f"{len(frames) - len(served)} of {len(frames)} frames blank"
    compared = 0
    for (ta, a), (tb, b) in zip(served, served[1:]):
        assert tb > ta
        small = [cv2.resize(x.astype(np.float32), (x.shape[1] // 16, x.shape[0] // 16), interpolation=cv2.INTER_AREA)
                 for x in (a, b)]
        i = min(len(tr) - 1, int(np.searchsorted(tr.t_ns, tb)))
        # noise averages out over 16 x 16 pixels (< 1 grey level); tags that moved differ by far more
        if tr.in_view[i] and tr.moving[i]:
            assert np.max(np.abs(small[0] - small[1])) > 20, (ta, tb)
            compared += 1
    assert compared >= 3


def test_every_frames_tags_match_their_projection_from_the_true_camera_pose(walk):
    from rigsync.sim import camera as simcam
    from rigsync.sim import tagscene as ts
    tr = walk["truth"]
    sc = ts.load_rig(walk["rig"])
    tags = {t.id: t for t in sc.tags}
    # each frame's true mid-exposure (the fake's truth, by the camera's tick count the frame carries): the pose the
    # view was rendered from (the frame's t_ns carries the camera's timestamp error, 0.8 px per ms at 20 deg/s)
    rows = simcam.read_truth(str(walk["out"] / "camera-truth.csv"))
    mid = {r["t_dev"]: simcam.truth_mid_exposure_ns(r) for r in rows}
    errs, grazing, frames = [], [], 0
    for d in walk["msgs"]["TAGS"]:
        if not d.ndetections or d.header.t_dev not in mid or not tr.dense([d.header.t_ns])[0]:
            continue      # (where the bus dropped TRUTH messages, interpolating it would bridge the hand's sway)
        frames += 1
        p, _, R = tr.at_host([mid[d.header.t_dev]])
        R_cam, p_cam = R[0] @ sc.R_body_from_cam, p[0] + R[0] @ sc.p_cam_in_body_m
        for det in d.detections:
            tag = tags[det.id]
            uv, _ = ts.project(sc.camera, R_cam, p_cam, tag.corners_site())
            e = float(np.max(np.linalg.norm(uv - np.array(det.corners_px), axis=1)))
            v = p_cam - tag.p_site_m
            off_normal = math.degrees(math.acos(np.dot(tag.R_site_from_tag[:, 2], v) / np.linalg.norm(v)))
            # seen nearly edge-on the detector's corners lose accuracy (foreshortened edges): those apart
            (grazing if off_normal > 75 else errs).append(e)
    assert frames >= 8 and len(errs) > 4 * frames // 2
    assert max(errs) < 1.0, sorted(errs)[-5:]
    assert not grazing or max(grazing) < 3.0, sorted(grazing)[-5:]


def test_evo_ape_on_the_tum_export_gives_the_summarys_rms(walk, tmp_path):
    """`rigsync export -f tum` writes TRUTH as the reference; evo's APE (translation, not aligned, stamps matched
    within 10 ms) on it equals the RMS the sim's summary prints (TRUTH is at every IMU sample's instant)."""
    import re

    from evo.core import metrics, sync
    from evo.tools import file_interface
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "export", str(walk["out"] / "rig.lcm"), "-o",
                        str(tmp_path / "x"), "-f", "tum", "--channel", "TRUTH", "--channel", "POSE"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "x" / "tum" / "TRUTH.txt"))
    est = file_interface.read_tum_trajectory_file(str(tmp_path / "x" / "tum" / "POSE.txt"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rmse_cm = ape.get_statistic(metrics.StatisticsType.rmse) * 100
    summary_cm = float(re.search(r"POSE vs TRUTH: \d+ fused poses .*position error RMS ([\d.]+) cm",
                                 walk["stdout"]).group(1))
    assert abs(rmse_cm - summary_cm) <= 0.006 + 0.01 * summary_cm, (rmse_cm, summary_cm)   # the print's rounding
