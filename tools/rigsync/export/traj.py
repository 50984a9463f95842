"""TUM trajectories and the EuRoC/ASL dataset folder (imu0, cam0 with PNGs, sensor.yaml, reference trajectory)."""
from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING

import numpy as np
import yaml

from .tables import _safe

if TYPE_CHECKING:
    from . import ExportContext


def trajectory_columns(type_name: str, cols: dict[str, np.ndarray]) -> tuple | None:
    """(t_ns, p Nx3 m, q Nx4 w,x,y,z, v Nx3 m/s or None) for a trajectory channel, or None for other types."""
    if type_name in ("pose_t", "truth_t"):
        p = np.stack([cols["p_x_m"], cols["p_y_m"], cols["p_z_m"]], 1)
        q = np.stack([cols[f"q_site_from_body_{c}"] for c in "wxyz"], 1)
        v = np.stack([cols["v_x_m_s"], cols["v_y_m_s"], cols["v_z_m_s"]], 1)
        return cols["t_ns"], p, q, v
    if type_name == "camera_fix_t":
        p = np.stack([cols["p_body_x_m"], cols["p_body_y_m"], cols["p_body_z_m"]], 1)
        q = np.stack([cols[f"q_site_from_body_{c}"] for c in "wxyz"], 1)
        q[cols["has_attitude"] == 0] = (1.0, 0.0, 0.0, 0.0)
        return cols["t_ns"], p, q, None
    if type_name == "ins_t":
        m = cols["has_local"] != 0
        p = np.stack([cols["p_local_enu_x_m"], cols["p_local_enu_y_m"], cols["p_local_enu_z_m"]], 1)[m]
        q = np.stack([cols[f"q_nav_from_body_{c}"] for c in "wxyz"], 1)[m]
        v = np.stack([cols["v_enu_x_m_s"], cols["v_enu_y_m_s"], cols["v_enu_z_m_s"]], 1)[m]
        return cols["t_ns"][m], p, q, v
    return None


