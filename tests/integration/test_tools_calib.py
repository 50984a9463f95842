"""Calibrations on simulated logs with known parameters: IMU multi-position, Allan deviation, camera-IMU."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

import rigsync
from rigsync.calib import imu as cimu
from rigsync.logwrite import write_events

import conftest_tools as ct

G = 9.80665
REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def _cli(argv):
    """The rigsync command line in this process (stdout and stderr captured): no interpreter start per run."""
    import contextlib
    import io
    import types

    from rigsync import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(argv)
    return types.SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def _fib_sphere(n):
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    th = math.pi * (1 + 5 ** 0.5) * k
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def make_multiposition_log(path, seed=2, poses=18, still_s=8.0, move_s=2.0, rate_hz=200.0, accel_noise=0.01,
                           gyro_noise=0.002):
    rng = np.random.default_rng(seed)
    b = np.array([0.0200, -0.0150, 0.0300])                  # m/s^2 (about 2, 1.5, 3 mg)
    s = np.array([500e-6, -300e-6, 800e-6])
    gam = np.radians([0.05, -0.03, 0.08])
    bg = np.array([2e-4, -3e-4, 1.5e-4])                     # rad/s
    T = cimu._misalignment(gam)
    inv = np.linalg.inv(T @ np.diag(1 + s))
    acc, gyr = [], []
    n_still, n_move = int(still_s * rate_hz), int(move_s * rate_hz)
    for k, u in enumerate(_fib_sphere(poses)):
        a_true = G * u
        acc.append((inv @ a_true) + b + rng.normal(0, accel_noise, (n_still, 3)))
        gyr.append(bg + rng.normal(0, gyro_noise, (n_still, 3)))
        ph = np.linspace(0, math.pi, n_move)[:, None]
        acc.append(G * u + 3.0 * np.sin(ph) * rng.normal(size=3))
        gyr.append(0.8 * np.sin(ph) * rng.normal(size=3))
    acc, gyr = np.concatenate(acc), np.concatenate(gyr)
    t = 2_000_000_000 + np.arange(len(acc)) * int(1e9 / rate_hz)
    ct.write_fast_log(path, "IMU", rigsync.imu_t, ct.imu_columns(t, gyr, acc), t)
    return {"b": b, "s": s, "gam": gam, "bg": bg, "poses": poses}


def test_calibrate_imu_recovers_bias_scale_misalignment(tmp_path):
    log = str(tmp_path / "multipos.lcm")
    tr = make_multiposition_log(log)
    out = str(tmp_path / "imu_calib.yaml")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "calibrate", "imu", log, "-o", out, "--gravity", str(G)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = yaml.safe_load(open(out))
    assert res["poses"] == tr["poses"]
    bias_err_mg = np.abs(np.array(res["accel_bias_m_s2"]) - tr["b"]) / G * 1e3
    assert bias_err_mg.max() < 0.1, bias_err_mg                     # accel bias within 0.1 mg
    assert np.abs(np.array(res["accel_scale_ppm"]) - tr["s"] * 1e6).max() < 100
    mis = res["accel_misalignment_rad"]
    mis_err_deg = np.degrees(np.abs(np.array([mis["yz"], mis["zy"], mis["zx"]]) - tr["gam"]))
    assert mis_err_deg.max() < 0.01, mis_err_deg                    # misalignment within 0.01 deg
    assert np.abs(np.array(res["gyro_bias_rad_s"]) - tr["bg"]).max() < 2e-5
    assert res["residual_rms_m_s2"] < 1e-3


def test_calibrate_imu_needs_enough_poses(tmp_path):
    log = str(tmp_path / "few.lcm")
    make_multiposition_log(log, poses=6)
    t, g, a = cimu.read_imu(log)
    with pytest.raises(ValueError, match="static poses"):
        cimu.calibrate(t, g, a)


def test_allan_warns_that_a_short_record_gives_no_bias_instability(tmp_path):
    rng = np.random.default_rng(5)
    n, dt = 4000, 0.005                                         # 20 s at 200 Hz, as in the demo's log
    t = 1_000_000_000 + np.arange(n) * 5_000_000
    gyro = rng.normal(size=(n, 3)) * 1e-3
    acc = rng.normal(size=(n, 3)) * 1e-3 + np.array([0, 0, G])
    log = str(tmp_path / "short.lcm")
    ct.write_fast_log(log, "IMU", rigsync.imu_t, ct.imu_columns(t, gyro, acc, dt_s=dt), t)
    pre = str(tmp_path / "allan")
    r = _cli(["allan", log, "-o", pre])
    assert r.returncode == 0, r.stderr
    assert "WARNING: the record is 20 s" in r.stderr and "upper bound" in r.stderr, r.stderr
    det = yaml.safe_load(open(pre + ".yaml"))
    assert det["axes"]["gyro_x"]["bias_at_curve_end"] is True and det["warnings"]
    assert "WARNING" in open(pre + ".noise.yaml").read()


def test_allan_reads_random_walks_off_simulated_noise(tmp_path):
    rng = np.random.default_rng(4)
    rate_hz, dur_s = 100.0, 1200.0
    n = int(rate_hz * dur_s)
    dt = 1 / rate_hz
    arw = np.array([0.4, 0.3, 0.5])                     # deg/sqrt(h)
    n_gyro = np.radians(arw) / 60                       # rad/sqrt(s)
    k_gyro = 3 * n_gyro / 20                            # crossover near 20 s
    vrw = np.array([0.05, 0.06, 0.04])                  # m/s/sqrt(h)
    n_acc = vrw / 60
    gyro = rng.normal(size=(n, 3)) * n_gyro / math.sqrt(dt)
    gyro += np.cumsum(rng.normal(size=(n, 3)), 0) * k_gyro * math.sqrt(dt)
    acc = rng.normal(size=(n, 3)) * n_acc / math.sqrt(dt) + np.array([0, 0, G])
    t = 1_000_000_000 + np.arange(n) * int(1e9 * dt)
    log = str(tmp_path / "static.lcm")
    ct.write_fast_log(log, "IMU", rigsync.imu_t, ct.imu_columns(t, gyro, acc, dt_s=dt), t)
    pre = str(tmp_path / "allan")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "allan", log, "-o", pre],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    det = yaml.safe_load(open(pre + ".yaml"))
    for k, ax in enumerate("xyz"):
        g = det["axes"][f"gyro_{ax}"]
        assert abs(g["arw_deg_sqrt_h"] / arw[k] - 1) < 0.05, (ax, g["arw_deg_sqrt_h"])
        assert abs(g["rate_random_walk"] / k_gyro[k] - 1) < 0.35, (ax, g["rate_random_walk"], k_gyro[k])
        assert 5 < g["bias_tau_s"] < 60
        a = det["axes"][f"accel_{ax}"]
        assert abs(a["vrw_m_s_sqrt_h"] / vrw[k] - 1) < 0.05, (ax, a["vrw_m_s_sqrt_h"])
    noise = yaml.safe_load(open(pre + ".noise.yaml"))
    assert set(noise) == {"imu"}
    assert abs(noise["imu"]["arw_deg_sqrt_h"] / 0.5 - 1) < 0.05 and noise["imu"]["rate_hz"] == 100.0
    with open(pre + ".png", "rb") as f:
        assert f.read(4) == b"\x89PNG"


def make_cam_imu_log(path, seed=6, dur_s=60.0, t_off_s=0.0073, cam_hz=20.0, cam_noise_deg=0.03,
                     lever=(0.12, -0.05, 0.08), rate_scale=1.0, cam_noise_m=0.001):
    """A rig turning (rates rate_scale x about 1 rad/s on every axis) and swaying (5-10 cm) in front of a tag:
    the IMU's gyro and specific force (bias, scale, noise, gravity along an arbitrary tag-frame direction) and the
    camera's tag poses (rotation and position noise), the camera lever_arm m from the IMU in the IMU frame."""
    from rigsync.calib import camimu as cc
    rng = np.random.default_rng(seed)
    q_cb = cc.q_from_rotvec(np.array([1.2, -0.5, 0.3]))
    bias = np.array([0.010, -0.020, 0.005])
    scale = np.array([1000e-6, -2000e-6, 500e-6])
    amp, freq, ph = np.array([1.0, 0.8, 1.2]) * rate_scale, np.array([0.31, 0.53, 0.77]), rng.uniform(0, 6, 3)
    lever = np.asarray(lever, np.float64)
    g_w = 9.80665 * np.array([0.3, -0.9, 0.3]) / np.linalg.norm([0.3, -0.9, 0.3])     # gravity in the tag frame
    ba = np.array([0.04, -0.03, 0.02])
    tamp, tfreq = np.array([0.08, 0.05, 0.10]), np.array([0.23, 0.41, 0.17])

    def omega(t):
        return amp * np.sin(2 * math.pi * freq * t[:, None] + ph) + \
            0.3 * rate_scale * np.sin(2 * math.pi * 1.3 * t[:, None])

    def pos(t):                              # the IMU's position in the tag frame, and its acceleration
        w = 2 * math.pi * tfreq
        return (np.array([0.1, -0.2, -2.0]) + tamp * np.sin(w * t[:, None]),
                -tamp * w ** 2 * np.sin(w * t[:, None]))

    # the true attitude, integrated finely (IMU time base, seconds from the start)
    fine_dt = 1e-4
    tf = np.arange(0, dur_s + 1, fine_dt)
    q = cc.q_from_rotvec(omega(tf + fine_dt / 2) * fine_dt)
    q = np.concatenate([[[1.0, 0, 0, 0]], q[:-1]])
    d = 1
    while d < len(q):                       # prefix product q_0 q_1 ... q_i (a scan: log2(n) vector steps)
        q[d:] = cc.qmul(q[:-d], q[d:])
        d *= 2
    t0 = 3_000_000_000
    ti = np.arange(0.2, dur_s, 0.005)
    gyro = (1 + scale) * omega(ti) + bias + rng.normal(0, 0.002, (len(ti), 3))
    qi = q[np.round(ti / fine_dt).astype(np.int64)]
    qi /= np.linalg.norm(qi, axis=1)[:, None]
    f = cc.rotate(cc.qconj(qi), pos(ti)[1] - g_w) + ba + rng.normal(0, 0.02, (len(ti), 3))     # specific force
    t_imu = t0 + np.round(ti * 1e9).astype(np.int64)
    ct.write_fast_log(path, "IMU", rigsync.imu_t, ct.imu_columns(t_imu, gyro, f), t_imu)
    # camera frames stamped on the camera's clock: the physical instant is t_cam + t_off on the IMU's
    events = []
    tcam = np.arange(1.0, dur_s - 1.0, 1 / cam_hz)
    for k, tc in enumerate(tcam):
        i = int(round((tc + t_off_s) / fine_dt))
        q_wb = q[i] / np.linalg.norm(q[i])
        q_ct = cc.qmul(q_cb, cc.qconj(q_wb))
        p_cam = pos(np.array([tc + t_off_s]))[0][0] + cc.rotate(q_wb, lever)      # camera centre, tag frame
        p_tag_in_cam = -cc.rotate(q_ct, p_cam) + rng.normal(0, cam_noise_m, 3)
        q_ct = cc.qmul(q_ct, cc.q_from_rotvec(np.radians(rng.normal(0, cam_noise_deg, 3))))
        m = rigsync.tag_detections_t()
        m.header.t_ns = int(t0 + round(tc * 1e9))
        m.header.seq = k
        m.family = "tag36h11"
        d = rigsync.tag_detection_t()
        d.id, d.has_pose = 4, True
        d.q_cam_from_tag = q_ct.tolist()
        d.p_tag_in_cam_m = p_tag_in_cam.tolist()
        m.detections = [d]
        m.ndetections = 1
        events.append((int(tc * 1e6) * 1000, "TAGS", m.encode()))
    write_events(path, events, sort=False, append=True)
    return {"q_cb": q_cb, "bias": bias, "scale": scale, "t_off": t_off_s, "lever": lever, "accel_bias": ba}


