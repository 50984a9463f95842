"""A scenario family for rigsync-estimator that differs on purpose from the project's simulator (issue 15).

Written apart from tools/rigsync/sim: its own trajectories (random speed, turn rate, bob and look-around; a
trolley on a circle; a static table), its own IMU error model (noise and bias figures a factor 2 off the
filter's tuning, either way), its own site, and fixes with or without attitude (or an ambiguous single-tag one)
at any rate, late by 0-150 ms and never on an IMU instant; outages, IMU gaps, stalls (a late burst) and IMU time
steps. run() writes the log, replays it through the real rigsync-estimator and scores the poses against the truth
it kept: the horizontal error, the `reliable` flag and the stated covariance.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import subprocess
import tempfile

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ESTIMATOR = os.path.join(REPO, "build", "bin", "rigsync-estimator")
TOL_M = 0.25
T0_NS = 1_500_000_000 * 1_000_000_000    # its own epoch
FINE_HZ = 1000                            # truth grid; the IMU samples every 5th point
IMU_HZ = 200
SITE = (52.0, 4.4, 12.0)                  # not the simulator's site
OMEGA_E = 7.2921150e-5
DEG = math.pi / 180.0

# the DMU-11 class's typical figures (the default tuning is twice them): the truth is drawn a factor 2 off them
TUNED = {"arw_rad_sqrt_s": 0.4 * DEG / 60, "vrw_m_s_sqrt_s": 0.05 / 60, "gyro_bias_gm_rad_s": 10 * DEG / 3600,
         "accel_bias_gm_m_s2": 0.05e-3 * 9.80665, "gyro_turn_on_rad_s": 200 * DEG / 3600,
         "accel_turn_on_m_s2": 3e-3 * 9.80665}


@dataclasses.dataclass
class Case:
    kind: str = "walk"                  # walk | trolley | static
    duration_s: float = 30.0
    still_s: float = 3.0                # still at the start (the filter levels there)
    heading_deg: float | None = None    # start heading (ENU yaw); None: drawn over the full circle
    fix_rate_hz: float = 15.0
    fix_attitude: str = "none"          # none | good (0.5 deg) | ambiguous (tens of degrees, stated)
    latency_s: tuple = (0.0, 0.15)
    outages: tuple = ()                 # ((start_s, end_s), ...) without fixes
    imu_gaps: tuple = ()                # ((start_s, length_s), ...) IMU samples lost
    stalls: tuple = ()                  # ((start_s, length_s), ...) IMU samples held back, then a burst
    imu_spike_s: float | None = None    # one IMU message stamped +1 h at this instant
    time_step_s: float | None = None    # every stamp (IMU and fix) +1 h from this instant
    imu_factor: str = "random"          # random (each figure 0.5x or 2x) | nominal | low | high
    platform: str | None = None         # rig file `platform:` (None: not written)
    config: str | None = None           # tuning file for the replay


# ---- rotations ----

def rz(a):
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((len(a), 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1], m[:, 2, 2] = c, -s, s, c, 1
    return m


def ry(a):
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((len(a), 3, 3))
    m[:, 0, 0], m[:, 0, 2], m[:, 2, 0], m[:, 2, 2], m[:, 1, 1] = c, s, -s, c, 1
    return m


def rx(a):
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((len(a), 3, 3))
    m[:, 1, 1], m[:, 1, 2], m[:, 2, 1], m[:, 2, 2], m[:, 0, 0] = c, -s, s, c, 1
    return m


def exp_so3(rv):
    a = np.linalg.norm(rv, axis=-1)
    k = rv / np.where(a > 1e-300, a, 1.0)[..., None]
    K = np.zeros(rv.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    s, c = np.sin(a)[..., None, None], np.cos(a)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def log_so3(R):
    """Rotation vectors of matrices (n, 3, 3), angles well below pi."""
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)
    a = np.arccos(c)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    f = np.where(a > 1e-8, a / (2 * np.sin(np.maximum(a, 1e-8))), 0.5 + a * a / 12)
    return v * f[:, None]


def quat_wxyz(R):
    """Unit quaternions (w >= 0) of matrices (n, 3, 3) by Shepperd's method."""
    q = np.empty((len(R), 4))
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(d, axis=1)
    for i in range(4):
        m = k == i
        if not m.any():
            continue
        Rm = R[m]
        if i == 0:
            s = np.sqrt(1 + tr[m]) * 2
            q[m] = np.stack([s / 4, (Rm[:, 2, 1] - Rm[:, 1, 2]) / s, (Rm[:, 0, 2] - Rm[:, 2, 0]) / s,
                             (Rm[:, 1, 0] - Rm[:, 0, 1]) / s], 1)
        else:
            a, b, c = i - 1, i % 3, (i + 1) % 3
            s = np.sqrt(1 + Rm[:, a, a] - Rm[:, b, b] - Rm[:, c, c]) * 2
            qq = np.empty((m.sum(), 4))
            qq[:, 0] = (Rm[:, c, b] - Rm[:, b, c]) / s
            qq[:, 1 + a] = s / 4
            qq[:, 1 + b] = (Rm[:, b, a] + Rm[:, a, b]) / s
            qq[:, 1 + c] = (Rm[:, c, a] + Rm[:, a, c]) / s
            q[m] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def gravity_up(lat_deg, h_m):
    """Normal gravity magnitude (Somigliana, free-air term), m/s^2."""
    s2 = math.sin(lat_deg * DEG) ** 2
    g0 = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
    return g0 * (1 - 2 * h_m / 6378137.0)