def _sec_str(t_ns):
    t = np.asarray(t_ns, np.int64)
    return np.char.add(np.char.add((t // 1_000_000_000).astype(str), "."),
                       np.char.zfill((t % 1_000_000_000).astype(str), 9))


def _fmt(a, spec="%.9f"):
    return np.char.mod(spec, a)


class TumWriter:
    """out/tum/<channel>.txt: 't x y z qx qy qz qw' with t in seconds, for every pose, fix and INS channel."""

    def __init__(self, out: str, ctx: ExportContext) -> None:
        self.out = out
        self.ctx = ctx
        os.makedirs(out, exist_ok=True)
        self.files = {}

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        tr = trajectory_columns(type_name, cols)
        if tr is None or len(tr[0]) == 0:
            return
        t, p, q, _ = tr
        f = self.files.get(channel)
        if f is None:
            f = self.files[channel] = open(os.path.join(self.out, _safe(channel) + ".txt"), "w")
            f.write(f"# rigsync {type_name} channel {channel}: t[s] x y z[m] qx qy qz qw (body -> site)\n")
        cells = [_sec_str(t)] + [_fmt(p[:, k]) for k in range(3)] + [_fmt(q[:, k], "%.9f") for k in (1, 2, 3, 0)]
        f.write("".join(" ".join(r) + "\n" for r in zip(*cells)))

    def close(self, manifest: dict) -> None:
        for f in self.files.values():
            f.close()
        tum = manifest.setdefault("tum", {})
        tum["files"] = {ch: _safe(ch) + ".txt" for ch in self.files}
        # absolute position error of every estimate against the reference, at matched stamps, no alignment:
        # the reference is the log's TRUTH, or the channel the user names (--reference), never another body's
        # trajectory taken silently (an INS on a vessel is not the rig)
        named = self.ctx.options.get("reference") if self.ctx is not None else None
        ref = named if named in self.files else ("TRUTH" if "TRUTH" in self.files and not named else None)
        tum["ape"] = {}
        if ref is None:
            tum["ape_note"] = (f"no APE: the reference {named!r} has no trajectory in this export" if named else
                               "no APE: the log has no TRUTH channel; name a reference of the same body with "
                               "--reference")
            return
        tum["ape_reference"] = {"channel": ref, "chosen": "named by --reference (taken to be the same body)"
                                if named else "the log's TRUTH"}
        r = read_tum(os.path.join(self.out, tum["files"][ref]))
        for ch in self.files:
            if ch == ref:
                continue
            e = read_tum(os.path.join(self.out, tum["files"][ch]))
            err = ape_translation(r, e, max_dt_s=0.005)
            if err is not None:
                tum["ape"][ch] = dict(err, reference=ref)


def read_tum(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, p Nx3, q Nx4 x,y,z,w) from a TUM file."""
    a = np.loadtxt(path, comments="#", ndmin=2)
    return a[:, 0], a[:, 1:4], a[:, 4:8]


def ape_translation(ref: tuple, est: tuple, max_dt_s: float = 0.005) -> dict | None:
    """evo's APE (translation part, no alignment) of est against ref over the stamps evo associates within
    max_dt_s: rmse/mean/max, the same numbers `evo_ape tum REF EST --t_max_diff` prints."""
    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D
    if len(ref[0]) == 0 or len(est[0]) == 0:
        return None

    def traj(t):
        ts, p, q = t
        return PoseTrajectory3D(positions_xyz=p, orientations_quat_wxyz=np.roll(q, 1, axis=1), timestamps=ts)
    try:
        r, e = sync.associate_trajectories(traj(ref), traj(est), max_diff=max_dt_s)
    except sync.SyncException:
        return None
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((r, e))
    st = metrics.StatisticsType
    return {"pairs": int(e.num_poses), "rmse_m": float(m.get_statistic(st.rmse)),
            "mean_m": float(m.get_statistic(st.mean)), "max_m": float(m.get_statistic(st.max)),
            "by": "evo APE, translation part, no alignment"}


_GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
              "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
              "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
              "b_a_RS_S_z [m s^-2]\n")


def _default_camera():
    return {"intrinsics": None, "distortion_model": "radial-tangential", "distortion_coefficients": [0, 0, 0, 0],
            "T_BS": np.eye(4).ravel().tolist(), "note": "camera calibration not given (export --camera-yaml)"}


def camera_from_rig(path: str) -> dict:
    """EuRoC camera entries from the estimator's rig YAML (camera: fx, fy, cx, cy, distortion, q_body_from_cam...)."""
    from ..calib.camimu import q_to_matrix
    with open(path) as f:
        rig = yaml.safe_load(f) or {}
    c = rig.get("camera")
    if not c:
        raise ValueError(f"{path}: no camera section")
    T = np.eye(4)
    T[:3, :3] = q_to_matrix(np.array(c.get("q_body_from_cam", [1, 0, 0, 0]), np.float64))
    T[:3, 3] = c.get("p_cam_in_body_m", [0, 0, 0])
    model = c.get("model", "pinhole")
    return {"intrinsics": [float(c["fx"]), float(c["fy"]), float(c["cx"]), float(c["cy"])],
            "distortion_model": "equidistant" if model == "equidistant" else "radial-tangential",
            "distortion_coefficients": [float(v) for v in c.get("distortion", [0, 0, 0, 0])],
            "T_BS": T.ravel().tolist(), "resolution": [int(c.get("width", 0)), int(c.get("height", 0))]}


def _image_png(cols, k, data):
    """PNG bytes of image k (already PNG, or raw Mono8 / Mono16 / Mono12 in 16-bit words)."""
    if int(cols["encoding"][k]) == 1:
        return bytes(data)
    from PIL import Image
    w, h, stride = int(cols["width"][k]), int(cols["height"][k]), int(cols["stride"][k])
    fmt = cols["pixel_format"][k]
    raw = np.frombuffer(bytes(data), np.uint8)
    if fmt == "Mono8":
        img = Image.fromarray(raw[: h * stride].reshape(h, stride)[:, :w].copy(), mode="L")
    elif fmt in ("Mono16", "Mono12", "Mono10", "Mono14"):
        px = raw[: h * stride].reshape(h, stride)[:, : 2 * w].copy().view("<u2")
        img = Image.fromarray(px.astype(np.uint16))
    elif fmt == "Mono12Packed":
        trip = raw[: h * stride].reshape(h, stride)[:, : (w * 3 + 1) // 2]
        t = trip[:, : (trip.shape[1] // 3) * 3].reshape(h, -1, 3).astype(np.uint16)
        a = (t[:, :, 0] << 4) | (t[:, :, 1] & 0x0F)
        b = (t[:, :, 2] << 4) | (t[:, :, 1] >> 4)
        px = np.stack([a, b], 2).reshape(h, -1)[:, :w]
        img = Image.fromarray(px.astype(np.uint16))
    else:
        raise ValueError(f"image pixel format {fmt!r} not supported for PNG export")
    bio = io.BytesIO()
    img.save(bio, format="PNG", compress_level=1)   # lossless; fast over small
    return bio.getvalue()


class EurocWriter:
    """out/euroc/mav0/{imu0,cam0,state_groundtruth_estimate0}/ in the EuRoC/ASL layout."""

    wants_images = True

    def __init__(self, out: str, ctx: ExportContext) -> None:
        self.out = out
        self.ctx = ctx
        self.mav = os.path.join(out, "mav0")
        os.makedirs(self.mav, exist_ok=True)
        self.imu_channel = ctx.options.get("imu_channel")
        self.cam_channel = ctx.options.get("camera_channel")
        self.imu_f = None
        self.cam_f = None
        self.gt = {}                # channel -> (type, tmp file)
        self.images_failed = 0
        self.resolution = None      # [width, height] of the camera channel's frames, from the log
        self.imu_span = [None, None, 0]     # first, last t_ns and count of the IMU samples (their rate)

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        if type_name == "imu_t":
            if self.imu_channel is None:
                self.imu_channel = channel
            if channel == self.imu_channel:
                self._imu(cols)
        elif type_name == "image_t" and images is not None:
            if self.cam_channel is None:
                self.cam_channel = channel
            if channel == self.cam_channel:
                self._cam(cols, images)
        tr = trajectory_columns(type_name, cols)
        want = self.ctx.options.get("reference")
        if tr is not None and type_name != "camera_fix_t" and len(tr[0]) and channel == (want or "TRUTH"):
            self._gt(channel, type_name, cols, tr)

    def _imu(self, cols):
        if self.imu_f is None:
            d = os.path.join(self.mav, "imu0")
            os.makedirs(d, exist_ok=True)
            self.imu_f = open(os.path.join(d, "data.csv"), "w")
            self.imu_f.write("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n")
        names = ["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]
        cells = [cols["t_ns"].astype(str)] + [_fmt(cols[n], "%.12g") for n in names]
        if len(cols["t_ns"]):
            sp = self.imu_span
            sp[0] = int(cols["t_ns"][0]) if sp[0] is None else sp[0]
            sp[1], sp[2] = int(cols["t_ns"][-1]), sp[2] + len(cols["t_ns"])
        self.imu_f.write("".join(",".join(r) + "\n" for r in zip(*cells)))

    def _cam(self, cols, images):
        d = os.path.join(self.mav, "cam0")
        if self.cam_f is None:
            os.makedirs(os.path.join(d, "data"), exist_ok=True)
            self.cam_f = open(os.path.join(d, "data.csv"), "w")
            self.cam_f.write("#timestamp [ns],filename\n")
        if self.resolution is None and len(cols["width"]):
            self.resolution = [int(cols["width"][0]), int(cols["height"][0])]
        for k, data in enumerate(images):
            if data is None:
                continue
            t = int(cols["t_ns"][k])
            try:
                png = _image_png(cols, k, data)
            except ValueError:
                self.images_failed += 1
                continue
            with open(os.path.join(d, "data", f"{t}.png"), "wb") as f:
                f.write(png)
            self.cam_f.write(f"{t},{t}.png\n")

    def _gt(self, channel, type_name, cols, tr):
        t, p, q, v = tr
        ent = self.gt.get(channel)
        if ent is None:
            f = open(os.path.join(self.mav, f".gt_{_safe(channel)}.tmp"), "w")
            f.write(_GT_HEADER)
            ent = self.gt[channel] = (type_name, f)
        n = len(t)
        if v is None:
            v = np.zeros((n, 3))
        bg = ba = np.zeros((n, 3))
        if type_name == "pose_t":
            bg = np.stack([cols[f"gyro_bias_{c}_rad_s"] for c in "xyz"], 1)
            ba = np.stack([cols[f"accel_bias_{c}_m_s2"] for c in "xyz"], 1)
        allc = np.concatenate([p, q, v, bg, ba], 1)
        cells = [t.astype(str)] + [_fmt(allc[:, k], "%.12g") for k in range(allc.shape[1])]
        ent[1].write("".join(",".join(r) + "\n" for r in zip(*cells)))

    def _choose_reference(self):
        """The ground-truth folder's trajectory: the one named (--reference), else the log's TRUTH, else none
        (another body's trajectory, such as a vessel's INS, is not the rig's ground truth)."""
        want = self.ctx.options.get("reference")
        if want:
            return want if want in self.gt else None
        return "TRUTH" if "TRUTH" in self.gt else None

    def close(self, manifest: dict) -> None:
        for f in (self.imu_f, self.cam_f):
            if f:
                f.close()
        for _, f in self.gt.values():
            f.close()
        ref = self._choose_reference()
        for ch, (_, f) in self.gt.items():
            if ch == ref:
                d = os.path.join(self.mav, "state_groundtruth_estimate0")
                os.makedirs(d, exist_ok=True)
                os.replace(f.name, os.path.join(d, "data.csv"))
            else:
                os.remove(f.name)
        cam = _default_camera()
        # the log's messages carry no camera intrinsics (image_t: width and height only, HEALTH: counters):
        # they come from --rig / --camera-yaml, else from the rig file recorded beside the log (rigsync sim and
        # the appliance's recorder put rig.yaml there), else the sensor file says they are missing and why
        rig, source = self.ctx.options.get("rig"), None
        if rig:
            source = f"--rig {rig}"
        elif not self.ctx.options.get("camera_yaml") and self.ctx.log:
            beside = os.path.join(os.path.dirname(os.path.abspath(self.ctx.log)), "rig.yaml")
            if os.path.isfile(beside):
                try:
                    camera_from_rig(beside)
                    rig, source = beside, f"the rig file beside the log ({beside})"
                except (ValueError, OSError, yaml.YAMLError):
                    pass
        if rig:
            cam.update(camera_from_rig(rig))
            cam.pop("note", None)
        if self.ctx.options.get("camera_yaml"):
            with open(self.ctx.options["camera_yaml"]) as f:
                cam.update(yaml.safe_load(f) or {})
            cam.pop("note", None)
            source = f"--camera-yaml {self.ctx.options['camera_yaml']}"
        intrinsics_note = None
        if cam.get("intrinsics") is None:
            intrinsics_note = ("the log carries no camera intrinsics (its frames give the resolution only) and no "
                               "rig.yaml lies beside it: cam0/sensor.yaml has intrinsics null; give --rig RIG.yaml "
                               "(its camera section: fx, fy, cx, cy, distortion) or --camera-yaml")
            cam["note"] = intrinsics_note
        if self.resolution is not None:
            if cam.get("resolution") and list(cam["resolution"]) != self.resolution:
                cam["note"] = (cam.get("note", "") + f"; the log's frames are {self.resolution[0]}x"
                               f"{self.resolution[1]}, the camera entry said {cam['resolution']}").lstrip("; ")
            cam["resolution"] = self.resolution           # the frames' own size, from the log
        sp = self.imu_span
        rate = round((sp[2] - 1) / ((sp[1] - sp[0]) / 1e9), 3) if sp[2] > 1 and sp[1] > sp[0] else None
        if self.imu_f:
            _sensor_yaml(os.path.join(self.mav, "imu0", "sensor.yaml"), {
                "sensor_type": "imu", "comment": f"rigsync channel {self.imu_channel}",
                "T_BS": {"cols": 4, "rows": 4, "data": np.eye(4).ravel().tolist()},
                "rate_hz": rate, "gyroscope_noise_density": self.ctx.options.get("gyro_noise", None),
                "accelerometer_noise_density": self.ctx.options.get("accel_noise", None)})
        if self.cam_f:
            _sensor_yaml(os.path.join(self.mav, "cam0", "sensor.yaml"), {
                "sensor_type": "camera", "comment": f"rigsync channel {self.cam_channel}" +
                (f"; {cam['note']}" if cam.get("note") else ""),
                "T_BS": {"cols": 4, "rows": 4, "data": [float(x) for x in cam["T_BS"]]},
                "camera_model": "pinhole", "intrinsics": cam["intrinsics"],
                "distortion_model": cam["distortion_model"],
                "distortion_coefficients": cam["distortion_coefficients"],
                "resolution": cam.get("resolution")})
        manifest["euroc"] = {"imu": self.imu_channel if self.imu_f else None,
                             "camera": self.cam_channel if self.cam_f else None,
                             "reference": ref, "images_not_converted": self.images_failed}
        if self.cam_f:
            manifest["euroc"].update(resolution=cam.get("resolution"), resolution_from="the log's frames"
                                     if self.resolution is not None else source,
                                     intrinsics_from=source if cam.get("intrinsics") is not None else None,
                                     intrinsics_note=intrinsics_note)


def _sensor_yaml(path, d):
    with open(path, "w") as f:
        f.write("%YAML:1.0\n")
        yaml.safe_dump(d, f, sort_keys=False, default_flow_style=None)
