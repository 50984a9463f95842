"""DMU-11-class IMU error model: turns a trajectory into delta-angles/delta-velocities with errors.

The default figures are ASSUMPTIONS for a MEMS IMU of the DMU-11's class, not datasheet values:
ARW 0.4 deg/sqrt(h), gyro bias instability 10 deg/h, VRW 0.05 m/s/sqrt(h), accelerometer bias
instability 0.05 mg (both instabilities as first-order Gauss-Markov processes with a 300 s correlation
time), turn-on biases of 100 deg/h and 1 mg (1 sigma), scale factors of 300 ppm (1 sigma) on every axis.
The Earth model (WGS84 normal gravity by Somigliana with the second-order height correction, Earth rate)
matches what the estimator takes from GeographicLib to well below the sensor noise.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .trajectory import Trajectory

OMEGA_IE = 7.292115e-5        # WGS84 Earth rotation rate, rad/s
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_GM = 3.986004418e14
GAMMA_E = 9.7803253359        # normal gravity at the equator, m/s^2
SOMIGLIANA_K = 0.00193185265241
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_M = OMEGA_IE ** 2 * WGS84_A ** 2 * (WGS84_A * (1 - WGS84_F)) / WGS84_GM


def normal_gravity(lat_deg: float, alt_m: float) -> float:
    """WGS84 normal gravity magnitude at latitude and ellipsoidal height, m/s^2 (pointing down)."""
    s2 = np.sin(np.radians(lat_deg)) ** 2
    g0 = GAMMA_E * (1 + SOMIGLIANA_K * s2) / np.sqrt(1 - WGS84_E2 * s2)
    return g0 * (1 - 2.0 / WGS84_A * (1 + WGS84_F + WGS84_M - 2 * WGS84_F * s2) * alt_m
                 + 3.0 * alt_m ** 2 / WGS84_A ** 2)


def earth_rate_site(lat_deg: float) -> np.ndarray:
    lat = np.radians(lat_deg)
    return np.array([0.0, OMEGA_IE * np.cos(lat), OMEGA_IE * np.sin(lat)])


@dataclass
class ImuErrors:
    """Error figures (defaults: DMU-11-class assumptions, see the module text)."""
    rate_hz: float = 200.0
    arw_deg_sqrt_h: float = 0.4
    vrw_m_s_sqrt_h: float = 0.05
    gyro_bias_instability_deg_h: float = 10.0
    accel_bias_instability_mg: float = 0.05
    bias_tau_s: float = 300.0
    gyro_turn_on_deg_h: float = 100.0
    accel_turn_on_mg: float = 1.0
    scale_ppm: float = 300.0


@dataclass
class ImuSamples:
    t_s: np.ndarray            # sample instants (end of each interval), s from the trajectory start
    dtheta_rad: np.ndarray     # (n, 3) measured delta-angles
    dvel_m_s: np.ndarray       # (n, 3) measured delta-velocities
    gyro_bias_rad_s: np.ndarray   # (n, 3) true biases
    accel_bias_m_s2: np.ndarray
    gyro_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    index: np.ndarray = None   # fine-grid index of each sample instant


def _gauss_markov(rng, n, dt, sigma, tau, x0):
    """First-order Gauss-Markov sequences (n, 3), vectorised (chunked so phi^-k stays bounded)."""
    phi = np.exp(-dt / tau)
    q = sigma * np.sqrt(1 - phi * phi)
    w = rng.standard_normal((n, 3)) * q
    out = np.empty((n, 3))
    chunk = max(1, int(tau / dt))
    x = np.asarray(x0, float)
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        k = np.arange(e - s)[:, None]
        # x_k = phi^(k+1) x + sum_j phi^(k-j) w_j
        out[s:e] = phi ** (k + 1.0) * x + phi ** k * np.cumsum(w[s:e] * phi ** (-k), axis=0)
        x = out[e - 1]
    return out


def synthesize(traj: Trajectory, lat_deg: float = 45.0, alt_m: float = 200.0, errors: dict | None = None, seed: int = 0,
               perfect: bool = False) -> dict:
    """IMU samples at errors.rate_hz from a trajectory on a fine grid (an integer multiple of the rate)."""
    errors = errors or ImuErrors()
    rng = np.random.default_rng([seed, 11])
    fine_hz = 1.0 / traj.dt_s
    m = int(round(fine_hz / errors.rate_hz))
    if abs(m * errors.rate_hz - fine_hz) > 1e-6 * fine_hz:
        raise ValueError(f"fine rate {fine_hz} Hz is not a multiple of the IMU rate {errors.rate_hz} Hz")
    R = traj.R_site_from_body
    w_ie = earth_rate_site(lat_deg)
    g = np.array([0.0, 0.0, -normal_gravity(lat_deg, alt_m)])
    # true rate w.r.t. inertial space and specific force, body axes, on the fine grid
    w_ib = traj.w_body_rad_s + np.einsum("nji,j->ni", R, w_ie)
    f_site = traj.a_m_s2 - g + 2.0 * np.cross(w_ie, traj.v_m_s)
    f_b = np.einsum("nji,nj->ni", R, f_site)
    n = (len(traj.t_s) - 1) // m
    dt_f = traj.dt_s

    def integrate(x):
        tr = 0.5 * (x[1:] + x[:-1]) * dt_f
        return tr[: n * m].reshape(n, m, 3).sum(axis=1)

    dth = integrate(w_ib)
    dv = integrate(f_b)
    dt = 1.0 / errors.rate_hz
    idx = (np.arange(n) + 1) * m
    out = ImuSamples(t_s=traj.t_s[idx], dtheta_rad=dth, dvel_m_s=dv,
                     gyro_bias_rad_s=np.zeros((n, 3)), accel_bias_m_s2=np.zeros((n, 3)), index=idx)
    if perfect:
        return out
    d2r = np.pi / 180.0
    bg0 = rng.standard_normal(3) * errors.gyro_turn_on_deg_h * d2r / 3600.0
    ba0 = rng.standard_normal(3) * errors.accel_turn_on_mg * 1e-3 * 9.80665
    sg = rng.standard_normal(3) * errors.scale_ppm * 1e-6
    sa = rng.standard_normal(3) * errors.scale_ppm * 1e-6
    bg_in = _gauss_markov(rng, n, dt, errors.gyro_bias_instability_deg_h * d2r / 3600.0, errors.bias_tau_s, np.zeros(3))
    ba_in = _gauss_markov(rng, n, dt, errors.accel_bias_instability_mg * 1e-3 * 9.80665, errors.bias_tau_s, np.zeros(3))
    bg = bg0 + bg_in
    ba = ba0 + ba_in
    arw = errors.arw_deg_sqrt_h * d2r / 60.0
    vrw = errors.vrw_m_s_sqrt_h / 60.0
    out.dtheta_rad = (1 + sg) * dth + bg * dt + rng.standard_normal((n, 3)) * arw * np.sqrt(dt)
    out.dvel_m_s = (1 + sa) * dv + ba * dt + rng.standard_normal((n, 3)) * vrw * np.sqrt(dt)
    out.gyro_bias_rad_s = bg
    out.accel_bias_m_s2 = ba
    out.gyro_scale = sg
    out.accel_scale = sa
    return out
