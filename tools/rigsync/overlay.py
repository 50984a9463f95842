"""The AR label overlay: plant assets (site frame) projected into each camera frame with the fused pose.

For a frame at t_ns the body pose is POSE interpolated at t_ns (position linear, attitude slerp between the two
neighbouring records), the camera pose is body * mounting (rig file camera.q_body_from_cam, p_cam_in_body_m),
and the camera model (pinhole plumb-bob or equidistant, with its distortion) maps the asset into pixels through
OpenCV. An asset in front of the camera whose pixel is inside the image is drawn as a labelled marker; any other
asset is an arrow at the image border, pointing the way to turn the camera to bring it into view (its direction
in the image plane, x right, y down, whatever its depth: an asset behind and to the left gives an arrow at the
left border pointing left). The labels are drawn as unreliable (orange, '?') when the POSE says reliable false.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

MAX_POSE_GAP_S = 0.5          # a frame farther than this from a POSE record on either side has no pose


@dataclass
class Asset:
    id: str
    label: str
    p_site_m: np.ndarray


def load_assets(path: str) -> list[Asset]:
    """assets.yaml: `assets: [{id: V-101, label: "inlet valve", p_site_m: [x, y, z]}, ...]` (or the list alone);
    p_site_m may also be called position. A bad entry is named with its index."""
    import yaml
    with open(path) as f:
        y = yaml.safe_load(f)
    items = y.get("assets") if isinstance(y, dict) else y
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: no assets (expected `assets: [{{id, label, p_site_m: [x, y, z]}}, ...]`)")
    out = []
    for i, a in enumerate(items):
        if not isinstance(a, dict) or "id" not in a:
            raise ValueError(f"{path}: asset {i}: needs id, label and p_site_m")
        p = a.get("p_site_m", a.get("position"))
        try:
            p = np.asarray(p, float).reshape(3)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: asset {i} ({a['id']}): p_site_m must be [x, y, z] in metres, got {p!r}") \
                from None
        if not np.all(np.isfinite(p)):
            raise ValueError(f"{path}: asset {i} ({a['id']}): p_site_m not finite")
        out.append(Asset(str(a["id"]), str(a.get("label", a["id"])), p))
    return out


def quat_wxyz_to_rot(q: np.ndarray) -> np.ndarray:
    """(n, 4) w, x, y, z -> (n, 3, 3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


class PoseTrack:
    """POSE records (t_ns sorted) interpolated at any instant."""

    def __init__(self, cols: dict) -> None:
        t = np.asarray(cols["t_ns"], np.int64)
        o = np.argsort(t, kind="stable")
        self.t = t[o]
        self.p = np.stack([cols["p_x_m"], cols["p_y_m"], cols["p_z_m"]], 1)[o]
        q = np.stack([cols[f"q_site_from_body_{c}"] for c in "wxyz"], 1)[o]
        self.q = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.reliable = np.asarray(cols["reliable"], bool)[o]

    def at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, bool] | None:
        """(R_site_from_body, p_body_site, reliable) at t_ns, or None outside the track / across a gap."""
        k = int(np.searchsorted(self.t, t_ns))
        if k < len(self.t) and self.t[k] == t_ns:
            return quat_wxyz_to_rot(self.q[k]), self.p[k].copy(), bool(self.reliable[k])
        if k == 0 or k == len(self.t):
            return None
        t0, t1 = self.t[k - 1], self.t[k]
        if (t1 - t0) > MAX_POSE_GAP_S * 2e9:
            return None
        a = (t_ns - t0) / (t1 - t0)
        p = self.p[k - 1] + a * (self.p[k] - self.p[k - 1])
        q0, q1 = self.q[k - 1], self.q[k]
        d = float(np.dot(q0, q1))
        if d < 0:
            q1, d = -q1, -d
        if d > 0.9995:
            q = q0 + a * (q1 - q0)
        else:
            th = math.acos(d)
            q = (math.sin((1 - a) * th) * q0 + math.sin(a * th) * q1) / math.sin(th)
        return quat_wxyz_to_rot(q / np.linalg.norm(q)), p, bool(self.reliable[k - 1] and self.reliable[k])


