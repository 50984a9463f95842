"""Writes a simulated rig log for the estimator: IMU, FIX, INS and TRUTH channels in one LCM log.

IMU carries the DMU-11-class samples of imu_model (t_ns = sample instant, 200 Hz), FIX camera_fix_t
records with noise at 15 Hz or 0.3 Hz (outages, 1.7 m outliers, detection latency: the log event
comes after the frame instant), INS ins_t heading/roll/pitch (optional), and TRUTH pose_t records of
the true state at every IMU instant (biases too). Deterministic for a seed; vectorised NumPy.
Usage: python -m rigsync.sim.logsim OUT.lcm [--scenario walk|trolley|static] [--seed N] ...
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np

from .. import logwrite
from . import imu_model, trajectory

T0_NS = 1_400_000_000 * 1_000_000_000   # log epoch on the rig time base (GPS time), ns
SYNC_LOCKED = 1


def rot_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) -> unit quaternions (n, 4) w, x, y, z with w >= 0."""
    R = np.asarray(R)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    q = np.empty((len(R), 4))
    cands = np.stack([1 + tr, 1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2],
                      1 - R[:, 0, 0] + R[:, 1, 1] - R[:, 2, 2], 1 - R[:, 0, 0] - R[:, 1, 1] + R[:, 2, 2]], axis=1)
    k = np.argmax(cands, axis=1)
    s = np.sqrt(np.maximum(cands[np.arange(len(R)), k], 1e-300)) * 2.0
    m0 = k == 0
    q[m0, 0] = 0.25 * s[m0]
    q[m0, 1] = (R[m0, 2, 1] - R[m0, 1, 2]) / s[m0]
    q[m0, 2] = (R[m0, 0, 2] - R[m0, 2, 0]) / s[m0]
    q[m0, 3] = (R[m0, 1, 0] - R[m0, 0, 1]) / s[m0]
    m1 = k == 1
    q[m1, 0] = (R[m1, 2, 1] - R[m1, 1, 2]) / s[m1]
    q[m1, 1] = 0.25 * s[m1]
    q[m1, 2] = (R[m1, 0, 1] + R[m1, 1, 0]) / s[m1]
    q[m1, 3] = (R[m1, 0, 2] + R[m1, 2, 0]) / s[m1]
    m2 = k == 2
    q[m2, 0] = (R[m2, 0, 2] - R[m2, 2, 0]) / s[m2]
    q[m2, 1] = (R[m2, 0, 1] + R[m2, 1, 0]) / s[m2]
    q[m2, 2] = 0.25 * s[m2]
    q[m2, 3] = (R[m2, 1, 2] + R[m2, 2, 1]) / s[m2]
    m3 = k == 3
    q[m3, 0] = (R[m3, 1, 0] - R[m3, 0, 1]) / s[m3]
    q[m3, 1] = (R[m3, 0, 2] + R[m3, 2, 0]) / s[m3]
    q[m3, 2] = (R[m3, 1, 2] + R[m3, 2, 1]) / s[m3]
    q[m3, 3] = 0.25 * s[m3]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3) -> matrices (n, 3, 3) (Rodrigues)."""
    a = np.linalg.norm(rv, axis=1)
    k = rv / np.where(a > 1e-15, a, 1.0)[:, None]
    K = np.zeros((len(rv), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
    K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(a)[:, None, None], np.cos(a)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * K @ K


def _header(t, t_ns, t_host_ns, t_dev, seq, sigma_ns=0.0):
    h = t.header_t()
    h.t_ns, h.t_host_ns, h.t_dev, h.seq = int(t_ns), int(t_host_ns), int(t_dev), int(seq)
    h.sync = SYNC_LOCKED
    h.t_sigma_ns = float(sigma_ns)
    return h


def simulate(path: str, scenario: str = "walk", duration_s: float = 40.0, seed: int = 0, fix_rate_hz: float = 15.0,
             outages: Sequence[tuple[float, float]] = (), outlier_fraction: float = 0.0, outlier_m: float = 1.7,
             fix_sigma_m: tuple[float, float, float] = (0.015, 0.015, 0.02), att_sigma_deg: float = 0.5,
             latency_s: tuple[float, float] = (0.04, 0.09), ins_rate_hz: float = 0.0, ins_sigma_deg: float = 0.01,
             origin: tuple[float, float, float] = (45.0, 5.0, 200.0), imu_errors: dict | None = None,
             fix_start_s: float = 0.5, truth: bool = True, traj_kw: dict | None = None,
             imu_latency_us: float = 0.0, imu_jitter_us: float = 0.0, ins_rate_noise_rad_s: float = 0.002) -> dict:
    """Writes the log at `path`; returns a dict of what was simulated (fix instants, outliers, outages).
    imu_latency_us: the IMU's t_ns are that late (a delivery floor not taken off; `rigsync calibrate latency`
    measures it against the INS), plus imu_jitter_us of Gaussian noise. The INS carries the rotation rate
    (inertial, in its vessel frame: x forward, y port, z up, the body axes here) with ins_rate_noise_rad_s of
    noise."""
    import rigsync as t
    t.require_types()
    lat, lon, alt = origin
    traj = trajectory.make(scenario, duration_s, seed=seed, **(traj_kw or {}))
    imu = imu_model.synthesize(traj, lat, alt, imu_errors, seed=seed)
    events = []   # (utime_us, order, channel, bytes)
    order = 0

    # IMU: 200 Hz, arrives 0.3 ms after the instant
    t_ns = T0_NS + np.round(imu.t_s * 1e9).astype(np.int64)
    t_imu_ns = t_ns + int(round(imu_latency_us * 1e3))
    if imu_jitter_us > 0:
        t_imu_ns = t_imu_ns + np.round(np.random.default_rng([seed, 41]).standard_normal(len(t_ns)) *
                                       imu_jitter_us * 1e3).astype(np.int64)
    dt = 1.0 / (imu_errors or imu_model.ImuErrors()).rate_hz
    for k in range(len(t_ns)):
        m = t.imu_t()
        m.header = _header(t, t_imu_ns[k], max(t_ns[k] + 300_000, t_imu_ns[k]), k, k)
        m.dtheta_rad = imu.dtheta_rad[k].tolist()
        m.dvel_m_s = imu.dvel_m_s[k].tolist()
        m.gyro_rad_s = (imu.dtheta_rad[k] / dt).tolist()
        m.accel_m_s2 = (imu.dvel_m_s[k] / dt).tolist()
        m.temperature_c = 30.0
        m.aux_voltage_v = 5.0
        m.counter = k & 0xFFFF
        events.append((max(t_ns[k] + 300_000, t_imu_ns[k]) // 1000, order, "IMU", m.encode()))
        order += 1

    # TRUTH at every IMU instant
    q_all = rot_to_quat_wxyz(traj.R_site_from_body[imu.index])
    if truth:
        for k in range(len(t_ns)):
            j = imu.index[k]
            m = t.pose_t()
            m.header = _header(t, t_ns[k], t_ns[k], k, k)
            m.p_m = traj.p_m[j].tolist()
            m.v_m_s = traj.v_m_s[j].tolist()
            m.q_site_from_body = q_all[k].tolist()
            m.accel_bias_m_s2 = imu.accel_bias_m_s2[k].tolist()
            m.gyro_bias_rad_s = imu.gyro_bias_rad_s[k].tolist()
            m.aiding = 0
            m.reliable = True
            events.append((t_ns[k] // 1000, order, "TRUTH", m.encode()))
            order += 1

    # FIX: frame instants on the 1 kHz grid, off the IMU instants
    fine_hz = 1.0 / traj.dt_s
    rng = np.random.default_rng([seed, 21])
    rng_out = np.random.default_rng([seed, 22])
    n_fix = int(np.floor((duration_s - fix_start_s - 0.2) * fix_rate_hz)) + 1
    tf = fix_start_s + np.arange(n_fix) / fix_rate_hz
    jf = np.round(tf * fine_hz).astype(int)
    jf = jf + np.where(jf % int(round(fine_hz / 200.0)) == 0, 2, 0)   # never exactly on an IMU instant
    keep = np.ones(len(jf), bool)
    for a, b in outages:
        keep &= ~((traj.t_s[jf] >= a) & (traj.t_s[jf] < b))
    jf = jf[keep]
    tf = traj.t_s[jf]
    sig = np.asarray(fix_sigma_m, float)
    noise = rng.standard_normal((len(jf), 3)) * sig
    att_noise = rng.standard_normal((len(jf), 3)) * np.radians(att_sigma_deg)
    lat_s = rng.uniform(latency_s[0], latency_s[1], len(jf))
    is_out = rng_out.random(len(jf)) < outlier_fraction
    out_dir = rng_out.uniform(0, 2 * np.pi, len(jf))
    p_meas = traj.p_m[jf] + noise
    p_meas[is_out, 0] += outlier_m * np.cos(out_dir[is_out])
    p_meas[is_out, 1] += outlier_m * np.sin(out_dir[is_out])
    R_meas = rotvec_to_matrix(att_noise) @ traj.R_site_from_body[jf]
    q_meas = rot_to_quat_wxyz(R_meas)
    cov_p = np.diag(sig ** 2).reshape(-1).tolist()
    cov_a = (np.eye(3) * np.radians(att_sigma_deg) ** 2).reshape(-1).tolist()
    tf_ns = T0_NS + np.round(tf * 1e9).astype(np.int64)
    for i in range(len(jf)):
        m = t.camera_fix_t()
        arrive_ns = tf_ns[i] + int(round(lat_s[i] * 1e9))
        m.header = _header(t, tf_ns[i], arrive_ns, i, i)
        m.p_body_m = p_meas[i].tolist()
        m.cov_p_m2 = cov_p
        m.has_attitude = 1
        m.q_site_from_body = q_meas[i].tolist()
        m.cov_att_rad2 = cov_a
        m.reproj_rms_px = 0.3
        m.ntags = 1
        m.tag_ids = [0]
        events.append((arrive_ns // 1000, order, "FIX", m.encode()))
        order += 1

    # INS: heading / roll / pitch in the iXblue conventions
    if ins_rate_hz > 0:
        rng_ins = np.random.default_rng([seed, 31])
        ti = np.arange(0.0, duration_s - 0.01, 1.0 / ins_rate_hz)
        ji = np.round(ti * fine_hz).astype(int)
        R = traj.R_site_from_body[ji]
        yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        pitch = np.arcsin(np.clip(-R[:, 2, 0], -1, 1))
        roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        e = rng_ins.standard_normal((len(ji), 3)) * ins_sigma_deg
        heading = np.mod(90.0 - np.degrees(yaw) + e[:, 0], 360.0)
        ti_ns = T0_NS + np.round(traj.t_s[ji] * 1e9).astype(np.int64)
        # the rotation rate (inertial, like the IMU's) in the vessel frame: x forward, y port, z up (the body's)
        w_ie = imu_model.earth_rate_site(lat)
        w_ib = traj.w_body_rad_s[ji] + np.einsum("nji,j->ni", R, w_ie)
        rate_v = w_ib + rng_ins.standard_normal((len(ji), 3)) * ins_rate_noise_rad_s
        for i in range(len(ji)):
            m = t.ins_t()
            m.header = _header(t, ti_ns[i], ti_ns[i] + 5_000_000, i, i)
            m.heading_deg = float(heading[i])
            m.roll_deg = float(np.degrees(roll[i]) + e[i, 1])
            m.pitch_deg = float(np.degrees(pitch[i]) + e[i, 2])
            m.heading_sigma_deg = m.roll_sigma_deg = m.pitch_sigma_deg = float(ins_sigma_deg)
            m.rate_rad_s = rate_v[i].tolist()
            m.valid = t.ins_t.VALID_ATTITUDE | t.ins_t.VALID_ATTITUDE_SIGMA | t.ins_t.VALID_RATE
            m.ins_time = True           # on its own GPS time (PPS and UTC on the INS): t_ns is the true instant
            m.navigation = True
            m.nblocks = 0
            m.blocks = []
            events.append(((ti_ns[i] + 5_000_000) // 1000, order, "INS", m.encode()))
            order += 1

    events.sort(key=lambda e: (e[0], e[1]))
    logwrite.write_events(path, [(int(utime) * 1000, ch, data) for utime, _, ch, data in events], epoch_us=0,
                          sort=False)
    return {"scenario": scenario, "seed": seed, "duration_s": duration_s, "t0_ns": T0_NS,
            "fix_t_ns": tf_ns.tolist(), "fix_outlier": is_out.tolist(), "outages": [list(o) for o in outages],
            "fix_rate_hz": fix_rate_hz, "imu_samples": int(len(t_ns))}


def write_rig(path: str, origin: tuple[float, float, float] = (45.0, 5.0, 200.0)) -> None:
    """The minimal rig file: only the site origin."""
    with open(path, "w") as f:
        f.write("# simulated rig: only the site origin (everything else takes the documented defaults)\n")
        f.write(f"site: {{origin: {{lat_deg: {origin[0]}, lon_deg: {origin[1]}, alt_m: {origin[2]}}}}}\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--scenario", default="walk", choices=sorted(trajectory.TRAJECTORIES))
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fix-rate", type=float, default=15.0)
    ap.add_argument("--outage", action="append", default=[], help="START:END in seconds (repeatable)")
    ap.add_argument("--outliers", type=float, default=0.0, help="fraction of fixes displaced by 1.7 m")
    ap.add_argument("--ins-rate", type=float, default=0.0)
    ap.add_argument("--rig", help="also write a minimal rig file here")
    a = ap.parse_args(argv)
    outages = [tuple(float(x) for x in o.split(":")) for o in a.outage]
    meta = simulate(a.out, a.scenario, a.duration, a.seed, a.fix_rate, outages, a.outliers, ins_rate_hz=a.ins_rate)
    if a.rig:
        write_rig(a.rig)
    json.dump({k: meta[k] for k in ("scenario", "seed", "duration_s", "imu_samples", "outages")}, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())


def read_poses(path: str, channel: str) -> dict[str, np.ndarray]:
    """pose_t records of one channel in a log -> dict of arrays (t_ns, p, v, q, cov_p, reliable, ...)."""
    import lcm

    import rigsync as t
    rows = []
    for ev in lcm.EventLog(path, "r"):
        if ev.channel == channel:
            rows.append(t.pose_t.decode(ev.data))
    n = len(rows)
    out = {"t_ns": np.array([r.header.t_ns for r in rows], np.int64),
           "p": np.array([r.p_m for r in rows]).reshape(n, 3),
           "v": np.array([r.v_m_s for r in rows]).reshape(n, 3),
           "q": np.array([r.q_site_from_body for r in rows]).reshape(n, 4),
           "cov_p": np.array([r.cov_p_m2 for r in rows]).reshape(n, 3, 3),
           "ba": np.array([r.accel_bias_m_s2 for r in rows]).reshape(n, 3),
           "bg": np.array([r.gyro_bias_rad_s for r in rows]).reshape(n, 3),
           "reliable": np.array([bool(r.reliable) for r in rows]),
           "aiding": np.array([r.aiding for r in rows], int),
           "since_fix_s": np.array([r.since_fix_s for r in rows]),
           "h2s": np.array([r.horiz_err_2sigma_m for r in rows])}
    return out


def read_innovations(path: str, channel: str = "INNOVATION") -> list:
    import lcm

    import rigsync as t
    return [t.innovation_t.decode(ev.data) for ev in lcm.EventLog(path, "r") if ev.channel == channel]


def compare(est: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> dict:
    """Aligns POSE with TRUTH on t_ns; returns t_s (from the log epoch), position error (n, 3), and est rows."""
    common, ie, it = np.intersect1d(est["t_ns"], truth["t_ns"], return_indices=True)
    err = est["p"][ie] - truth["p"][it]
    return {"t_s": (common - T0_NS) * 1e-9, "err": err, "cov_p": est["cov_p"][ie], "reliable": est["reliable"][ie],
            "h2s": est["h2s"][ie], "aiding": est["aiding"][ie], "since_fix_s": est["since_fix_s"][ie]}