# ---- trajectories ----

def smoothstep(x):
    x = np.clip(x, 0, 1)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def trajectory(case: Case, rng):
    """Truth on the fine grid: t, position, velocity, acceleration (site ENU), attitude R_site_from_body and the
    Euler angles' rates turned into the body rate (relative to the site frame)."""
    n = round(case.duration_s * FINE_HZ) + 1
    t = np.arange(n) / FINE_HZ
    psi0 = rng.uniform(-math.pi, math.pi) if case.heading_deg is None else case.heading_deg * DEG
    go = smoothstep((t - case.still_s) / 2.0)            # 0 while still, 1 once under way
    zero = np.zeros(n)
    if case.kind == "walk":
        speed = rng.uniform(0.6, 1.6) * go * (1 + 0.15 * np.sin(2 * math.pi * rng.uniform(0.05, 0.2) * t))
        turn = zero.copy()
        for _ in range(3):
            turn += rng.uniform(-0.25, 0.25) * np.sin(2 * math.pi * rng.uniform(1 / 30, 1 / 5) * t
                                                     + rng.uniform(0, 2 * math.pi))
        course = psi0 + np.cumsum(turn * go) / FINE_HZ
        fs = rng.uniform(1.5, 2.2)                        # step frequency
        bob = rng.uniform(0.005, 0.04) * go
        z = bob * np.sin(2 * math.pi * fs * t)
        look = rng.uniform(0, 40) * DEG * go * np.sin(2 * math.pi * rng.uniform(0.05, 0.3) * t + rng.uniform(0, 6))
        pitch = (rng.uniform(-10, 10) * DEG + rng.uniform(0, 8) * DEG * go
                 * np.sin(2 * math.pi * rng.uniform(0.05, 0.3) * t + rng.uniform(0, 6)))
        roll = rng.uniform(-5, 5) * DEG + rng.uniform(0, 4) * DEG * go * np.sin(math.pi * fs * t)
        yaw = course + look
        vh = np.stack([speed * np.cos(course), speed * np.sin(course)], 1)
        z = z + 1.2
    elif case.kind == "trolley":
        radius = 8.0
        speed = rng.uniform(0.4, 1.0) * go
        sense = rng.choice([-1.0, 1.0])
        course = psi0 + sense * np.cumsum(speed) / FINE_HZ / radius
        z = 0.8 + zero
        yaw = course + 0.5 * DEG * np.sin(2 * math.pi * 0.7 * t)
        pitch = 0.3 * DEG * go * np.sin(2 * math.pi * 3.1 * t)
        roll = 0.3 * DEG * go * np.sin(2 * math.pi * 2.3 * t + 1)
        vh = np.stack([speed * np.cos(course), speed * np.sin(course)], 1)
    elif case.kind == "static":
        yaw = psi0 + zero
        pitch = rng.uniform(-3, 3) * DEG + zero
        roll = rng.uniform(-3, 3) * DEG + zero
        vh = np.zeros((n, 2))
        z = 0.9 + zero
    else:
        raise ValueError(case.kind)
    return kinematics(t, vh, z, yaw, pitch, roll, rng)