def project(camera, R_site_from_cam: np.ndarray, p_cam_site: np.ndarray, pts_site: np.ndarray) -> dict:
    """Each site point: pixel (distorted, NaN when not in view), in_view, depth z, and the unit direction in the
    image plane (x right, y down) towards it: where an arrow for it points."""
    import cv2
    pc = (np.asarray(R_site_from_cam, float).T @ (np.asarray(pts_site, float) - p_cam_site).T).T
    z = pc[:, 2]
    d = np.stack([camera.fx * pc[:, 0], camera.fy * pc[:, 1]], 1)
    n = np.linalg.norm(d, axis=1)
    d = np.where(n[:, None] > 1e-12, d / np.where(n > 1e-12, n, 1.0)[:, None], np.array([0.0, 1.0]))
    uv = np.full((len(pc), 2), np.nan)
    front = z > 1e-6
    if front.any():
        K, D = camera.K, camera.D
        pts = pc[front].reshape(-1, 1, 3)
        if camera.model == "equidistant":
            img, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)
        else:
            img, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)
        uv[front] = img.reshape(-1, 2)
    # in view: in front, inside the image, and (distortion polynomials fold back far off axis) the ideal
    # pinhole pixel not far outside it
    w, h = camera.width, camera.height
    with np.errstate(invalid="ignore", divide="ignore"):
        ideal = np.stack([camera.fx * pc[:, 0] / z + camera.cx, camera.fy * pc[:, 1] / z + camera.cy], 1)
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    inside &= front & (np.abs(ideal[:, 0] - w / 2) < 1.5 * w) & (np.abs(ideal[:, 1] - h / 2) < 1.5 * h)
    uv[~inside] = np.nan
    return {"uv": uv, "in_view": inside, "z": z, "dir": d}


def border_point(width: int, height: int, d: np.ndarray, margin: float) -> np.ndarray:
    """Where the ray from the image centre along d meets the border, margin pixels inside it."""
    cx, cy = width / 2.0, height / 2.0
    hx, hy = cx - margin, cy - margin
    sx = hx / abs(d[0]) if abs(d[0]) > 1e-12 else np.inf
    sy = hy / abs(d[1]) if abs(d[1]) > 1e-12 else np.inf
    s = min(sx, sy)
    return np.array([cx + s * d[0], cy + s * d[1]])


RELIABLE_BGR = (60, 220, 60)
UNRELIABLE_BGR = (0, 140, 255)


