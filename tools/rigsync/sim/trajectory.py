"""Rig trajectories for the simulator (static, hand-held walk, trolley circle, rocked on its stand), vectorised and
seeded.

A trajectory is sampled on a fine time grid (default 1 kHz) and gives, in the site frame (ENU):
position p (m), velocity v (m/s), acceleration a (m/s^2), attitude as rotation matrices
R_site_from_body (body axes: x forward, y left, z up) and the body angular rate w.r.t. the site frame
(rad/s, body axes). Velocities and accelerations are analytic; the position integrates the velocity,
so the three are consistent to the integration order.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

FINE_RATE_HZ = 1000.0


def _smoothstep(x):
    """0 -> 1 with zero slope and curvature at both ends (quintic)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)


def _dsmoothstep(x):
    inside = (x > 0.0) & (x < 1.0)
    x = np.clip(x, 0.0, 1.0)
    return np.where(inside, 30.0 * x * x * (1.0 - x) * (1.0 - x), 0.0)


def rot_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), shape (N, 3, 3)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(np.shape(yaw) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def body_rate_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray, dyaw: np.ndarray, dpitch: np.ndarray,
                  droll: np.ndarray) -> np.ndarray:
    """Body angular rate (w.r.t. the site frame) for ZYX Euler angles and their rates, shape (N, 3)."""
    sp, cp = np.sin(pitch), np.cos(pitch)
    sr, cr = np.sin(roll), np.cos(roll)
    return np.stack([droll - dyaw * sp,
                     dpitch * cr + dyaw * cp * sr,
                     -dpitch * sr + dyaw * cp * cr], axis=-1)


def _cumtrapz(y, dt):
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0)
    return out


class Trajectory:
    """Sampled trajectory: t_s, p_m, v_m_s, a_m_s2, R_site_from_body, w_body_rad_s (all on the fine grid)."""

    def __init__(self, name: str, t_s: np.ndarray, p_m: np.ndarray, v_m_s: np.ndarray, a_m_s2: np.ndarray,
                 yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray, dyaw: np.ndarray, dpitch: np.ndarray,
                 droll: np.ndarray, moving: np.ndarray) -> None:
        self.name = name
        self.t_s = t_s
        self.p_m = p_m
        self.v_m_s = v_m_s
        self.a_m_s2 = a_m_s2
        self.R_site_from_body = rot_zyx(yaw, pitch, roll)
        self.w_body_rad_s = body_rate_zyx(yaw, pitch, roll, dyaw, dpitch, droll)
        self.moving = moving          # bool per sample: the rig is in motion
        self.dt_s = t_s[1] - t_s[0]


def _grid(duration_s, rate_hz):
    n = int(round(duration_s * rate_hz)) + 1
    return np.arange(n) / rate_hz


def static(duration_s: float = 30.0, seed: int = 0, rate_hz: float = FINE_RATE_HZ, yaw_deg: float = 30.0) -> Trajectory:
    """The rig at rest on a stand: a fixed pose."""
    t = _grid(duration_s, rate_hz)
    n = len(t)
    z = np.zeros(n)
    p = np.tile([1.0, 2.0, 1.2], (n, 1))
    yaw = np.full(n, np.radians(yaw_deg))
    return Trajectory("static", t, p, np.zeros((n, 3)), np.zeros((n, 3)), yaw, z + 0.01, z - 0.02, z, z, z,
                      np.zeros(n, bool))


