"""Allan deviation per IMU axis, and angle/velocity random walk, bias instability and rate random walk read off it."""
from __future__ import annotations

import math

import numpy as np

G_STANDARD_M_S2 = 9.80665


def allan_deviation(rate: np.ndarray, dt_s: float, taus_per_decade: int = 10,
                    min_clusters: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """(tau_s, adev) of the overlapping Allan deviation of a rate signal sampled every dt_s: allantools.oadev
    at taus_per_decade cluster sizes per decade, up to a ninth of the record (measured on one hour of 200 Hz:
    the same values as a cumulative-sum version to 1e-13, 0.37 s against 0.40 s)."""
    import allantools
    rate = np.asarray(rate, np.float64)
    n = len(rate)
    m_max = max(1, (n - 1) // min_clusters)
    ms = np.unique(np.round(np.logspace(0, math.log10(m_max), int(taus_per_decade * math.log10(max(m_max, 10))) + 1)))
    ms = ms[2 * ms < n + 1].astype(np.int64)
    if len(ms) == 0:
        return np.zeros(0), np.zeros(0)
    taus, adev, _, _ = allantools.oadev(rate, rate=1.0 / dt_s, data_type="freq", taus=ms * dt_s)
    return np.asarray(taus, np.float64), np.asarray(adev, np.float64)


def read_noise_terms(tau: np.ndarray, adev: np.ndarray) -> dict[str, float]:
    """White-noise density N (unit*sqrt(s)), bias instability B, its tau, and rate random walk K from the curve."""
    lt, la = np.log10(tau), np.log10(adev)
    slope = np.gradient(la, lt)
    kmin = int(np.argmin(adev))
    # N: where the curve falls at -1/2 (white noise), on the short-tau side of the minimum
    sel = (slope < -0.35) & (slope > -0.65) & (np.arange(len(tau)) <= kmin)
    if not sel.any():
        sel = np.arange(len(tau)) < max(3, kmin // 2)
    n_white = float(np.median(adev[sel] * np.sqrt(tau[sel])))
    b = float(adev[kmin] / 0.664)
    # K: where the curve rises at +1/2, on the long-tau side
    sel = (slope > 0.35) & (slope < 0.65) & (np.arange(len(tau)) > kmin)
    k_rrw = float(np.median(adev[sel] * np.sqrt(3.0 / tau[sel]))) if sel.any() else None
    return {"white_density": n_white, "bias_instability": b, "bias_tau_s": float(tau[kmin]), "rate_random_walk": k_rrw,
            "bias_at_curve_end": bool(kmin >= len(tau) - 2)}


def analyse(t_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> dict:
    """Per-axis curves and noise terms for gyro (rad/s) and accel (m/s^2)."""
    dt = float(np.median(np.diff(t_ns))) / 1e9
    out = {"rate_hz": 1.0 / dt, "duration_s": float((t_ns[-1] - t_ns[0]) / 1e9), "axes": {}, "curves": {}}
    for name, data in (("gyro", gyro), ("accel", accel)):
        for k, ax in enumerate("xyz"):
            tau, ad = allan_deviation(data[:, k], dt)
            terms = read_noise_terms(tau, ad)
            out["curves"][f"{name}_{ax}"] = (tau, ad)
            if name == "gyro":
                terms.update(arw_deg_sqrt_h=terms["white_density"] * 180 / math.pi * 60,
                             bias_instability_deg_h=terms["bias_instability"] * 180 / math.pi * 3600,
                             rrw_deg_h_sqrt_h=(terms["rate_random_walk"] * 180 / math.pi * 3600 * 60
                                               if terms["rate_random_walk"] is not None else None))
            else:
                terms.update(vrw_m_s_sqrt_h=terms["white_density"] * 60,
                             bias_instability_mg=terms["bias_instability"] / G_STANDARD_M_S2 * 1e3,
                             rrw_m_s2_sqrt_s=terms["rate_random_walk"])
            out["axes"][f"{name}_{ax}"] = terms
    out["warnings"] = record_warnings(out)
    return out


# a bias instability is read at the curve's minimum; the curve ends at a ninth of the record
LONG_RECORD_S = 3600.0


def record_warnings(res: dict) -> list[str]:
    """What the record's length makes unreliable: a minimum at the curve's end is the record running out, not a
    bias instability (nor is there a rate random walk to read); under an hour both are at best rough."""
    dur = res["duration_s"]
    ends = sorted(k for k, v in res["axes"].items() if v["bias_at_curve_end"])
    out = []
    if ends:
        tau_end = max(float(res["curves"][k][0][-1]) for k in ends)
        out.append(f"the record is {dur:.0f} s: the Allan curves of {', '.join(ends)} still fall at their end "
                   f"(tau {tau_end:.3g} s, a ninth of the record): their 'bias instability' is only an upper bound "
                   f"and no rate random walk can be read; record a static hour or more")
    elif dur < LONG_RECORD_S:
        out.append(f"the record is {dur:.0f} s (under an hour): bias instability and rate random walk are rough")
    return out


def estimator_noise_file(res: dict) -> dict:
    """The `imu:` block the estimator's tuning file takes (worst axis of each sensor)."""
    g = [res["axes"][f"gyro_{a}"] for a in "xyz"]
    a = [res["axes"][f"accel_{a}"] for a in "xyz"]
    gb = max(g, key=lambda t: t["bias_instability"])
    ab = max(a, key=lambda t: t["bias_instability"])
    return {"imu": {
        "rate_hz": round(res["rate_hz"], 3),
        "arw_deg_sqrt_h": max(t["arw_deg_sqrt_h"] for t in g),
        "vrw_m_s_sqrt_h": max(t["vrw_m_s_sqrt_h"] for t in a),
        "gyro_bias_instability_deg_h": gb["bias_instability_deg_h"],
        "gyro_bias_tau_s": gb["bias_tau_s"],
        "accel_bias_instability_mg": ab["bias_instability_mg"],
        "accel_bias_tau_s": ab["bias_tau_s"],
    }}


def plot(res: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(12, 5))
    for ax, name, unit in ((axs[0], "gyro", "rad/s"), (axs[1], "accel", "m/s^2")):
        for a in "xyz":
            tau, ad = res["curves"][f"{name}_{a}"]
            t = res["axes"][f"{name}_{a}"]
            ax.loglog(tau, ad, label=f"{a}")
            ax.loglog(tau, t["white_density"] / np.sqrt(tau), ":", lw=0.8)
            ax.plot([t["bias_tau_s"]], [t["bias_instability"] * 0.664], "o", ms=4)
        ax.set_xlabel("tau, s")
        ax.set_ylabel(f"Allan deviation, {unit}")
        ax.set_title(f"{name}: dotted = white noise line, dot = bias instability")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
