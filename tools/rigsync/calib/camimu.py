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
    return r.apply(np.broadcast_to(v, shape + (3,)).reshape(-1, 3)).reshape(shape + (3,))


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


def read_tag_rotations(log: str, tags_channel: str = "TAGS",
                       tag_id: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_ns, q_cam_from_tag) of one tag's detections with a pose (the tag seen most unless tag_id is given)."""
    from .. import logread
    per_tag = collections.defaultdict(list)
    for ch, _, m in logread.iter_messages(log, channels={tags_channel}):
        for d in m.detections:
            if d.has_pose:
                per_tag[d.id].append((m.header.t_ns, list(d.q_cam_from_tag)))
    if not per_tag:
        raise ValueError(f"{log}: no tag detections with a pose on {tags_channel}")
    if tag_id is None:
        tag_id = max(per_tag, key=lambda k: len(per_tag[k]))
    if tag_id not in per_tag:
        raise ValueError(f"{log}: tag {tag_id} never seen with a pose on {tags_channel}")
    rows = per_tag[tag_id]
    return np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows]), tag_id


def calibrate_log(log: str, imu_channel: str = "IMU", tags_channel: str = "TAGS", tag_id: int | None = None,
                  max_offset_s: float = 0.05) -> dict:
    from .imu import read_imu
    t_imu, gyro, _ = read_imu(log, imu_channel)
    t_cam, q, tag = read_tag_rotations(log, tags_channel, tag_id)
    res = calibrate(t_cam, q, t_imu, gyro, max_offset_s=max_offset_s)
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
    not observable from rotations: it is the camera entry's (T_BS) or zero."""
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
    T_bs = camera.get("T_BS")
    if T_bs is not None:                  # camera pose in the body (IMU) frame: p_cam_in_imu -> T_cam_imu's t
        p_cam_in_imu = np.asarray(T_bs, np.float64).reshape(4, 4)[:3, 3]
        T[:3, 3] = -T[:3, :3] @ p_cam_in_imu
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
        "note": "rigsync calibrate cam-imu: rotation and time shift fitted (t_imu = t_cam + shift); translation "
                "from the camera entry (not estimated)",
    }}
