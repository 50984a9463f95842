"""IMU multi-position calibration: accel bias, scale, misalignment and gyro bias from still poses it finds."""
from __future__ import annotations

import math

import numpy as np

from .lm import levenberg_marquardt

EARTH_RATE_RAD_S = 7.292115e-5
G_STANDARD_M_S2 = 9.80665


def normal_gravity_m_s2(lat_deg: float, height_m: float = 0.0) -> float:
    """WGS84 normal gravity (Somigliana) with the free-air term, m/s^2."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    g0 = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
    return g0 - 3.086e-6 * height_m


def read_imu(log: str, channel: str = "IMU") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, gyro Nx3 rad/s, accel Nx3 m/s^2) of an IMU channel, through the vectorised reader."""
    from .. import logread
    tables, rep, _ = logread.read_log(log, channels={channel})
    if channel not in tables:
        raise ValueError(f"{log}: no {channel} channel (imu_t) in the log")
    t = tables[channel]
    gyro = np.stack([t[f"gyro_{c}_rad_s"] for c in "xyz"], 1)
    accel = np.stack([t[f"accel_{c}_m_s2"] for c in "xyz"], 1)
    order = np.argsort(t["t_ns"], kind="stable")
    return t["t_ns"][order], gyro[order], accel[order]


def find_static_segments(t_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, window_s: float = 1.0,
                         min_s: float = 3.0, accel_std_m_s2: float | None = None,
                         gyro_std_rad_s: float | None = None) -> list[tuple[int, int]]:
    """[(start, stop)] index ranges where the IMU stood still (window std below threshold, trimmed at the edges)."""
    n = len(t_ns)
    if n < 10:
        return []
    dt = float(np.median(np.diff(t_ns))) / 1e9
    w = max(int(round(window_s / dt)), 5)
    nw = n // w
    a = accel[: nw * w].reshape(nw, w, 3)
    g = gyro[: nw * w].reshape(nw, w, 3)
    sa = a.std(axis=1).max(axis=1)
    sg = g.std(axis=1).max(axis=1)
    thr_a = accel_std_m_s2 if accel_std_m_s2 is not None else max(3 * np.percentile(sa, 20), 1e-4)
    thr_g = gyro_std_rad_s if gyro_std_rad_s is not None else max(3 * np.percentile(sg, 20), 1e-5)
    still = (sa < thr_a) & (sg < thr_g)
    segs = []
    k = 0
    while k < nw:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < nw and still[j]:
            j += 1
        # drop the first and last window: they may hold the end of a motion
        s, e = (k + 1) * w, (j - 1) * w
        if e - s >= min_s / dt:
            segs.append((s, e))
        k = j
    return segs


def _misalignment(gam):
    gyz, gzy, gzx = gam
    return np.array([[1.0, -gyz, gzy], [0.0, 1.0, -gzx], [0.0, 0.0, 1.0]])


def accel_model_apply(x: np.ndarray, a_meas: np.ndarray) -> np.ndarray:
    """Calibrated specific force T K (a - b) for x = [b(3), scale(3), misalignment(3)]."""
    b, s, gam = x[0:3], x[3:6], x[6:9]
    return (_misalignment(gam) @ (np.diag(1 + s) @ (a_meas - b).T)).T


def calibrate_accel(means: np.ndarray, gravity_m_s2: float) -> tuple[np.ndarray, dict]:
    """LM fit so that every static pose's calibrated specific force has the local gravity's magnitude."""
    if len(means) < 9:
        raise ValueError(f"{len(means)} static poses found; the 9-parameter accel fit needs at least 9 (12+ better)")

    def res(x):
        return np.linalg.norm(accel_model_apply(x, means), axis=1) - gravity_m_s2

    x0 = np.zeros(9)
    x, info = levenberg_marquardt(res, x0, steps=np.full(9, 1e-7), max_iter=200)
    return x, info


def calibrate(t_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, gravity_m_s2: float = G_STANDARD_M_S2,
              lat_deg: float | None = None, **seg_opts: float) -> dict:
    """Full multi-position calibration; returns a result dict (SI units, plus mg / ppm / deg for reading)."""
    segs = find_static_segments(t_ns, gyro, accel, **seg_opts)
    if not segs:
        raise ValueError("no static segments found in the IMU data")
    am = np.array([accel[s:e].mean(axis=0) for s, e in segs])
    gm = np.array([gyro[s:e].mean(axis=0) for s, e in segs])
    w = np.array([e - s for s, e in segs], np.float64)
    x, info = calibrate_accel(am, gravity_m_s2)
    up = accel_model_apply(x, am)
    up /= np.linalg.norm(up, axis=1)[:, None]
    gm_corr = gm.copy()
    if lat_deg is not None:
        # the vertical part of Earth rate is known in every pose; the horizontal part averages over headings
        gm_corr = gm - EARTH_RATE_RAD_S * math.sin(math.radians(lat_deg)) * up
    gyro_bias = (gm_corr * w[:, None]).sum(0) / w.sum()
    sig = np.sqrt(np.diag(info["cov"]))
    resid = np.linalg.norm(accel_model_apply(x, am), axis=1) - gravity_m_s2
    dirs = up
    spread = float(np.linalg.svd(dirs - dirs.mean(0), compute_uv=False).min())
    return {
        "poses": len(segs), "samples_per_pose_min": int(w.min()),
        "gravity_m_s2": gravity_m_s2,
        "accel_bias_m_s2": x[0:3].tolist(), "accel_bias_mg": (x[0:3] / G_STANDARD_M_S2 * 1e3).tolist(),
        "accel_bias_sigma_mg": (sig[0:3] / G_STANDARD_M_S2 * 1e3).tolist(),
        "accel_scale_ppm": (x[3:6] * 1e6).tolist(), "accel_scale_sigma_ppm": (sig[3:6] * 1e6).tolist(),
        "accel_misalignment_rad": {"yz": float(x[6]), "zy": float(x[7]), "zx": float(x[8])},
        "accel_misalignment_deg": {"yz": math.degrees(x[6]), "zy": math.degrees(x[7]), "zx": math.degrees(x[8])},
        "accel_misalignment_sigma_deg": [math.degrees(v) for v in sig[6:9]],
        "model": "a_cal = T K (a_meas - b); K = diag(1 + scale); T = [[1, -yz, zy], [0, 1, -zx], [0, 0, 1]]",
        "gyro_bias_rad_s": gyro_bias.tolist(), "gyro_bias_deg_h": np.degrees(gyro_bias * 3600).tolist(),
        "gyro_bias_earth_rate": "vertical Earth rate removed" if lat_deg is not None else "not removed (no --lat)",
        "residual_rms_m_s2": float(np.sqrt(np.mean(resid ** 2))),
        "pose_direction_spread": spread,
        "segments_s": [[float(t_ns[s] / 1e9), float(t_ns[e - 1] / 1e9)] for s, e in segs],
    }