def test_calibrate_cam_imu_recovers_rotation_time_offset_and_gyro(tmp_path):
    from rigsync.calib import camimu as cc
    log = str(tmp_path / "camimu.lcm")
    tr = make_cam_imu_log(log)
    out = str(tmp_path / "camimu.yaml")
    rig = os.path.join(REPO, "estimator", "rig.example.yaml")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "calibrate", "cam-imu", log, "-o", out, "--rig", rig,
                        "--image-channel", "CAMERA"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = yaml.safe_load(open(out))
    assert abs(res["t_offset_s"] - tr["t_off"]) < 0.2e-3, res["t_offset_s"]          # within 0.2 ms
    dq = cc.qmul(cc.qconj(tr["q_cb"]), np.array(res["q_cam_from_imu"]))
    assert np.degrees(np.linalg.norm(cc.rotvec_from_q(dq))) < 0.05
    assert np.abs(np.array(res["gyro_bias_rad_s"]) - tr["bias"]).max() < 5e-4
    assert np.abs(np.array(res["gyro_scale_ppm"]) - tr["scale"] * 1e6).max() < 1000
    kal = yaml.safe_load(open(str(tmp_path / "camimu.kalibr-camchain-imucam.yaml")))
    assert abs(kal["cam0"]["timeshift_cam_imu"] - tr["t_off"]) < 0.2e-3
    assert np.allclose(np.array(kal["cam0"]["T_cam_imu"])[:3, :3], np.array(res["R_cam_from_imu"]))
    # what Kalibr's camchain reader (kalibr_common.ConfigReader.CameraParameters) requires of cam0
    c = kal["cam0"]
    assert c["camera_model"] == "pinhole" and c["intrinsics"] == [2400.0, 2400.0, 1226.0, 1028.0]
    assert c["distortion_model"] == "radtan" and c["distortion_coeffs"] == [0.0] * 4
    assert c["resolution"] == [2452, 2056] and c["rostopic"] == "/rigsync/CAMERA"
    T = np.array(c["T_cam_imu"])
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    # the lever arm (camera centre in the IMU frame) is solved from the camera's trajectory and the IMU's
    # specific force: within 5 mm of the simulated 12/-5/8 cm and within 3 of its stated sigmas, in T_cam_imu
    lev = res["lever_arm"]
    err = np.array(lev["p_cam_in_imu_m"]) - tr["lever"]
    assert lev["solved"] and np.abs(err).max() < 0.005, (err, lev)
    assert np.all(np.abs(err) < 3 * np.array(lev["sigma_m"])), (err, lev["sigma_m"])
    assert np.allclose(-T[:3, :3].T @ T[:3, 3], lev["p_cam_in_imu_m"]) and "translation fitted" in c["note"]
    assert "lever arm p_cam_in_imu" in r.stdout
    # without intrinsics the camchain is not written, and the reason is given
    r = _cli(["calibrate", "cam-imu", log, "-o", str(tmp_path / "b.yaml"), "--image-channel", "CAMERA"])
    assert r.returncode == 0 and "Kalibr camchain not written" in r.stderr and "--rig" in r.stderr, r.stderr
    assert not os.path.exists(str(tmp_path / "b.kalibr-camchain-imucam.yaml"))


