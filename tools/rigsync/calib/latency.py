"""The IMU's delivery latency on the rig: its t_ns against a reference on GPS time (the INS's rotation rates).

Passive sync finds the least delivery delay of the serial path, not zero: the floor stays in every IMU t_ns. The
INS stamps its outputs with its own validity time on GPS time, so while the rig rotates the INS's rates and the
IMU's are the same signal, the IMU's shifted by the floor. The fit: INS rate(t) = A imu rate(t + tau) + b, A a
3x3 matrix (the mounting rotation, scale), b a bias, tau the latency (the IMU's t_ns are tau late). The IMU rate
is its delta angle over the sample interval ending at t_ns (dtheta / dt at t_ns - dt / 2), so the sensor's
integration is not mistaken for latency.

The uncertainty is the larger of the fit's formal one and the scatter of the latency over segments of the log
(the formal one trusts white residuals, which filtered INS rates are not). Only angular acceleration carries
information on tau: a rig standing still, or turning at a constant rate, gives none, and the fit refuses.
"""
from __future__ import annotations

import math

import numpy as np

# the least rms angular acceleration (over the samples used) the fit accepts, rad/s^2
MIN_ANG_ACCEL_RAD_S2 = 0.5
SEGMENTS = 8


class LatencyError(ValueError):
    """The log cannot give a latency (no channel, no overlap, no motion)."""


def read_log(path: str, imu_channel: str = "IMU", ins_channel: str = "INS") -> dict:
    """IMU (t_ns, dtheta, sync), INS (t_ns, rates, sync) and the IMU service's last HEALTH extras."""
    import lcm

    import rigsync
    rigsync.require_types()
    it, ith, isy, jt, jw, jsy, jown = [], [], [], [], [], [], []
    extras = {}
    for ev in lcm.EventLog(path, "r"):
        try:
            if ev.channel == imu_channel:
                m = rigsync.imu_t.decode(ev.data)
                it.append(m.header.t_ns)
                ith.append(m.dtheta_rad)
                isy.append(m.header.sync)
            elif ev.channel == ins_channel:
                m = rigsync.ins_t.decode(ev.data)
                if m.valid and not m.valid & rigsync.ins_t.VALID_RATE:
                    continue
                jt.append(m.header.t_ns)
                jw.append(m.rate_rad_s)
                jsy.append(m.header.sync)
                jown.append(bool(m.ins_time))
            elif ev.channel == "HEALTH":
                h = rigsync.health_t.decode(ev.data)
                if h.channel == imu_channel:
                    extras = dict(zip(h.extra_names, h.extra_values))
        except ValueError:
            continue
    if len(it) < 100:
        raise LatencyError(f"{path}: {len(it)} {imu_channel} messages: too few for a latency")
    if len(jt) < 50:
        raise LatencyError(f"{path}: {len(jt)} {ins_channel} messages with rotation rates: too few for a latency")
    return {"imu_t_ns": np.array(it, np.int64), "imu_dtheta": np.array(ith, float), "imu_sync": np.array(isy),
            "ins_t_ns": np.array(jt, np.int64), "ins_rate": np.array(jw, float), "ins_sync": np.array(jsy),
            "ins_own_time": float(np.mean(jown)), "health": extras}


# the IMU's rates are smoothed over this many samples (centred: no delay) before they are compared and
# differentiated: the gyro's white noise differentiated would swamp the angular acceleration
SMOOTH_SAMPLES = 5


def _imu_rates(t_ns, dtheta):
    """Rate samples at the middle of each sample interval, smoothed (centred boxcar), and the interval."""
    dt = np.median(np.diff(t_ns)) * 1e-9
    g = dtheta / dt
    kern = np.ones(SMOOTH_SAMPLES) / SMOOTH_SAMPLES
    pad = SMOOTH_SAMPLES // 2
    gp = np.pad(g, ((pad, pad), (0, 0)), mode="edge")
    gs = np.stack([np.convolve(gp[:, k], kern, mode="valid") for k in range(3)], axis=1)
    return t_ns - int(round(dt * 0.5e9)), gs, dt


def _solve(w_ins, g):
    """Least squares w_ins = g A^T + b: (A, b, residuals)."""
    X = np.hstack([g, np.ones((len(g), 1))])
    coef, *_ = np.linalg.lstsq(X, w_ins, rcond=None)
    r = w_ins - X @ coef
    return coef[:3].T, coef[3], r


