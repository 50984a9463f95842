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

import conftest_tools as ct

G = 9.80665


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


def test_allan_reads_random_walks_off_simulated_noise(tmp_path):
    from rigsync.calib import allan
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