def test_calibrate_cam_imu_says_when_the_motion_does_not_excite_the_lever_arm(tmp_path):
    """Rates of 0.05 rad/s: rotation and time offset still fit, the lever arm does not (its sigma over 1 cm, and
    it covers the error): the user is told what motion it needs, and the camchain keeps the rig's translation,
    saying so."""
    log = str(tmp_path / "slowturn.lcm")
    tr = make_cam_imu_log(log, dur_s=40.0, rate_scale=0.05)
    out = str(tmp_path / "s.yaml")
    r = _cli(["calibrate", "cam-imu", log, "-o", out, "--rig", os.path.join(REPO, "estimator", "rig.example.yaml"),
              "--image-channel", "CAMERA"])
    assert r.returncode == 0, r.stderr
    assert "lever arm not solved: the motion does not excite the lever arm" in r.stderr, r.stderr
    assert "rotating the rig" in r.stderr
    lev = yaml.safe_load(open(out))["lever_arm"]
    assert not lev["solved"] and max(lev["sigma_m"]) > 0.01
    assert np.all(np.abs(np.array(lev["p_cam_in_imu_m"]) - tr["lever"]) < 3 * np.array(lev["sigma_m"]))
    c = yaml.safe_load(open(str(tmp_path / "s.kalibr-camchain-imucam.yaml")))["cam0"]
    T = np.array(c["T_cam_imu"])
    assert np.allclose(-T[:3, :3].T @ T[:3, 3], [0.10, 0.0, 0.05])          # the rig's camera centre in the IMU
    assert "translation from the camera entry, not fitted (the motion does not excite" in c["note"]


