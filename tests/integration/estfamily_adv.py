"""Adversarial scenarios for rigsync-estimator beyond the independent family (tests/integration/estfamily.py).

The same log, IMU and scoring as estfamily (its simulate(), imu_samples(), run(), misses(), nees()), driven through
its hooks with what that family does not model:

- trajectories: stop-and-go walking (standing 2-10 s with hand sway or tremor, optionally a slow creep while
  "standing"), the rig set down on a table mid-walk and picked up again, a trolley pushed straight at a constant
  speed on a smooth floor (small vibration: it can look still to the GLRT detector), slow creep starts (long
  ramps), 3 m/s jogging with 90 deg/s turns, figure-8s;
- IMU errors: scale factors (ppm) and axis misalignment (mrad), per sensor triad, and a gyro bias step;
- fixes: outliers (a share of the fixes 0.3-2 m wrong), a true noise larger than the stated one, and the camera's
  lever arm (the rig file states `camera: p_cam_in_body_m`; the fix is the camera centre plus its noise, moved to
  the IMU origin with the fix's own attitude as rigsync-tags does, its covariance widened by that attitude's). The
  centre's noise here is independent of the attitude's; rigsync-tags' PnP correlates them (its cov_p_m2 is the
  full propagation of the solve's covariance), so a filter may not rely on that independence (aid_camera.cpp).

Each error model draws from its own random stream, so a case without it gives estfamily's log bit for bit.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import estfamily as F  # noqa: E402

DEG = F.DEG


@dataclasses.dataclass
class AdvCase(F.Case):
    # kind: estfamily's (walk, trolley, static) or stopgo | table | glide | jog | fig8
    stops: tuple = ()                   # ((start_s, length_s), ...): standing, on the table, the trolley halted
    ramp_s: float = 1.0                 # time to stop and to start again (a slow creep start: several s)
    sway_mm: tuple = (1.0, 5.0)         # standing: hand sway/tremor amplitude range, mm (log-uniform)
    sway_hz: tuple = (3.0, 10.0)        # its frequency range
    creep_m_s: float = 0.0              # standing: a slow drift (shuffling, leaning), m/s, random direction
    start_sway: bool = True             # the sway in the still start too (held in the hand, not on a table)
    speed_m_s: tuple | None = None      # the speed's range (None: the kind's)
    vib: tuple = (0.003, 0.01)          # glide: angular-rate (rad/s) and acceleration (m/s^2) vibration amplitudes
    scale_ppm: float = 0.0              # IMU scale-factor errors, per axis +-(0.5-1) x this, gyros and accels
    misalign_mrad: float = 0.0          # IMU axis misalignment, each off-diagonal uniform +- this
    gyro_step: tuple | None = None      # (instant_s, deg/s[, ramp_s]): a gyro bias step (or ramp) in a random direction
    outliers: float = 0.0               # share of the fixes that are outliers
    outlier_m: tuple = (0.3, 2.0)       # their offset range (random direction, 3-D)
    noise_factor: float = 1.0           # the fixes' true noise over the stated one
    lever_m: tuple | None = None        # camera centre in the body frame (the rig file's p_cam_in_body_m)


def _envelope(t, case: AdvCase):
    """1 while under way, 0 while still (the start and each stop), smooth transitions of ramp_s."""
    m = F.smoothstep((t - case.still_s) / max(case.ramp_s, 1e-3))
    for s, length in case.stops:
        inside = F.smoothstep((t - s) / case.ramp_s) * (1 - F.smoothstep((t - s - length) / case.ramp_s))
        m = m * (1 - inside)
    return m


def _sines(t, rng, amp, hz, n=2):
    """A sum of n sinusoids of random phase, total amplitude amp, at frequencies drawn in hz."""
    out = np.zeros_like(t)
    for _ in range(n):
        out += amp / n * np.sin(2 * math.pi * rng.uniform(*hz) * t + rng.uniform(0, 2 * math.pi))
    return out


def trajectory(case: AdvCase, rng):
    """estfamily's trajectory() for its kinds, else this family's (through F.kinematics)."""
    if case.kind in ("walk", "trolley", "static"):
        return F.trajectory(case, rng)
    n = round(case.duration_s * F.FINE_HZ) + 1
    t = np.arange(n) / F.FINE_HZ
    psi0 = rng.uniform(-math.pi, math.pi) if case.heading_deg is None else case.heading_deg * DEG
    m = _envelope(t, case)
    still = 1 - m
    zero = np.zeros(n)
    if case.kind in ("stopgo", "table", "jog", "fig8"):
        jog = case.kind == "jog"
        lo, hi = case.speed_m_s or ((2.5, 3.5) if jog else (0.6, 1.6))
        speed = rng.uniform(lo, hi) * m
        if case.kind == "fig8":
            radius = rng.uniform(1.5, 3.0)
            w0 = speed.max() / radius
            loop = 2 * math.pi / max(w0, 1e-6)          # one full circle, then the other way round
            turn = w0 * np.tanh(3 * np.sin(math.pi * (t - case.still_s) / loop)) * (speed / max(speed.max(), 1e-9))
        elif jog:
            turn = zero.copy()
            tk = case.still_s + case.ramp_s + rng.uniform(1, 3)
            while tk < case.duration_s - 1:
                # a 90 deg turn in 1 s (90 deg/s on average, a raised-cosine rate peaking at 180 deg/s)
                seg = (t >= tk) & (t < tk + 1.0)
                turn[seg] += rng.choice([-1, 1]) * (math.pi / 2) * (1 - np.cos(2 * math.pi * (t[seg] - tk)))
                tk += rng.uniform(3, 6)
        else:
            turn = zero.copy()
            for _ in range(3):
                turn += rng.uniform(-0.25, 0.25) * np.sin(2 * math.pi * rng.uniform(1 / 30, 1 / 5) * t
                                                         + rng.uniform(0, 2 * math.pi))
            turn *= m
        course = psi0 + np.cumsum(turn) / F.FINE_HZ
        fs = rng.uniform(2.6, 3.2) if jog else rng.uniform(1.5, 2.2)
        bob = (rng.uniform(0.04, 0.08) if jog else rng.uniform(0.005, 0.04)) * m
        z = 1.2 + bob * np.sin(2 * math.pi * fs * t)
        look = rng.uniform(0, 40) * DEG * m * np.sin(2 * math.pi * rng.uniform(0.05, 0.3) * t + rng.uniform(0, 6))
        pitch = (rng.uniform(-10, 10) * DEG + rng.uniform(0, 8) * DEG * m
                 * np.sin(2 * math.pi * rng.uniform(0.05, 0.3) * t + rng.uniform(0, 6)))
        roll = rng.uniform(-5, 5) * DEG + rng.uniform(2, 6) * DEG * m * np.sin(math.pi * fs * t)
        yaw = course + look
        vh = np.stack([speed * np.cos(course), speed * np.sin(course)], 1)
        if case.kind == "table":
            # set down: level on the table 0.45 m lower, turned by up to 90 deg; picked up the same way
            down = still * (t > case.still_s + case.ramp_s)
            z = z - 0.45 * down
            pitch = pitch * (1 - down) + rng.uniform(-1, 1) * DEG * down
            roll = roll * (1 - down) + rng.uniform(-1, 1) * DEG * down
            yaw = yaw + rng.uniform(-90, 90) * DEG * down
        else:
            # standing: hand sway/tremor (position and a matching small rotation) and a slow creep
            amp = math.exp(rng.uniform(math.log(case.sway_mm[0]), math.log(case.sway_mm[1]))) * 1e-3
            sway = still if case.start_sway else still * (t > case.still_s + case.ramp_s)
            d = np.stack([_sines(t, rng, amp, case.sway_hz) for _ in range(3)], 1) * sway[:, None]
            vh = vh + np.gradient(d[:, :2], 1 / F.FINE_HZ, axis=0)
            z = z + d[:, 2]
            yaw = yaw + _sines(t, rng, amp / 0.5, case.sway_hz) * sway   # a 0.5 m arm about the wrist
            pitch = pitch + _sines(t, rng, amp / 0.5, case.sway_hz) * sway
            if case.creep_m_s > 0:
                c = rng.uniform(-math.pi, math.pi)
                inside = still * (t > case.still_s + case.ramp_s)
                vh = vh + case.creep_m_s * inside[:, None] * np.array([math.cos(c), math.sin(c)])
    elif case.kind == "glide":
        # a trolley pushed straight on a smooth floor: constant speed, a slight wander, small vibration
        lo, hi = case.speed_m_s or (0.3, 1.0)
        speed = rng.uniform(lo, hi) * m
        course = psi0 + 2 * DEG * np.sin(2 * math.pi * t / rng.uniform(20, 60) + rng.uniform(0, 6))
        vr, va = (rng.uniform(0.5, 1.5) * x for x in case.vib)
        f_r = rng.uniform(8, 20, 3)
        th = [vr / (2 * math.pi * f) * m * np.sin(2 * math.pi * f * t + rng.uniform(0, 6)) for f in f_r]
        f_a = rng.uniform(10, 30)
        z = 0.8 + va / (2 * math.pi * f_a) ** 2 * m * np.sin(2 * math.pi * f_a * t)
        yaw, pitch, roll = course + th[0], th[1], th[2]
        vh = np.stack([speed * np.cos(course), speed * np.sin(course)], 1)
    else:
        raise ValueError(case.kind)
    return F.kinematics(t, vh, z, yaw, pitch, roll, rng)


def imu_error(case: AdvCase, seed: int):
    """The hook for estfamily.simulate: scale factors, misalignment and a gyro bias step (None when none)."""
    if not (case.scale_ppm or case.misalign_mrad or case.gyro_step):
        return None
    rng = np.random.default_rng([seed, 1516])

    def triad():
        s = rng.choice([-1.0, 1.0], 3) * rng.uniform(0.5, 1.0, 3) * case.scale_ppm * 1e-6
        mis = rng.uniform(-1, 1, (3, 3)) * case.misalign_mrad * 1e-3
        np.fill_diagonal(mis, 0.0)
        return np.eye(3) + np.diag(s) + mis

    mg, ma = triad(), triad()
    step = None
    if case.gyro_step:
        u = rng.standard_normal(3)
        ramp = case.gyro_step[2] if len(case.gyro_step) > 2 else 0.0
        step = (case.gyro_step[0], u / np.linalg.norm(u) * case.gyro_step[1] * DEG, ramp)

    def apply(t_s, dth, dv):
        dth, dv = dth @ mg.T, dv @ ma.T
        if step is not None:
            k = np.clip((t_s - step[0]) / step[2], 0, 1) if step[2] > 0 else (t_s >= step[0]).astype(float)
            dth = dth + k[:, None] * step[1][None, :] / F.IMU_HZ
        return dth, dv

    return apply


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fix_error(case: AdvCase, seed: int):
    """The hook for estfamily.simulate: the camera's lever arm, outliers, a noise above the stated one."""
    if not (case.outliers or case.noise_factor != 1.0 or case.lever_m):
        return None
    if case.lever_m and case.fix_attitude == "none":
        raise ValueError("a lever arm needs fixes with attitude (rigsync-tags moves the camera centre with it)")
    rng = np.random.default_rng([seed, 1517])
    lever = np.array(case.lever_m or (0.0, 0.0, 0.0), float)
    sig2 = np.diag([0.015, 0.015, 0.02]) ** 2     # estfamily's stated fix noise

    def apply(t_s, p, R, noise, R_fix, cov_att):
        cam = p + R @ lever + noise * case.noise_factor
        if rng.uniform() < case.outliers:
            u = rng.standard_normal(3)
            cam = cam + u / np.linalg.norm(u) * rng.uniform(*case.outlier_m)
        if not lever.any():
            return cam, sig2
        v = R_fix @ lever
        return cam - v, sig2 + skew(v) @ cov_att @ skew(v).T

    return apply


def rig_extra(case: AdvCase) -> str:
    if not case.lever_m:
        return ""
    return "camera: {p_cam_in_body_m: [%s]}\n" % ", ".join(repr(float(x)) for x in case.lever_m)


def run(case: AdvCase, seed: int, workdir: str | None = None, keep: bool = False) -> dict:
    """estfamily.run with this family's trajectory, IMU and fix errors and rig file."""
    return F.run(case, seed, workdir, rig_extra=rig_extra(case), keep=keep,
                 traj=trajectory, imu_error=imu_error(case, seed), fix_error=fix_error(case, seed))


def misses_detail(r: dict, tol: float = F.TOL_M):
    """The worst reliable pose beyond the tolerance: (t_s, error, stated 2DRMS, first miss t_s, count), or None."""
    bad = (r["h"] > tol) & r["reliable"]
    if not bad.any():
        return None
    i = np.nonzero(bad)[0]
    k = i[np.argmax(r["h"][i])]
    drms2 = 2 * math.sqrt(max(0.0, float(np.trace(r["cov_h"][k]))))
    return float(r["t_s"][k]), float(r["h"][k]), drms2, float(r["t_s"][i[0]]), int(len(i))