def draw(img_gray: np.ndarray, assets: list[Asset], proj: dict | None, reliable: bool, note: str = "") -> np.ndarray:
    """The annotated BGR frame."""
    import cv2
    img = cv2.cvtColor(img_gray, cv2.COLOR_GRAY2BGR) if img_gray.ndim == 2 else img_gray.copy()
    h, w = img.shape[:2]
    s = max(w, h) / 1000.0
    th = max(1, int(round(2 * s)))
    col = RELIABLE_BGR if reliable else UNRELIABLE_BGR
    font = cv2.FONT_HERSHEY_SIMPLEX
    if proj is None:
        cv2.putText(img, "NO POSE " + note, (int(10 * s), int(30 * s)), font, 0.8 * s, (0, 0, 255), th)
        return img
    if not reliable:
        cv2.putText(img, "POSE UNRELIABLE: labels may be wrong", (int(10 * s), int(30 * s)), font, 0.8 * s, col, th)
    margin = 30 * s
    for a, uv, iv, d in zip(assets, proj["uv"], proj["in_view"], proj["dir"]):
        text = f"{a.id} {a.label}" + ("" if reliable else " ?")
        if iv:
            c = (int(round(uv[0])), int(round(uv[1])))
            r = max(3, int(round(8 * s)))
            cv2.circle(img, c, r, col, th, cv2.LINE_8)
            cv2.drawMarker(img, c, col, cv2.MARKER_CROSS, 2 * r, max(1, th // 2), cv2.LINE_8)
            cv2.putText(img, text, (c[0] + r + 3, c[1] - r), font, 0.6 * s, col, th, cv2.LINE_AA)
        else:
            tip = border_point(w, h, d, margin * 0.3)
            tail = tip - d * 40 * s
            cv2.arrowedLine(img, (int(tail[0]), int(tail[1])), (int(tip[0]), int(tip[1])), col, th + 1,
                            cv2.LINE_8, tipLength=0.4)
            lp = tail - d * 10 * s
            lx = int(np.clip(lp[0] - (len(text) * 9 * s if d[0] > 0 else 0), 0, w - 10))
            ly = int(np.clip(lp[1], 20 * s, h - 5))
            cv2.putText(img, text, (lx, ly), font, 0.5 * s, col, max(1, th - 1), cv2.LINE_AA)
    return img


def frame_gray(cols: dict, k: int, data: bytes) -> np.ndarray:
    """Frame k as 8-bit grey (raw Mono8/10/12/12Packed/14/16 or PNG)."""
    import cv2

    from .export.traj import _image_png
    png = _image_png(cols, k, data)
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"frame {k}: undecodable image")
    if img.dtype != np.uint8:
        top = max(1, int(img.max()))
        img = (img.astype(np.float32) * (255.0 / top)).astype(np.uint8)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def _channels_of(log: str) -> dict[str, str]:
    from . import logread
    rd = logread.LogReader(log)
    dec = logread.ChannelDecoder(tail=False)
    types = {}
    for batch in rd.batches():
        for ch, idx in batch.channel_groups().items():
            if ch not in types:
                cls = dec.type_of(batch, ch, idx)
                if cls is not None:
                    types[ch] = cls.__name__
    return types


def run(log: str, assets_path: str, rig_path: str, out: str, camera_channel: str | None = None,
        pose_channel: str = "POSE", every: int = 1, video: bool = True, fps: float = 0.0, sheet: int = 12,
        video_scale: float = 0.5, progress: bool = True) -> dict:
    """Writes out/frames/*.png, out/overlay.mp4, out/contact_sheet.png and out/overlay.csv (one row per frame and
    asset: pixel, in_view, depth, arrow direction, reliable); returns a summary."""
    import csv

    import cv2
    from tqdm import tqdm

    from . import logread, outfiles
    from .sim import tagscene
    outfiles.check_log(log)
    assets = load_assets(assets_path)
    scene = tagscene.load_rig(rig_path)
    cam = scene.camera
    types = _channels_of(log)
    cams = [c for c, t in types.items() if t == "image_t"]
    if camera_channel is None:
        camera_channel = "CAMERA" if "CAMERA" in cams else (cams[0] if cams else None)
    if camera_channel is None or types.get(camera_channel) != "image_t":
        raise ValueError(f"{log}: no camera channel (image_t) {camera_channel or ''} to draw on (channels: "
                         f"{', '.join(sorted(types)) or 'none'})")
    if types.get(pose_channel) != "pose_t":
        raise ValueError(f"{log}: no fused pose channel {pose_channel} (pose_t); the log has "
                         f"{', '.join(sorted(types)) or 'nothing'}: replay it with rigsync-estimator --replay first")
    tables, _, _ = logread.read_log(log, channels=[pose_channel])
    track = PoseTrack(tables[pose_channel])
    os.makedirs(os.path.join(out, "frames"), exist_ok=True)
    rows = []
    written = []
    vw = None
    n_frames = k_frame = 0
    rd = logread.LogReader(log, progress=False)
    dec = logread.ChannelDecoder()
    bar = tqdm(desc="overlay", unit="frame", disable=not progress)
    times = []
    try:
        for batch in rd.batches():
            for ch, idx in batch.channel_groups().items():
                if ch != camera_channel:
                    continue
                cls = dec.type_of(batch, ch, idx)
                cols, _ = dec.decode(batch, ch, idx, skip_tail=("data",))
                if cols is None or not len(cols["t_ns"]):
                    continue
                _, ok = dec.decoders[cls].decode_rows(batch, idx)
                data = dec.decoders[cls].decode_tail(batch, idx[ok], ["data"])["data"]
                for k in range(len(cols["t_ns"])):
                    k_frame += 1
                    if (k_frame - 1) % every:
                        continue
                    t_ns = int(cols["t_ns"][k])
                    img = frame_gray(cols, k, data[k])
                    if (img.shape[1], img.shape[0]) != (cam.width, cam.height):
                        raise ValueError(f"{log}: frame {k_frame} is {img.shape[1]}x{img.shape[0]}, the rig's "
                                         f"camera {cam.width}x{cam.height}: the rig file is not this camera's")
                    pose = track.at(t_ns)
                    proj, rel = None, False
                    if pose is not None:
                        R_sb, p_sb, rel = pose
                        proj = project(cam, R_sb @ scene.R_body_from_cam, p_sb + R_sb @ scene.p_cam_in_body_m,
                                       np.stack([a.p_site_m for a in assets]))
                        for a, uv, iv, z, d in zip(assets, proj["uv"], proj["in_view"], proj["z"], proj["dir"]):
                            rows.append([n_frames, t_ns, a.id, uv[0], uv[1], int(iv), z, d[0], d[1], int(rel)])
                    ann = draw(img, assets, proj, rel)
                    fn = os.path.join(out, "frames", f"frame_{n_frames:06d}.png")
                    cv2.imwrite(fn, ann)
                    written.append(fn)
                    times.append(t_ns)
                    if video:
                        small = cv2.resize(ann, None, fx=video_scale, fy=video_scale, interpolation=cv2.INTER_AREA) \
                            if video_scale != 1.0 else ann
                        if vw is None:
                            f = fps or _fps(cols["t_ns"]) / every
                            vw = cv2.VideoWriter(os.path.join(out, "overlay.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                                                 f, (small.shape[1], small.shape[0]))
                            if not vw.isOpened():
                                raise RuntimeError("OpenCV's VideoWriter cannot write mp4 here (no mp4v codec)")
                        vw.write(small)
                    n_frames += 1
                    bar.update(1)
    finally:
        bar.close()
        if vw is not None:
            vw.release()
    if not n_frames:
        raise ValueError(f"{log}: channel {camera_channel} has no frames")
    with open(os.path.join(out, "overlay.csv"), "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["frame", "t_ns", "asset", "u_px", "v_px", "in_view", "depth_m", "arrow_dx", "arrow_dy",
                     "reliable"])
        wr.writerows(rows)
    sheet_path = contact_sheet(written, os.path.join(out, "contact_sheet.png"), sheet) if sheet else None
    return {"frames": n_frames, "camera_channel": camera_channel, "video": os.path.join(out, "overlay.mp4")
            if video else None, "contact_sheet": sheet_path, "csv": os.path.join(out, "overlay.csv")}


def _fps(t_ns) -> float:
    t = np.asarray(t_ns, np.int64)
    if len(t) < 2:
        return 2.0
    dt = np.median(np.diff(t)) / 1e9
    return float(min(60.0, max(1.0, 1.0 / dt))) if dt > 0 else 2.0


def contact_sheet(frames: list[str], path: str, n: int, cols: int = 4, tile_w: int = 480) -> str:
    """n frames evenly spread over the run, tiled cols wide, each tile_w pixels wide, numbered."""
    import cv2
    pick = np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))
    tiles = []
    for i in pick:
        im = cv2.imread(frames[i])
        s = tile_w / im.shape[1]
        im = cv2.resize(im, (tile_w, max(1, int(round(im.shape[0] * s)))), interpolation=cv2.INTER_AREA)
        cv2.putText(im, os.path.basename(frames[i]), (5, im.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(im)
    th = max(t.shape[0] for t in tiles)
    rows = []
    for r in range(0, len(tiles), cols):
        row = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles[r:r + cols]]
        row += [np.zeros((th, tile_w, 3), np.uint8)] * (cols - len(row))
        rows.append(np.hstack(row))
    cv2.imwrite(path, np.vstack(rows))
    return path