def _at(tq, ti, gi):
    return np.stack([np.interp(tq, ti, gi[:, k]) for k in range(3)], axis=1)


def _fit_tau(tq, w, ti, gi, dgi, tau0, A=None, b=None, iters=8):
    """Gauss-Newton on tau (s) from tau0; A, b re-solved each step unless given. (tau, A, b, residuals, J)."""
    tau = tau0
    fixed = A is not None
    for _ in range(iters):
        g = _at(tq + tau, ti, gi)
        if not fixed:
            A, b, r = _solve(w, g)
        else:
            r = w - g @ A.T - b
        J = _at(tq + tau, ti, dgi) @ A.T        # d(A g(t + tau)) / d tau
        jj = float(np.sum(J * J))
        if jj <= 0:
            break
        step = float(np.sum(J * r)) / jj
        tau += step
        if abs(step) < 1e-8:
            break
    g = _at(tq + tau, ti, gi)
    if not fixed:
        A, b, r = _solve(w, g)
    else:
        r = w - g @ A.T - b
    J = _at(tq + tau, ti, dgi) @ A.T
    return tau, A, b, r, J


def estimate(data: dict, max_lag_s: float = 0.05, locked_only: bool = True) -> dict:
    """The latency of the IMU's t_ns against the INS's, with its 1-sigma and what the motion gave."""
    t_ns, dth = data["imu_t_ns"], data["imu_dtheta"]
    tj, wj = data["ins_t_ns"], data["ins_rate"]
    if locked_only:
        ki, kj = data["imu_sync"] == 1, data["ins_sync"] == 1
        if ki.sum() < 100 or kj.sum() < 50:
            raise LatencyError("too few IMU or INS messages on GPS time (sync LOCKED): the latency is measured "
                               "against the INS on GPS time, so both need the PPS time base")
        t_ns, dth, tj, wj = t_ns[ki], dth[ki], tj[kj], wj[kj]
    order = np.argsort(t_ns)
    t_ns, dth = t_ns[order], dth[order]
    tr_ns, g, dt = _imu_rates(t_ns, dth)
    base = int(tr_ns[0])
    ti = (tr_ns - base) * 1e-9
    tq = (tj - base) * 1e-9
    ok = np.all(np.isfinite(wj), axis=1) & (tq > ti[0] + max_lag_s) & (tq < ti[-1] - max_lag_s)
    tq, w = tq[ok], wj[ok]
    if len(tq) < 50:
        raise LatencyError(f"only {len(tq)} INS rates overlap the IMU's span: too few for a latency")
    # the IMU rate's time derivative (central differences), for the fit's Jacobian
    dg = np.gradient(g, ti, axis=0)
    # the excitation: only angular acceleration tells a time shift
    acc_rms = float(np.sqrt(np.mean(np.sum(_at(tq, ti, dg) ** 2, axis=1))))
    rate_rms = float(np.sqrt(np.mean(np.sum(w ** 2, axis=1))))
    if acc_rms < MIN_ANG_ACCEL_RAD_S2:
        raise LatencyError(f"the rig hardly rotated (rms angular acceleration {acc_rms:.3f} rad/s^2, at least "
                           f"{MIN_ANG_ACCEL_RAD_S2} needed): rock or turn it about its axes while recording "
                           f"(a still rig, or a steady turn, carries no timing information)")
    # coarse: the least residual over the lag range, every 0.5 ms; then Gauss-Newton from there
    lags = np.arange(-max_lag_s, max_lag_s + 1e-12, 5e-4)
    ssr = [float(np.sum(_solve(w, _at(tq + lag, ti, g))[2] ** 2)) for lag in lags]
    k = int(np.argmin(ssr))
    tau, A, b, r, J = _fit_tau(tq, w, ti, g, dg, float(lags[k]))
    if abs(tau) > max_lag_s:
        raise LatencyError(f"the fit ran off the lag range (+-{max_lag_s * 1e3:.0f} ms): are IMU and INS on the "
                           f"same time base?")
    n = r.size
    s2 = float(np.sum(r ** 2)) / max(1, n - 13)
    sigma_formal = math.sqrt(s2 / float(np.sum(J * J)))
    # the scatter over segments of the log (A, b held): residuals of a filtered INS are not white. Segments that
    # carry little information (the rig still) are left out; the rest are weighed by their formal variance
    taus, ws = [], []
    for seg in np.array_split(np.arange(len(tq)), SEGMENTS):
        if len(seg) < 20:
            continue
        tk, _, _, rk, jk = _fit_tau(tq[seg], w[seg], ti, g, dg, tau, A, b, iters=6)
        jj = float(np.sum(jk * jk))
        if jj <= 0:
            continue
        var_k = float(np.sum(rk ** 2)) / max(1, rk.size - 1) / jj
        if var_k > (10.0 * sigma_formal) ** 2 * SEGMENTS:
            continue
        taus.append(tk)
        ws.append(1.0 / var_k)
    if len(taus) >= 3:
        taus, ws = np.array(taus), np.array(ws)
        mean = float(np.sum(ws * taus) / np.sum(ws))
        # the weighted mean's standard error from the segments' own scatter
        sigma_seg = math.sqrt(float(np.sum(ws * (taus - mean) ** 2)) / (len(taus) - 1) / float(np.sum(ws)))
    else:
        sigma_seg = float("inf")
    sigma = max(sigma_formal, sigma_seg if math.isfinite(sigma_seg) else sigma_formal * 3)
    U, S, Vt = np.linalg.svd(A)
    R = U @ Vt
    rot_deg = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2))))
    return {"latency_us": tau * 1e6, "sigma_us": sigma * 1e6, "sigma_formal_us": sigma_formal * 1e6,
            "sigma_segments_us": sigma_seg * 1e6, "segments": len(taus), "ins_samples": int(len(tq)),
            "imu_rate_hz": 1.0 / dt, "ang_accel_rms_rad_s2": acc_rms, "rate_rms_rad_s": rate_rms,
            "residual_rms_rad_s": float(np.sqrt(np.mean(r ** 2))), "ins_from_imu_rotation_deg": rot_deg,
            "ins_from_imu_scale": [float(x) for x in S]}


