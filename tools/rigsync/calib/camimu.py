"""Camera-IMU calibration: rotation, gyro bias and scale, time offset, matching camera rotations with the gyro (LM)."""
from __future__ import annotations

import collections

import numpy as np

from .lm import levenberg_marquardt


# -- quaternions (w, x, y, z), vectorised over leading axes: scipy's Rotation underneath (scalar first)


def _R(q):
    from scipy.spatial.transform import Rotation
    q = np.asarray(q, np.float64)
    return Rotation.from_quat(q.reshape(-1, 4), scalar_first=True), q.shape


def _q(rot, shape):
    return rot.as_quat(scalar_first=True).reshape(shape)


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product (the rotation b, then a), broadcast over leading axes. Written out, not scipy's Rotation
    composition: measured on 2000 quaternions, 0.14 ms against 5.4 ms (the gyro integration multiplies 16 per
    pair at every LM step); the same products to 4e-16."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def q_from_rotvec(v: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    v = np.asarray(v, np.float64)
    return Rotation.from_rotvec(v.reshape(-1, 3)).as_quat(scalar_first=True).reshape(v.shape[:-1] + (4,))


def rotvec_from_q(q: np.ndarray) -> np.ndarray:
    """Rotation vector of q (the short way round). Written out, not scipy's as_rotvec: 4.6 ms a call of the fit
    against well under 1 ms (it runs 275 times in a cam-imu fit); the same vectors to 1e-15."""
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    th = 2 * np.arctan2(s, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(s > 1e-12, th / np.where(s > 0, s, 1), 2.0)
    return q[..., 1:] * k


def q_to_matrix(q: np.ndarray) -> np.ndarray:
    r, shape = _R(q)
    m = r.as_matrix()
    return m[0] if len(shape) == 1 else m.reshape(shape[:-1] + (3, 3))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    q, v = np.asarray(q, np.float64), np.asarray(v, np.float64)
    shape = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    r, _ = _R(np.broadcast_to(q, shape + (4,)))
    return r.apply(np.array(np.broadcast_to(v, shape + (3,)).reshape(-1, 3))).reshape(shape + (3,))


# -- the fit


class GyroIntegrator:
    """Body rotation between pairs of IMU times from the corrected gyro, vectorised over the pairs."""

    def __init__(self, t_imu_s: np.ndarray, gyro: np.ndarray, substeps: int = 16) -> None:
        self.t = t_imu_s
        self.g = gyro
        self.m = substeps

    def delta(self, ta: np.ndarray, tb: np.ndarray, bias: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """q of body(tb) in body(ta) for every pair, rates (g - bias) / (1 + scale), midpoint sub-steps."""
        m = self.m
        frac = (np.arange(m) + 0.5) / m
        tm = ta[:, None] + (tb - ta)[:, None] * frac[None, :]
        h = ((tb - ta) / m)[:, None]
        w = np.stack([np.interp(tm, self.t, self.g[:, k]) for k in range(3)], -1)
        w = (w - bias) / (1 + scale)
        dq = q_from_rotvec(w * h[:, :, None])
        q = dq[:, 0]
        for j in range(1, m):
            q = qmul(q, dq[:, j])
        return q


def _wahba(a, b):
    """Rotation R (as q) minimising sum |a_i - R b_i|^2 (scipy's align_vectors)."""
    from scipy.spatial.transform import Rotation
    r, _ = Rotation.align_vectors(np.asarray(a, np.float64), np.asarray(b, np.float64))
    return r.as_quat(scalar_first=True)


def calibrate(t_cam_ns: np.ndarray, q_cam_from_tag: np.ndarray, t_imu_ns: np.ndarray, gyro: np.ndarray,
              max_offset_s: float = 0.05, max_gap_s: float = 0.2) -> dict:
    """Fit of R_cam_from_imu, gyro bias and scale and t_offset (t_imu = t_cam + t_offset) from camera rotations."""
    t0 = int(t_imu_ns[0])
    ti = (np.asarray(t_imu_ns, np.int64) - t0) / 1e9
    tc = (np.asarray(t_cam_ns, np.int64) - t0) / 1e9
    order = np.argsort(tc)
    tc, qct = tc[order], np.asarray(q_cam_from_tag, np.float64)[order]
    qct /= np.linalg.norm(qct, axis=1)[:, None]
    # consecutive pairs: rotation of camera k+1 in camera k = R_ct(k) R_ct(k+1)^T
    ok = (np.diff(tc) > 0) & (np.diff(tc) < max_gap_s)
    ka = np.flatnonzero(ok)
    ta, tb = tc[ka], tc[ka + 1]
    dc = qmul(qct[ka], qconj(qct[ka + 1]))
    inside = (ta - max_offset_s > ti[0]) & (tb + max_offset_s < ti[-1])
    ta, tb, dc = ta[inside], tb[inside], dc[inside]
    if len(ta) < 20:
        dt = np.diff(tc)
        med = f"{np.median(dt):.3g} s" if len(dt) else "n/a"
        rot = float(np.degrees(np.linalg.norm(rotvec_from_q(qmul(qct[:1], qconj(qct))), axis=1).max())) \
            if len(qct) else 0.0
        raise ValueError(
            f"only {len(ta)} usable consecutive camera poses overlap the IMU data (need 20+): the fit pairs "
            f"camera poses less than {max_gap_s:g} s apart (frames at {1 / max_gap_s:g} Hz or more with the tag in "
            f"view) inside the IMU record; this log has {len(tc)} poses of the tag, {int(ok.sum())} pairs closer "
            f"than {max_gap_s:g} s (median interval {med}), the camera turning by up to {rot:.1f} deg. Record a few "
            f"tens of seconds with the camera at 5 Hz or more while rotating the rig about all three axes "
            f"(tens of degrees) with the tag in view")
    integ = GyroIntegrator(ti, gyro)
    theta_c = rotvec_from_q(dc)
    # initial time offset: rotation speed magnitudes are frame-free, so match them over the search range
    best = None
    for off in np.linspace(-max_offset_s, max_offset_s, 201):
        th_b = rotvec_from_q(integ.delta(ta + off, tb + off, np.zeros(3), np.zeros(3)))
        c = float(np.sum((np.linalg.norm(th_b, axis=1) - np.linalg.norm(theta_c, axis=1)) ** 2))
        if best is None or c < best[0]:
            best = (c, off)
    off0 = best[1]
    th_b = rotvec_from_q(integ.delta(ta + off0, tb + off0, np.zeros(3), np.zeros(3)))
    q0 = _wahba(theta_c, th_b)            # theta_c ~ R_cb theta_b

    def unpack(x):
        q = qmul(q0, q_from_rotvec(x[0:3]))
        return q, x[3:6], x[6:9], x[9]

    def res(x):
        q, b, s, off = unpack(x)
        db = integ.delta(ta + off, tb + off, b, s)
        pred = qmul(qmul(q, db), qconj(q))            # camera rotation predicted from the gyro
        return rotvec_from_q(qmul(qconj(dc), pred)).ravel()

    x0 = np.zeros(10)
    x0[9] = off0
    steps = np.array([1e-6] * 3 + [1e-7] * 3 + [1e-6] * 3 + [1e-6])
    x, info = levenberg_marquardt(res, x0, steps=steps, max_iter=60)
    q, b, s, off = unpack(x)
    q = q / np.linalg.norm(q)
    sig = np.sqrt(np.abs(np.diag(info["cov"])))
    r = res(x).reshape(-1, 3)
    return {
        "pairs": int(len(ta)),
        "q_cam_from_imu": q.tolist(),
        "rotvec_cam_from_imu_deg": np.degrees(rotvec_from_q(q)).tolist(),
        "R_cam_from_imu": q_to_matrix(q).tolist(),
        "rotation_sigma_deg": np.degrees(sig[0:3]).tolist(),
        "gyro_bias_rad_s": b.tolist(), "gyro_bias_sigma_rad_s": sig[3:6].tolist(),
        "gyro_scale_ppm": (s * 1e6).tolist(), "gyro_scale_sigma_ppm": (sig[6:9] * 1e6).tolist(),
        "t_offset_s": float(off), "t_offset_sigma_s": float(sig[9]),
        "t_offset_convention": "t_imu = t_cam + t_offset_s",
        "residual_rms_deg": float(np.degrees(np.sqrt(np.mean(r ** 2)))),
        "iterations": info["iterations"],
    }


# the lever arm counts as solved when its 1-sigma is below this on every axis (a camera-IMU translation is a few
# cm to tens of cm; a sigma of 1 cm or more means the motion did not excite it)
LEVER_SIGMA_MAX_M = 0.01
SMOOTH_S = 0.5                  # the low-pass both sides of the lever arm's model go through, s


def _runs(t, max_gap_s, min_len):
    """Index ranges [a, b) of runs of t whose steps stay below max_gap_s, min_len samples or more."""
    cut = np.flatnonzero(np.diff(t) >= max_gap_s) + 1
    edges = np.concatenate([[0], cut, [len(t)]])
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b - a >= min_len]


def solve_lever_arm(t_cam_ns: np.ndarray, q_cam_from_tag: np.ndarray, p_tag_in_cam: np.ndarray,
                    t_imu_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, fit: dict,
                    max_gap_s: float = 0.2) -> dict:
    """The camera's position in the IMU frame (p_cam_in_imu, the lever arm) from the camera's trajectory about a
    fixed tag and the IMU's specific force and rates, with the rotation, gyro errors and time offset of `fit`.

    In the tag's frame W, the camera's acceleration is the IMU's plus the lever arm's turning:
        a_cam = R_wb f + g + R_wb (alpha x l + omega x (omega x l)),   R_wb = R_wc R_cb,
    with f the specific force less its bias. a_cam is the Savitzky-Golay second derivative of the camera
    positions (scipy.signal, over SMOOTH_S), every IMU term goes through the same filter (f and omega averaged
    over a camera interval first, alpha the rates' centred difference, each term integrated twice first); l, g
    (in W, its norm held) and the accelerometer bias are the least-squares solution (scipy.optimize.least_squares,
    soft-L1 loss against the odd bad pose). Only the
    rotation's rate and angular acceleration make l observable: its 1-sigma (the formal one, widened by how far
    the two halves of the record disagree) tells whether the motion excited it."""
    from scipy.signal import savgol_filter
    from scipy.spatial.transform import Rotation, Slerp
    t0 = int(t_imu_ns[0])
    ti = (np.asarray(t_imu_ns, np.int64) - t0) / 1e9
    tc = (np.asarray(t_cam_ns, np.int64) - t0) / 1e9 + fit["t_offset_s"]        # on the IMU's time
    order = np.argsort(tc)
    tc = tc[order]
    qct = np.asarray(q_cam_from_tag, np.float64)[order]
    qct /= np.linalg.norm(qct, axis=1)[:, None]
    ptc = np.asarray(p_tag_in_cam, np.float64)[order]
    out = {"solved": False, "p_cam_in_imu_m": None, "sigma_m": None}
    if not np.any(np.linalg.norm(ptc, axis=1) > 0):
        out["note"] = ("the tag poses carry no position (tag size unknown to rigsync-tags): the lever arm needs "
                       "the camera's trajectory")
        return out
    q_wc = qconj(qct)                                     # camera -> tag frame
    p_c = -rotate(q_wc, ptc)                              # camera centre in the tag frame
    R_cb = np.asarray(fit["R_cam_from_imu"], np.float64)
    bias = np.asarray(fit["gyro_bias_rad_s"]), np.asarray(fit["gyro_scale_ppm"]) * 1e-6
    w_imu = (gyro - bias[0]) / (1 + bias[1])
    # angular acceleration: the rates' derivative over a 50 ms centred difference
    h = max(1, int(round(0.025 / max(float(np.median(np.diff(ti))), 1e-6))))
    alpha_imu = np.zeros_like(w_imu)
    alpha_imu[h:-h] = (w_imu[2 * h:] - w_imu[:-2 * h]) / (ti[2 * h:] - ti[:-2 * h])[:, None]
    cw, ca, cf = (np.concatenate([[np.zeros(3)], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(ti)[:, None], 0)])
                  for v in (w_imu, alpha_imu, accel))

    def mean_over(c, a, b):                                   # mean of the IMU signal over [a, b] (trapezoids)
        return (np.stack([np.interp(b, ti, c[:, k]) for k in range(3)], 1) -
                np.stack([np.interp(a, ti, c[:, k]) for k in range(3)], 1)) / (b - a)[:, None]
    def skew(v):
        z = np.zeros(len(v))
        return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                         np.stack([-v[:, 1], v[:, 0], z], 1)], 1)
    # per run of poses, on a uniform grid: the camera's acceleration (Savitzky-Golay second derivative over
    # SMOOTH_S), and every IMU term of the model integrated twice and put through the same filter, so that both
    # sides see one filter (the constants of integration, a velocity and a position, are lines: the second
    # derivative takes them out). A smoothing spline's own smoothing (GCV) left more of the camera's acceleration
    # than of the IMU's, and a smoothing filter on the IMU's terms is not the derivative filter's response: 0.1
    # m/s^2 of residual and 2 cm of lever arm error at every rate)
    rows, wins = [], []
    for a, b in _runs(tc, max_gap_s, 12):
        keep = np.concatenate([[True], np.diff(tc[a:b]) > 0])
        t, p, qq = tc[a:b][keep], p_c[a:b][keep], q_wc[a:b][keep]
        dt = float(np.median(np.diff(t)))
        win = 2 * max(3, int(round(SMOOTH_S / 2 / dt))) + 1
        tg = np.arange(t[0], t[-1], dt)
        if len(tg) < win + 4:
            continue
        pg = np.stack([np.interp(tg, t, p[:, k]) for k in range(3)], 1)
        R_wb = Slerp(t, Rotation.from_quat(qq, scalar_first=True))(tg).as_matrix() @ R_cb[None]
        f = mean_over(cf, tg - dt / 2, tg + dt / 2)
        w = mean_over(cw, tg - dt / 2, tg + dt / 2)
        al = mean_over(ca, tg - dt / 2, tg + dt / 2)
        M = skew(al) + skew(w) @ skew(w)                      # alpha x l + omega x (omega x l) = M l
        sg = dict(window_length=win, polyorder=3, deriv=2, delta=dt, axis=0)

        def ii(v):                  # twice integrated: the filter then sees every term as it sees a position
            c = np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum((v[1:] + v[:-1]) / 2 * dt, 0)])
            return np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum((c[1:] + c[:-1]) / 2 * dt, 0)])
        a_cam = savgol_filter(pg, **sg)
        Rf = savgol_filter(ii(np.einsum("nij,nj->ni", R_wb, f)), **sg)
        RM = savgol_filter(ii(R_wb @ M), **sg)
        Rs = savgol_filter(ii(R_wb), **sg)
        m = slice(win // 2, len(tg) - win // 2)
        rows.append((tg[m], a_cam[m] - Rf[m], RM[m], Rs[m], M[m]))
        wins.append(win)
    t = np.concatenate([r[0] for r in rows]) if rows else np.zeros(0)
    inside = (t > ti[0] + 0.1) & (t < ti[-1] - 0.1)
    if inside.sum() < 30:
        out["note"] = (f"only {int(inside.sum())} camera positions in runs of 12+ poses less than {max_gap_s:g} s "
                       f"apart inside the IMU record: the lever arm needs a few hundred")
        return out
    y_all, RM, R_wb, M = (np.concatenate([r[k] for r in rows])[inside] for k in (1, 2, 3, 4))
    fitted = _lever_fit(RM, R_wb, y_all)
    if fitted is None:
        out["note"] = "the lever arm fit did not converge"
        return out
    x, sig, r_rms, n_in = fitted
    # the filter correlates the residuals over its window: the formal sigma, which takes them as independent, is
    # widened by the square root of the window's length (on the simulated log: 0.5 -> 1.6 mm against errors of
    # 0.5-3.6 mm)
    sig = sig * np.sqrt(max(wins))
    # the formal sigma holds for noise only; a motion that hardly turns leaves l, the gravity direction and the
    # accelerometer bias tied together, where the spline's smoothing and the time offset bias it: each half of
    # the record is solved on its own and half their difference is added to the sigma (it covers the error)
    half = len(y_all) // 2
    split = None
    if half >= 30:
        h1, h2 = _lever_fit(RM[:half], R_wb[:half], y_all[:half]), _lever_fit(RM[half:], R_wb[half:], y_all[half:])
        if h1 is not None and h2 is not None:
            split = np.abs(h1[0][0:3] - h2[0][0:3]) / 2
    l, g, ba = x[0:3], x[3:6], x[6:9]
    sig_l = np.sqrt(sig[0:3] ** 2 + (split ** 2 if split is not None else 0.0))
    excite = np.sqrt(np.mean(np.sum(M ** 2, axis=1), axis=0))
    out.update(p_cam_in_imu_m=l.tolist(), sigma_m=sig_l.tolist(), sigma_formal_m=sig[0:3].tolist(),
               halves_differ_m=(2 * split).tolist() if split is not None else None,
               gravity_m_s2=float(np.linalg.norm(g)), accel_bias_m_s2=ba.tolist(),
               accel_bias_sigma_m_s2=sig[6:9].tolist(), residual_rms_m_s2=r_rms, positions=int(n_in),
               excitation_rad_s2=excite.tolist())
    sig = np.concatenate([sig_l, sig[3:]])
    out["solved"] = bool(sig[0:3].max() < LEVER_SIGMA_MAX_M)
    if not out["solved"]:
        weak = "xyz"[int(np.argmax(sig[0:3]))]
        out["note"] = (f"the motion does not excite the lever arm: its 1-sigma is {sig[0:3].max() * 100:.1f} cm "
                       f"(axis {weak}), above {LEVER_SIGMA_MAX_M * 100:g} cm; it shows only while the rig turns "
                       f"(rate and angular acceleration, rms {np.round(excite, 2).tolist()} rad/s^2 per IMU axis "
                       f"here): record while rotating the rig briskly about all three axes (1 rad/s and more, "
                       f"changing direction) with the tag in view")
    return out


def _lever_fit(RM, R_wb, y):
    """(x = [l, g, bias], 1-sigma, residual rms, samples) of y = R M l + g - R bias per sample, |g| held at 9.80665
    (a penalty row), soft-L1 against the odd bad pose; None when it does not converge."""
    from scipy.optimize import least_squares
    n = len(y)
    A = np.zeros((3 * n, 9))
    A[:, 0:3] = RM.reshape(-1, 3)                             # l
    A[:, 3:6] = np.tile(np.eye(3), (n, 1))                    # g in the tag frame
    A[:, 6:9] = -R_wb.reshape(-1, 3)                          # accelerometer bias (body)
    b = y.ravel()
    x0 = np.linalg.lstsq(A, b, rcond=None)[0]
    if np.linalg.norm(x0[3:6]) > 0:
        x0[3:6] *= 9.80665 / np.linalg.norm(x0[3:6])
    r0 = A @ x0 - b
    scale = max(1.4826 * float(np.median(np.abs(r0 - np.median(r0)))), 1e-3)
    w_g = 10.0 / scale

    def fun(x):
        return np.concatenate([A @ x - b, [w_g * (np.linalg.norm(x[3:6]) - 9.80665)]])
    sol = least_squares(fun, x0, loss="soft_l1", f_scale=scale)
    if not sol.success:
        return None
    x = sol.x
    r = A @ x - b
    inl = np.abs(r) < 3 * scale
    dof = max(int(inl.sum()) - 8, 1)
    s2 = float(np.sum(r[inl] ** 2) / dof)
    gdir = x[3:6] / max(np.linalg.norm(x[3:6]), 1e-9)
    J = np.concatenate([A[inl], w_g * np.concatenate([[0, 0, 0], gdir, [0, 0, 0]])[None]], 0)
    cov = s2 * np.linalg.pinv(J.T @ J)
    return x, np.sqrt(np.abs(np.diag(cov))), float(np.sqrt(np.mean(r[inl] ** 2))), int(inl.sum() // 3)


def read_tag_rotations(log: str, tags_channel: str = "TAGS",
                       tag_id: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_ns, q_cam_from_tag) of one tag's detections with a pose (the tag seen most unless tag_id is given)."""
    t, q, _, tag_id = read_tag_poses(log, tags_channel, tag_id)
    return t, q, tag_id


def read_tag_poses(log: str, tags_channel: str = "TAGS",
                   tag_id: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(t_ns, q_cam_from_tag, p_tag_in_cam_m) of one tag's detections with a pose (the tag seen most unless
    tag_id is given)."""
    from .. import logread
    per_tag = collections.defaultdict(list)
    for ch, _, m in logread.iter_messages(log, channels={tags_channel}):
        for d in m.detections:
            if d.has_pose:
                per_tag[d.id].append((m.header.t_ns, list(d.q_cam_from_tag), list(d.p_tag_in_cam_m)))
    if not per_tag:
        raise ValueError(f"{log}: no tag detections with a pose on {tags_channel}")
    if tag_id is None:
        tag_id = max(per_tag, key=lambda k: len(per_tag[k]))
    if tag_id not in per_tag:
        raise ValueError(f"{log}: tag {tag_id} never seen with a pose on {tags_channel}")
    rows = per_tag[tag_id]
    return (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows]),
            np.array([r[2] for r in rows], np.float64), tag_id)


def calibrate_log(log: str, imu_channel: str = "IMU", tags_channel: str = "TAGS", tag_id: int | None = None,
                  max_offset_s: float = 0.05) -> dict:
    from .imu import read_imu
    t_imu, gyro, accel = read_imu(log, imu_channel)
    t_cam, q, p, tag = read_tag_poses(log, tags_channel, tag_id)
    res = calibrate(t_cam, q, t_imu, gyro, max_offset_s=max_offset_s)
    res["lever_arm"] = solve_lever_arm(t_cam, q, p, t_imu, gyro, accel, res)
    res["tag_id"] = int(tag)
    res["channels"] = {"imu": imu_channel, "tags": tags_channel}
    return res


KALIBR_DISTORTION = {"radial-tangential": "radtan", "radtan": "radtan", "plumb_bob": "radtan",
                     "equidistant": "equidistant", "fov": "fov", "none": "none"}


def kalibr_layout(res: dict, camera: dict, rostopic: str) -> dict:
    """Kalibr's camchain-imucam.yaml (the fields its camchain reader requires: camera_model, intrinsics,
    distortion_model, distortion_coeffs, resolution, rostopic, and T_cam_imu, timeshift_cam_imu). camera: the
    EuRoC-style entries (intrinsics [fx, fy, cx, cy], distortion_model, distortion_coefficients, resolution);
    rostopic: the image topic of the bag (rigsync export rosbag2: /rigsync/<image channel>). The translation is
    res's fitted lever arm where the motion excited it, else the camera entry's (T_BS), else zero (the note says
    which)."""
    intr = camera.get("intrinsics")
    if not intr or len(intr) != 4:
        raise ValueError("Kalibr's camchain needs the camera intrinsics [fx, fy, cx, cy]: give --rig (the "
                         "estimator's rig YAML, camera section) or --camera-yaml")
    res_wh = camera.get("resolution")
    if not res_wh or len(res_wh) != 2 or min(res_wh) <= 0:
        raise ValueError("Kalibr's camchain needs the image resolution [width, height]: the log has no frames of "
                         "the image channel and the camera entry gives none")
    model = KALIBR_DISTORTION.get(str(camera.get("distortion_model", "radial-tangential")))
    if model is None:
        raise ValueError(f"distortion model {camera.get('distortion_model')!r} has no Kalibr name")
    coeffs = [float(v) for v in camera.get("distortion_coefficients", [0, 0, 0, 0])]
    if model in ("radtan", "equidistant"):
        if len(coeffs) > 4 and any(abs(v) > 0 for v in coeffs[4:]):
            raise ValueError(f"Kalibr's {model} model takes 4 coefficients; the camera has {coeffs} (k3 not 0)")
        coeffs = (coeffs + [0.0] * 4)[:4]
    T = np.eye(4)
    T[:3, :3] = np.array(res["R_cam_from_imu"])
    lever = res.get("lever_arm") or {}
    T_bs = camera.get("T_BS")
    if lever.get("solved"):               # the fitted lever arm: p_cam_in_imu -> T_cam_imu's t = -R p
        T[:3, 3] = -T[:3, :3] @ np.asarray(lever["p_cam_in_imu_m"], np.float64)
        trans = (f"translation fitted (lever arm 1-sigma {max(lever['sigma_m']) * 100:.2f} cm) from the camera's "
                 f"trajectory and the IMU's specific force")
    elif T_bs is not None:                # camera pose in the body (IMU) frame: p_cam_in_imu -> T_cam_imu's t
        p_cam_in_imu = np.asarray(T_bs, np.float64).reshape(4, 4)[:3, 3]
        T[:3, 3] = -T[:3, :3] @ p_cam_in_imu
        trans = f"translation from the camera entry, not fitted ({lever.get('note', 'no lever arm fit')})"
    else:
        trans = f"translation zero, not fitted ({lever.get('note', 'no lever arm fit')})"
    return {"cam0": {
        "camera_model": "pinhole",
        "intrinsics": [float(v) for v in intr],
        "distortion_model": model,
        "distortion_coeffs": coeffs,
        "resolution": [int(v) for v in res_wh],
        "rostopic": rostopic,
        "T_cam_imu": T.tolist(),
        "timeshift_cam_imu": float(res["t_offset_s"]),
        "cam_overlaps": [],
        "note": f"rigsync calibrate cam-imu: rotation and time shift fitted (t_imu = t_cam + shift); {trans}",
    }}