def walk(duration_s: float = 40.0, seed: int = 0, rate_hz: float = FINE_RATE_HZ, speed_m_s: float = 1.4,
         still_s: float = 2.0, bob_m: float = 0.02, step_hz: float = 1.8, looks: Sequence | None = None) -> Trajectory:
    """Hand-held walk: still for still_s, then 1.4 m/s along a smoothly turning path with a vertical bob,
    turning the body (not the path) to look at flanges now and then."""
    rng = np.random.default_rng(seed)
    t = _grid(duration_s, rate_hz)
    ramp_s = 1.5
    k = _smoothstep((t - still_s) / ramp_s)
    dk = _dsmoothstep((t - still_s) / ramp_s) / ramp_s
    # path heading: a smooth random turn rate, zero while still
    psi0 = rng.uniform(-np.pi, np.pi)
    amps = rng.uniform(0.08, 0.25, 3)
    freqs = rng.uniform(0.03, 0.12, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    turn = sum(a * np.sin(2 * np.pi * f * t + ph) for a, f, ph in zip(amps, freqs, phases))
    r = k * turn                           # path turn rate, rad/s
    psi = psi0 + _cumtrapz(r, 1.0 / rate_hz)
    s = speed_m_s * k
    ds = speed_m_s * dk
    c, sn = np.cos(psi), np.sin(psi)
    v = np.zeros((len(t), 3))
    a = np.zeros((len(t), 3))
    v[:, 0], v[:, 1] = s * c, s * sn
    a[:, 0] = ds * c - s * r * sn
    a[:, 1] = ds * sn + s * r * c
    # vertical bob while walking
    w = 2 * np.pi * step_hz
    v[:, 2] = bob_m * (dk * np.sin(w * t) + k * w * np.cos(w * t))
    ddk = np.gradient(dk, 1.0 / rate_hz)
    a[:, 2] = bob_m * (ddk * np.sin(w * t) + 2 * dk * w * np.cos(w * t) - k * w * w * np.sin(w * t))
    p = _cumtrapz(v, 1.0 / rate_hz) + np.array([0.0, 0.0, 1.4])
    # looks: body yaw turns away from the path and back (a flange to the side)
    if looks is None:
        n_looks = max(1, int((duration_s - still_s) / 12.0))
        starts = still_s + 3.0 + np.arange(n_looks) * 12.0 + rng.uniform(0, 4.0, n_looks)
        looks = [(st, rng.choice([-1, 1]) * np.radians(rng.uniform(40, 75)), rng.uniform(2.0, 3.0)) for st in starts]
    look = np.zeros(len(t))
    dlook = np.zeros(len(t))
    for st, ang, dur in looks:
        x = (t - st) / dur
        # out and back: sin^2 bump, smooth at both ends
        inside = (x > 0) & (x < 1)
        look += np.where(inside, ang * np.sin(np.pi * x) ** 2, 0.0)
        dlook += np.where(inside, ang * np.pi / dur * np.sin(2 * np.pi * x), 0.0)
    yaw = psi + look
    dyaw = r + dlook
    # hand-held sway: pitch with the steps, roll at half the step rate
    pitch = np.radians(-5.0) + k * np.radians(1.5) * np.sin(w * t + 0.3)
    dpitch = np.radians(1.5) * (dk * np.sin(w * t + 0.3) + k * w * np.cos(w * t + 0.3))
    roll = k * np.radians(1.5) * np.sin(0.5 * w * t)
    droll = np.radians(1.5) * (dk * np.sin(0.5 * w * t) + k * 0.5 * w * np.cos(0.5 * w * t))
    return Trajectory("walk", t, p, v, a, yaw, pitch, roll, dyaw, dpitch, droll, t > still_s)


def trolley_circle(duration_s: float = 60.0, seed: int = 0, rate_hz: float = FINE_RATE_HZ, diameter_m: float = 8.0,
                   speed_m_s: float = 0.5, still_s: float = 5.0, centre_m: tuple[float, float] = (0.0, 0.0),
                   height_m: float = 1.0) -> Trajectory:
    """Trolley pushed around a circle of 8 m diameter (around a square of crates), counter-clockwise,
    body x along the path, still for still_s first. Slight floor vibration in pitch and roll."""
    rng = np.random.default_rng(seed)
    t = _grid(duration_s, rate_hz)
    R = diameter_m / 2.0
    ramp_s = 3.0
    k = _smoothstep((t - still_s) / ramp_s)
    dk = _dsmoothstep((t - still_s) / ramp_s) / ramp_s
    s = speed_m_s * k
    ds = speed_m_s * dk
    theta0 = rng.uniform(-np.pi, np.pi)
    theta = theta0 + _cumtrapz(s / R, 1.0 / rate_hz)
    dtheta = s / R
    ct, st = np.cos(theta), np.sin(theta)
    n = len(t)
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    a = np.zeros((n, 3))
    p[:, 0] = centre_m[0] + R * ct
    p[:, 1] = centre_m[1] + R * st
    p[:, 2] = height_m
    v[:, 0], v[:, 1] = -s * st, s * ct
    a[:, 0] = -ds * st - s * dtheta * ct
    a[:, 1] = ds * ct - s * dtheta * st
    yaw = theta + np.pi / 2
    dyaw = dtheta
    f1, f2 = rng.uniform(3.0, 5.0, 2)
    amp = np.radians(0.2)
    pitch = k * amp * np.sin(2 * np.pi * f1 * t)
    dpitch = amp * (dk * np.sin(2 * np.pi * f1 * t) + k * 2 * np.pi * f1 * np.cos(2 * np.pi * f1 * t))
    roll = k * amp * np.sin(2 * np.pi * f2 * t + 1.0)
    droll = amp * (dk * np.sin(2 * np.pi * f2 * t + 1.0) + k * 2 * np.pi * f2 * np.cos(2 * np.pi * f2 * t + 1.0))
    return Trajectory("trolley", t, p, v, a, yaw, pitch, roll, dyaw, dpitch, droll, t > still_s)


def rock(duration_s: float = 40.0, seed: int = 0, rate_hz: float = FINE_RATE_HZ, amp_deg: float = 8.0,
         still_s: float = 2.0) -> Trajectory:
    """The rig on its stand rocked by hand about all three axes (0.6-1.6 Hz, about amp_deg each), still for still_s
    first: the motion `rigsync calibrate latency` asks for (angular acceleration on every axis)."""
    rng = np.random.default_rng(seed)
    t = _grid(duration_s, rate_hz)
    n = len(t)
    ramp_s = 2.0
    k = _smoothstep((t - still_s) / ramp_s)
    dk = _dsmoothstep((t - still_s) / ramp_s) / ramp_s
    f = rng.uniform(0.6, 1.6, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    amp = np.radians(amp_deg) * rng.uniform(0.7, 1.0, 3)
    ang, dang = [], []
    for i in range(3):
        s_ = np.sin(2 * np.pi * f[i] * t + ph[i])
        c_ = np.cos(2 * np.pi * f[i] * t + ph[i])
        ang.append(amp[i] * k * s_)
        dang.append(amp[i] * (dk * s_ + k * 2 * np.pi * f[i] * c_))
    yaw = np.radians(30.0) + ang[0]
    p = np.tile([1.0, 2.0, 1.2], (n, 1))
    z3 = np.zeros((n, 3))
    return Trajectory("rock", t, p, z3, z3.copy(), yaw, ang[1], ang[2], dang[0], dang[1], dang[2], t > still_s)


TRAJECTORIES = {"static": static, "walk": walk, "trolley": trolley_circle, "rock": rock}


def make(name: str, duration_s: float, seed: int = 0, **kw: float) -> Trajectory:
    if name not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r} (known: {', '.join(TRAJECTORIES)})")
    return TRAJECTORIES[name](duration_s=duration_s, seed=seed, **kw)