def calibrate_log(path: str, imu_channel: str = "IMU", ins_channel: str = "INS", max_lag_s: float = 0.05) -> dict:
    """The latency from a log, added to what the IMU service already took off (its HEALTH latency_ns): the
    --latency-us and --latency-sigma-us the service should run with."""
    data = read_log(path, imu_channel, ins_channel)
    res = estimate(data, max_lag_s)
    already_us = data["health"].get("latency_ns", 0) / 1e3
    res["log_latency_us"] = already_us
    # the reference: the INS's own GPS time (PPS and UTC on the INS) makes the latency absolute; INS outputs stamped
    # by rigsync's passive sync carry their own serial floor, and the latency is then the difference of the two
    res["ins_own_time_fraction"] = data["ins_own_time"]
    res["absolute"] = data["ins_own_time"] >= 0.5
    res["service_latency_us"] = already_us + res["latency_us"]
    # a calibrated floor is stated to the service as 3 sigma of the calibration, 5 us at least
    res["service_latency_sigma_us"] = max(5.0, 3.0 * res["sigma_us"])
    res = {k: (v if isinstance(v, (list, str)) else (int(v) if isinstance(v, (int, np.integer)) else float(v)))
           for k, v in res.items()}
    if res["service_latency_us"] < 0:
        raise LatencyError(f"{path}: the IMU's stamps come {-res['service_latency_us']:.0f} us early against the "
                           f"INS: a delivery latency cannot be negative (is the INS's own output delayed?)")
    return res


CONFIG_VAR = "RIGSYNC_DMU11_LATENCY"


def write_config(path: str, res: dict, var: str = CONFIG_VAR) -> str:
    """Sets var="--latency-us X --latency-sigma-us Y" in an environment file (/etc/default/rigsync: the unit
    passes $RIGSYNC_DMU11_LATENCY to rigsync-dmu11), keeping every other line; returns the line."""
    import os
    line = (f'{var}="--latency-us {res["service_latency_us"]:.1f} '
            f'--latency-sigma-us {res["service_latency_sigma_us"]:.1f}"')
    lines = []
    if os.path.exists(path):
        with open(path) as f:
            lines = f.read().splitlines()
    out, done = [], False
    for ln in lines:
        if ln.strip().startswith(var + "="):
            if not done:
                out.append(line)
                done = True
            continue
        out.append(ln)
    if not done:
        out += ["", "# the DMU-11's delivery latency, measured by `rigsync calibrate latency`", line]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(out) + "\n")
    os.replace(tmp, path)
    return line