def test_calibrate_cam_imu_says_what_the_log_needs(tmp_path):
    log = str(tmp_path / "slow.lcm")
    make_cam_imu_log(log, cam_hz=1.0, dur_s=25.0)
    r = _cli(["calibrate", "cam-imu", log])
    assert r.returncode != 0
    assert "less than 0.2 s apart" in r.stderr and "5 Hz or more" in r.stderr and "rotating" in r.stderr, r.stderr


def test_calibrate_latency_finds_the_imu_delivery_floor_against_the_ins_and_feeds_the_service(tmp_path):
    """The IMU's t_ns 150 us late (a floor passive sync cannot see) while the rig is rocked: the latency comes out
    within its stated uncertainty, goes into the service's configuration and shows in its HEALTH and t_sigma_ns;
    a still rig is refused with the motion it needs."""
    import shlex
    import time

    from rigsync import paths
    from rigsync.sim import logsim
    from rigtest import Collector, lcm_url, python_module, start, stop, wait_path
    log = str(tmp_path / "rock.lcm")
    logsim.simulate(log, scenario="rock", duration_s=30.0, seed=4, ins_rate_hz=100.0, imu_latency_us=150.0,
                    imu_jitter_us=20.0, truth=False)
    env = tmp_path / "rigsync.default"
    env.write_text("# site settings\nRIGSYNC_PPS_EDGE=gpiod:gpiochip0:18\nRIGSYNC_DMU11_LATENCY=\n")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "calibrate", "latency", log, "--write-config", str(env)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    res = yaml.safe_load(open(log + ".latency.yaml"))
    print(r.stdout)
    assert abs(res["latency_us"] - 150.0) <= 3 * res["sigma_us"], res
    assert res["absolute"] and "warning" not in r.stderr, r.stderr
    assert 1.0 < res["sigma_us"] < 20.0, res
    lines = env.read_text().splitlines()
    assert lines[0] == "# site settings" and "RIGSYNC_PPS_EDGE=gpiod:gpiochip0:18" in lines
    cfg = [x for x in lines if x.startswith("RIGSYNC_DMU11_LATENCY=")]
    assert len(cfg) == 1, lines
    # as systemd reads it: the quotes go, $RIGSYNC_DMU11_LATENCY splits at white space
    args = shlex.split(cfg[0].split("=", 1)[1])[0].split()
    assert args[0] == "--latency-us" and abs(float(args[1]) - res["latency_us"]) < 0.1
    assert args[2] == "--latency-sigma-us"
    # the service with it: HEALTH says calibrated, t_sigma_ns carries the calibration's sigma (not 150 us)
    url = lcm_url(7776)
    col = Collector(url, {"HEALTH": rigsync.health_t, "IMU": rigsync.imu_t})
    link = str(tmp_path / "dmu11")
    sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--duration", "3.5", "--delay", "none"),
                log=str(tmp_path / "sim.log"))
    svc = None
    try:
        assert wait_path(link)
        svc = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", url, *args],
                    log=str(tmp_path / "svc.log"), preload_shim=True)
        sim.wait(timeout=30)
        time.sleep(0.3)
        assert stop(svc) == 0
    finally:
        stop(sim)
        if svc:
            stop(svc)
        col.close()
    h = [m for m in col.get("HEALTH") if m.service == "rigsync-dmu11"][-1]
    x = dict(zip(h.extra_names, h.extra_values))
    assert x["latency_calibrated"] == 1 and x["latency_ns"] == round(float(args[1]) * 1000), x
    assert x["latency_sigma_ns"] == round(float(args[3]) * 1000), x
    # once the envelope has formed (its first 2 s state the spread of the delays)
    imu = col.get("IMU")
    late = sorted(m.header.t_sigma_ns for m in imu if m.header.t_host_ns > imu[0].header.t_host_ns + 2_500_000_000)
    assert late, len(imu)
    sig = late[len(late) // 2]
    assert float(args[3]) * 1000 <= sig < 100_000, sig
    # a still rig: refused, saying which motion is needed
    still = str(tmp_path / "still.lcm")
    logsim.simulate(still, scenario="static", duration_s=10.0, seed=4, ins_rate_hz=100.0, truth=False)
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "calibrate", "latency", still],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "hardly rotated" in r.stderr and "rock or turn it" in r.stderr, r.stderr