def kinematics(t, vh, z, yaw, pitch, roll, rng):
    """The truth from a horizontal velocity, a height and the Euler angles on the fine grid: t, position (from a
    random origin), velocity, acceleration and R_site_from_body (yaw, then pitch, then roll)."""
    n = len(t)
    vz = np.gradient(z, 1 / FINE_HZ)
    v = np.column_stack([vh, vz])
    p = np.zeros((n, 3))
    p[1:, :2] = np.cumsum(0.5 * (vh[1:] + vh[:-1]), 0) / FINE_HZ
    p[:, :2] += rng.uniform(-3, 3, 2)
    p[:, 2] = z
    a = np.gradient(v, 1 / FINE_HZ, axis=0)
    R = rz(yaw) @ ry(pitch) @ rx(roll)
    return t, p, v, a, R


# ---- the IMU ----

def imu_figures(case: Case, rng):
    names = list(TUNED)
    if case.imu_factor == "random":
        f = rng.choice([0.5, 2.0], len(names))
    else:
        f = np.full(len(names), {"nominal": 1.0, "low": 0.5, "high": 2.0}[case.imu_factor])
    return {k: TUNED[k] * fk for k, fk in zip(names, f)}, dict(zip(names, f.tolist()))


def imu_samples(t, v, a, R, fig, rng):
    """DMU-11-like increments at 200 Hz from the fine truth: the exact rotation over each interval (with the
    Earth's rate) and the accelerometers' specific force summed in the moving body frame, plus the errors."""
    lat = SITE[0] * DEG
    w = OMEGA_E * np.array([0.0, math.cos(lat), math.sin(lat)])
    g = np.array([0.0, 0.0, -gravity_up(SITE[0], SITE[2])])
    step = FINE_HZ // IMU_HZ
    dt = 1.0 / IMU_HZ
    idx = np.arange(step, len(t), step)                   # sample instants (ends of the intervals)
    # rotation: exp(dth) = R_k' exp(w dt) R_k+1 (the filter's site frame turns with the Earth)
    E = exp_so3(w[None, :] * dt)[0]
    Rk, Rk1 = R[idx - step], R[idx]
    dth = log_so3(np.transpose(Rk, (0, 2, 1)) @ E @ Rk1)
    # specific force in the body frame, trapezoid over the fine points of each interval
    f_site = a - g + 2 * np.cross(w, v)
    f_body = np.einsum("nji,nj->ni", R, f_site)
    cum = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (f_body[1:] + f_body[:-1]), 0) / FINE_HZ])
    dv = cum[idx] - cum[idx - step]
    m = len(idx)
    # biases: turn-on + first-order Gauss-Markov (tau 300 s), white noise (ARW, VRW)
    tau = 300.0
    phi = math.exp(-dt / tau)

    def gm(sigma):
        x = np.empty((m, 3))
        x[0] = rng.standard_normal(3) * sigma
        e = rng.standard_normal((m, 3)) * sigma * math.sqrt(1 - phi * phi)
        for k in range(1, m):
            x[k] = phi * x[k - 1] + e[k]
        return x

    bg = rng.standard_normal(3) * fig["gyro_turn_on_rad_s"] + gm(fig["gyro_bias_gm_rad_s"])
    ba = rng.standard_normal(3) * fig["accel_turn_on_m_s2"] + gm(fig["accel_bias_gm_m_s2"])
    dth_m = dth + bg * dt + rng.standard_normal((m, 3)) * fig["arw_rad_sqrt_s"] * math.sqrt(dt)
    dv_m = dv + ba * dt + rng.standard_normal((m, 3)) * fig["vrw_m_s_sqrt_s"] * math.sqrt(dt)
    return idx, dth_m, dv_m


# ---- the log ----

def _hdr(t, t_ns, host_ns, seq):
    h = t.header_t()
    h.t_ns, h.t_host_ns, h.t_dev, h.seq, h.sync, h.t_sigma_ns = int(t_ns), int(host_ns), int(seq), int(seq), 1, 0.0
    return h


def simulate(case: Case, seed: int, path: str, traj=None, imu_error=None, fix_error=None) -> dict:
    """Writes the log. Hooks for other families: traj(case, rng) -> (t, p, v, a, R) instead of trajectory();
    imu_error(imu_t_s, dth, dv) -> (dth, dv) over the measured increments; fix_error(t_s, p, R, noise, R_fix,
    cov_att) -> (p_body_m, cov_p_m2) for each fix (the truth at its instant, the stated noise drawn, the fix's
    attitude or None)."""
    import rigsync as t
    from rigsync import logwrite
    t.require_types()
    rng = np.random.default_rng([seed, 1515])
    tt, p, v, a, R = (traj or trajectory)(case, rng)
    fig, factors = imu_figures(case, rng)
    idx, dth, dv = imu_samples(tt, v, a, R, fig, rng)
    if imu_error is not None:
        dth, dv = imu_error(tt[idx], dth, dv)
    imu_t_s = tt[idx]
    stamp = T0_NS + idx.astype(np.int64) * (1_000_000_000 // FINE_HZ)
    arrive = stamp + 500_000 + rng.integers(0, 300_000, len(idx))
    keep = np.ones(len(idx), bool)
    for s, length in case.imu_gaps:
        keep &= ~((imu_t_s >= s) & (imu_t_s < s + length))
    for s, length in case.stalls:
        held = (imu_t_s >= s) & (imu_t_s < s + length)
        arrive[held] = T0_NS + int((s + length) * 1e9) + np.arange(held.sum()) * 20_000
    arrive = np.maximum.accumulate(arrive)   # the bus keeps the IMU's order: a burst ends before the next sample
    step_ns = 3600 * 1_000_000_000
    shift = np.zeros(len(idx), np.int64)
    if case.time_step_s is not None:
        shift[imu_t_s >= case.time_step_s] = step_ns
    spike = np.zeros(len(idx), bool)
    if case.imu_spike_s is not None:
        spike[np.searchsorted(imu_t_s, case.imu_spike_s)] = True
    # the IMU messages at once (imu_t has a fixed layout)
    from rigsync.logread import TypeDecoder
    dec = TypeDecoder(t.imu_t)
    ks = np.nonzero(keep)[0]
    rows = np.zeros(len(ks), dec.dtype)
    rows["_fingerprint"] = int.from_bytes(dec.fingerprint, "big")
    st = stamp[ks] + shift[ks] + np.where(spike[ks], step_ns, 0)
    h = rows["header"]
    h["t_ns"], h["t_host_ns"], h["t_dev"], h["seq"], h["sync"] = st, arrive[ks], ks, ks, 1
    rows["dtheta_rad"], rows["dvel_m_s"] = dth[ks], dv[ks]
    rows["gyro_rad_s"], rows["accel_m_s2"] = dth[ks] * IMU_HZ, dv[ks] * IMU_HZ
    rows["counter"] = ks & 0xFFFF
    raw = rows.tobytes()
    sz = dec.dtype.itemsize
    events = [(int(arrive[k]), 0, "IMU", raw[i * sz:(i + 1) * sz]) for i, k in enumerate(ks)]
    # fixes: frame instants on the fine grid, never on an IMU instant, late by latency_s
    period = 1.0 / case.fix_rate_hz
    tf = np.arange(0.4 + rng.uniform(0, min(period, 1.0)), case.duration_s - 0.2, period)
    jf = np.round(tf * FINE_HZ).astype(int)
    jf += np.where(jf % (FINE_HZ // IMU_HZ) == 0, 1 + rng.integers(0, 3, len(jf)), 0)
    ok = jf < len(tt)
    for s, e in case.outages:
        ok &= ~((tt[np.minimum(jf, len(tt) - 1)] >= s) & (tt[np.minimum(jf, len(tt) - 1)] < e))
    jf = jf[ok]
    sig = np.array([0.015, 0.015, 0.02])
    fix_t_ns = T0_NS + jf.astype(np.int64) * (1_000_000_000 // FINE_HZ)
    for i, j in enumerate(jf):
        m = t.camera_fix_t()
        lat_s = rng.uniform(*case.latency_s)
        sh = step_ns if (case.time_step_s is not None and tt[j] >= case.time_step_s) else 0
        m.header = _hdr(t, fix_t_ns[i] + sh, fix_t_ns[i] + int(lat_s * 1e9), i)
        noise = rng.standard_normal(3) * sig
        p_fix, cov_fix = p[j] + noise, np.diag(sig ** 2)
        if case.fix_attitude == "none":
            Ra, cov_att = None, np.zeros((3, 3))
            m.has_attitude = 0
            m.q_site_from_body = [1.0, 0.0, 0.0, 0.0]
        else:
            s_att = np.array([0.5, 0.5, 0.5]) * DEG if case.fix_attitude == "good" else np.array([8, 8, 35]) * DEG
            Ra, cov_att = exp_so3((rng.standard_normal(3) * s_att)[None, :])[0] @ R[j], np.diag(s_att ** 2)
            m.has_attitude = 1
            m.q_site_from_body = quat_wxyz(Ra[None])[0].tolist()
        if fix_error is not None:
            p_fix, cov_fix = fix_error(tt[j], p[j], R[j], noise, Ra, cov_att)
        m.p_body_m = np.asarray(p_fix, float).tolist()
        m.cov_p_m2 = np.asarray(cov_fix, float).reshape(-1).tolist()
        m.cov_att_rad2 = cov_att.reshape(-1).tolist()
        m.reproj_rms_px = 0.4
        m.ntags = 1
        m.tag_ids = [3]
        events.append((int(fix_t_ns[i] + int(lat_s * 1e9)), 1, "FIX", m.encode()))
    events.sort(key=lambda e: (e[0], e[1]))
    logwrite.write_events(path, [(ts - T0_NS, ch, d) for ts, _, ch, d in events])
    return {"t_ns": stamp, "p": p[idx], "R": R[idx], "shift": shift, "fix_t_ns": fix_t_ns, "factors": factors}


def write_rig(path: str, platform: str | None = None, extra: str = "") -> None:
    """The rig file: the family's site, `platform:` when given, then extra (more sections, YAML text)."""
    with open(path, "w") as f:
        f.write(f"site: {{origin: {{lat_deg: {SITE[0]}, lon_deg: {SITE[1]}, alt_m: {SITE[2]}}}}}\n")
        if platform:
            f.write(f"platform: {platform}\n")
        f.write(extra)


def read_poses(path: str) -> dict:
    """POSE of a replay's output, decoded at once (pose_t has a fixed layout)."""
    import rigsync as t
    from rigsync.logread import LogReader, TypeDecoder
    dec = TypeDecoder(t.pose_t)
    parts = []
    for batch in LogReader(path).batches():
        idx = batch.channel_groups().get("POSE")
        if idx is not None and len(idx):
            parts.append(dec.decode_rows(batch, idx)[0])
    a = np.concatenate(parts) if parts else np.zeros(0, dec.dtype)
    return {"t_ns": a["header"]["t_ns"].astype(np.int64), "p": a["p_m"].reshape(-1, 3).astype(float),
            "cov_p": a["cov_p_m2"].reshape(-1, 3, 3).astype(float), "reliable": a["reliable"].astype(bool)}


def replay(rig: str, log: str, out: str, config: str | None = None) -> str:
    r = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", log, "--out", out]
                       + (["--config", config] if config else []), check=False, capture_output=True, text=True,
                       timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"rigsync-estimator failed ({r.returncode}): {r.stderr}")
    return r.stderr


def run(case: Case, seed: int, workdir: str | None = None, rig_extra: str = "", keep: bool = False,
        **hooks) -> dict:
    """Simulates, replays and scores one run; returns the per-pose arrays (t_s, horizontal error, reliable, the
    horizontal covariance) with the replay's summary line. rig_extra: more rig file sections; hooks: simulate()'s;
    keep: leave the log, the output and the rig file in workdir (their paths in "files")."""
    own = workdir is None
    workdir = workdir or tempfile.mkdtemp(prefix="rs_estfam_")
    log = os.path.join(workdir, f"fam_{os.getpid()}_{seed}.lcm")
    out = log[:-4] + "_out.lcm"
    rig = log[:-4] + "_rig.yaml"
    try:
        write_rig(rig, case.platform, rig_extra)
        truth = simulate(case, seed, log, **hooks)
        summary = replay(rig, log, out, case.config)
        est = read_poses(out)
    finally:
        for f in (log, out, rig):
            if os.path.exists(f) and not (keep and not own):
                os.remove(f)
        if own:
            os.rmdir(workdir)
    # poses on the shifted time base map back to the truth's instants
    t_truth = truth["t_ns"] + truth["shift"]
    order = np.argsort(t_truth, kind="stable")
    pos = np.searchsorted(t_truth[order], est["t_ns"])
    pos = np.minimum(pos, len(order) - 1)
    j = order[pos]
    match = t_truth[j] == est["t_ns"]
    e = est["p"][match] - truth["p"][j[match]]
    return {"t_s": (truth["t_ns"][j[match]] - T0_NS) * 1e-9, "err": e, "h": np.hypot(e[:, 0], e[:, 1]),
            "reliable": est["reliable"][match], "cov_h": est["cov_p"][match][:, :2, :2], "summary": summary,
            "unmatched": int((~match).sum()), "factors": truth["factors"], "n_imu": len(truth["t_ns"]),
            "files": (log, out, rig)}



def _case_job(job):
    runner, case_cls, kwargs, name, seed = job
    return name, seed, runner(case_cls(**kwargs), seed)


def run_cases(cases: dict, jobs, runner=None, case_cls=None, workers: int = 2) -> dict:
    """runner(case_cls(**cases[name]), seed) for each (name, seed) of jobs, in worker processes: {name: {seed: result}}
    (runner: run, case_cls: Case unless given; both module-level, so that the workers can take them)."""
    if not os.path.exists(ESTIMATOR):
        raise FileNotFoundError(f"{ESTIMATOR} not built: run make")
    from concurrent.futures import ProcessPoolExecutor
    work = [(runner or run, case_cls or Case, cases[n], n, s) for n, s in jobs]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        res = list(ex.map(_case_job, work))
    out: dict = {}
    for name, seed, r in res:
        out.setdefault(name, {})[seed] = r
    return out


def summary_count(r: dict, what: str) -> int:
    """A counter of the replay's summary line ("resets 3", "ZUPT vetoes 1", ...); fails when the line lacks it."""
    m = re.search(what + r" (\d+)", r["summary"])
    assert m, r["summary"]
    return int(m.group(1))


def misses(r: dict, tol: float = TOL_M) -> int:
    """Poses flagged reliable while the true horizontal error exceeds the tolerance."""
    return int(((r["h"] > tol) & r["reliable"]).sum())


def error_at(r: dict, t_s: float) -> float:
    """The horizontal error of the last pose before t_s (inf when there is none)."""
    i = np.searchsorted(r["t_s"], t_s) - 1
    return float(r["h"][i]) if i >= 0 else math.inf


def nees(r: dict, t_from: float = 0.0) -> np.ndarray:
    """Horizontal NEES (2 dof) per pose from t_from on."""
    m = r["t_s"] >= t_from
    e = r["err"][m, :2]
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(r["cov_h"][m]), e)


def chi2_quantile(p, k):
    """Chi-square quantile (Wilson-Hilferty)."""
    z = math.sqrt(2) * _erfinv(2 * p - 1)
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def _erfinv(y):
    lo, hi = -6.0, 6.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if math.erf(mid) < y:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
