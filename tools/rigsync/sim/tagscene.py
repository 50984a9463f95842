"""AprilTag scenes rendered from known camera poses: OpenCV projection and warping, distortion, blur, noise, occlusion.

Frames (as in the rig file): site = ENU; camera x right, y down, z forward; tag frame x right, y up, z out of
the printed face, origin at the tag centre, size_m = the black border's outer edge.  Tag bit patterns come
from libapriltag itself (apriltag_to_image through ctypes), so the scenes carry the real family codes.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

# ---------------------------------------------------------------- geometry

def quat_to_rot(q_wxyz: Sequence[float] | np.ndarray) -> np.ndarray:
    w, x, y, z = (float(v) for v in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """w, x, y, z with w >= 0."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def look_at(p_cam_site: Sequence[float] | np.ndarray, target_site: Sequence[float] | np.ndarray,
            up_site: Sequence[float] = (0.0, 0.0, 1.0), roll_rad: float = 0.0) -> np.ndarray:
    """R_site_from_cam for a camera at p_cam_site whose optical axis (z) points at target_site, image y down."""
    z = np.asarray(target_site, float) - np.asarray(p_cam_site, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_site, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    if roll_rad:
        c, s = math.cos(roll_rad), math.sin(roll_rad)
        R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return R


def facing(p_tag_site: Sequence[float] | np.ndarray, toward_site: Sequence[float] | np.ndarray,
           up_site: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """R_site_from_tag for a tag at p_tag_site whose face (z) points toward toward_site, tag y as up as possible."""
    z = np.asarray(toward_site, float) - np.asarray(p_tag_site, float)
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up_site, float), z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


# ---------------------------------------------------------------- camera and tags

@dataclass
class Camera:
    width: int = 2452
    height: int = 2056
    fx: float = 2400.0
    fy: float = 2400.0
    cx: float = 1226.0
    cy: float = 1028.0
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    model: str = "pinhole"            # pinhole (plumb-bob k1 k2 p1 p2 k3) | equidistant (k1..k4)
    pixel_noise_px: float = 0.5

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        return np.asarray(self.distortion, float)

    def ideal(self) -> bool:
        return self.model == "pinhole" and not np.any(self.D)

    def key(self) -> tuple:
        return (self.width, self.height, self.fx, self.fy, self.cx, self.cy, tuple(self.distortion), self.model)


@dataclass
class Tag:
    id: int
    size_m: float
    p_site_m: np.ndarray
    R_site_from_tag: np.ndarray
    family: str = "tag36h11"

    def corners_site(self) -> np.ndarray:
        """Corners in the detector's order: (-h,-h), (+h,-h), (+h,+h), (-h,+h) in the tag frame."""
        h = self.size_m / 2
        c = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
        return (self.R_site_from_tag @ c.T).T + np.asarray(self.p_site_m, float)


@dataclass
class RigScene:
    camera: Camera
    tags: list
    R_body_from_cam: np.ndarray = field(default_factory=lambda: np.eye(3))
    p_cam_in_body_m: np.ndarray = field(default_factory=lambda: np.zeros(3))


def load_rig(path: str) -> RigScene:
    """Camera, extrinsics and tag map from a rig YAML file (the schema of estimator/rig)."""
    import yaml
    with open(path) as f:
        y = yaml.safe_load(f) or {}
    c = y.get("camera", {}) or {}
    model = c.get("model", "pinhole")
    dist = c.get("distortion", [0.0] * (5 if model == "pinhole" else 4))
    cam = Camera(width=int(c.get("width", 2452)), height=int(c.get("height", 2056)),
                 fx=float(c.get("fx", 2400.0)), fy=float(c.get("fy", 2400.0)),
                 cx=float(c.get("cx", 1226.0)), cy=float(c.get("cy", 1028.0)),
                 distortion=tuple(float(v) for v in dist), model=model,
                 pixel_noise_px=float(c.get("pixel_noise_px", 0.5)))
    t = y.get("tags", {}) or {}
    fam = t.get("family", "tag36h11")
    dsize = float(t.get("default_size_m", 0.16))
    tags = [Tag(int(m["id"]), float(m.get("size_m", dsize)), np.asarray(m["p_tag_in_site_m"], float),
                quat_to_rot(m.get("q_site_from_tag", [1, 0, 0, 0])), fam) for m in (t.get("map") or [])]
    return RigScene(cam, tags, quat_to_rot(c.get("q_body_from_cam", [1, 0, 0, 0])),
                    np.asarray(c.get("p_cam_in_body_m", [0, 0, 0]), float))


def rig_yaml(scene: RigScene, origin: tuple[float, float, float] = (45.0, 5.0, 200.0)) -> str:
    """Rig file text for a scene (what rigsync-tags and the estimator read)."""
    c = scene.camera
    lines = ["# Rig file written by rigsync.sim.tagscene", "site:",
             f"  origin: {{lat_deg: {origin[0]}, lon_deg: {origin[1]}, alt_m: {origin[2]}}}", "camera:",
             f"  model: {c.model}", f"  width: {c.width}", f"  height: {c.height}",
             f"  fx: {c.fx!r}", f"  fy: {c.fy!r}", f"  cx: {c.cx!r}", f"  cy: {c.cy!r}",
             f"  distortion: [{', '.join(repr(float(v)) for v in c.distortion)}]",
             f"  pixel_noise_px: {c.pixel_noise_px!r}",
             f"  q_body_from_cam: [{', '.join(repr(float(v)) for v in rot_to_quat(scene.R_body_from_cam))}]",
             f"  p_cam_in_body_m: [{', '.join(repr(float(v)) for v in scene.p_cam_in_body_m)}]",
             "tags:", f"  family: {scene.tags[0].family if scene.tags else 'tag36h11'}", "  default_size_m: 0.16",
             "  map:"]
    for t in scene.tags:
        q = rot_to_quat(t.R_site_from_tag)
        lines.append(f"    - {{id: {t.id}, size_m: {t.size_m!r}, "
                     f"p_tag_in_site_m: [{', '.join(repr(float(v)) for v in t.p_site_m)}], "
                     f"q_site_from_tag: [{', '.join(repr(float(v)) for v in q)}]}}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- tag patterns from libapriltag

class _ImageU8(ctypes.Structure):
    _fields_ = [("width", ctypes.c_int32), ("height", ctypes.c_int32), ("stride", ctypes.c_int32),
                ("buf", ctypes.POINTER(ctypes.c_uint8))]


class _Family(ctypes.Structure):
    _fields_ = [("ncodes", ctypes.c_uint32), ("codes", ctypes.POINTER(ctypes.c_uint64)),
                ("width_at_border", ctypes.c_int), ("total_width", ctypes.c_int),
                ("reversed_border", ctypes.c_bool)]


@functools.lru_cache(maxsize=None)
def _libapriltag():
    name = ctypes.util.find_library("apriltag") or "libapriltag.so.3"
    lib = ctypes.CDLL(name)
    lib.apriltag_to_image.restype = ctypes.POINTER(_ImageU8)
    lib.apriltag_to_image.argtypes = [ctypes.c_void_p, ctypes.c_int]
    return lib


@functools.lru_cache(maxsize=None)
def _libc():
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.free.argtypes = [ctypes.c_void_p]
    return libc


def _image_u8_free(im):
    # image_u8_destroy is not exported by the Debian build: free the buffer, then the struct (both malloc'ed)
    libc = _libc()
    libc.free(ctypes.cast(im.contents.buf, ctypes.c_void_p))
    libc.free(ctypes.cast(im, ctypes.c_void_p))


@functools.lru_cache(maxsize=None)
def _family(name):
    lib = _libapriltag()
    create = getattr(lib, name + "_create")
    create.restype = ctypes.c_void_p
    fam = create()
    if not fam:
        raise RuntimeError(f"libapriltag: {name}_create failed")
    f = ctypes.cast(fam, ctypes.POINTER(_Family)).contents
    return fam, int(f.ncodes), int(f.width_at_border), int(f.total_width)


@functools.lru_cache(maxsize=4096)
def tag_cells(tag_id: int, family: str = "tag36h11") -> tuple[np.ndarray, int]:
    """The tag's pattern, one uint8 per cell (0 black, 255 white), total_width square, and width_at_border."""
    fam, ncodes, wab, tw = _family(family)
    if not 0 <= tag_id < ncodes:
        raise ValueError(f"{family}: id {tag_id} outside 0..{ncodes - 1}")
    lib = _libapriltag()
    im = lib.apriltag_to_image(fam, int(tag_id))
    try:
        w, h, s = im.contents.width, im.contents.height, im.contents.stride
        a = np.ctypeslib.as_array(im.contents.buf, shape=(h * s,)).reshape(h, s)[:, :w].copy()
    finally:
        _image_u8_free(im)
    return a, wab


# ---------------------------------------------------------------- rendering

def project(camera: Camera, R_site_from_cam: np.ndarray, p_cam_site: np.ndarray,
            pts_site: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distorted pixels of site points (N x 3) and their depth (z in the camera frame)."""
    R_cs = np.asarray(R_site_from_cam, float).T
    pc = (R_cs @ (np.asarray(pts_site, float) - np.asarray(p_cam_site, float)).T).T
    rvec = np.zeros(3)
    tvec = np.zeros(3)
    if camera.model == "equidistant":
        img, _ = cv2.fisheye.projectPoints(pc.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.D)
    else:
        img, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.D)
    return img.reshape(-1, 2), pc[:, 2]


def _ideal(camera, R_site_from_cam, p_cam_site, pts_site):
    R_cs = np.asarray(R_site_from_cam, float).T
    pc = (R_cs @ (np.asarray(pts_site, float) - np.asarray(p_cam_site, float)).T).T
    uv = (camera.K @ (pc / pc[:, 2:3]).T).T[:, :2]
    return uv, pc[:, 2]


@functools.lru_cache(maxsize=4)
def _distort_maps(key):
    """remap tables: for each distorted pixel, the ideal (pinhole, undistorted) pixel it shows."""
    width, height, fx, fy, cx, cy, dist, model = key
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    D = np.asarray(dist, float)
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    if model == "equidistant":
        und = cv2.fisheye.undistortPoints(pts, K, D, P=K)
    else:
        und = cv2.undistortPointsIter(pts, K, D, None, K,
                                      (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-6))
    und = und.reshape(height, width, 2).astype(np.float32)
    return und[:, :, 0].copy(), und[:, :, 1].copy()


def _background(camera, rng, level):
    """A smooth, textured gray background (walls, pipes) so the detector has edges to reject."""
    h, w = camera.height, camera.width
    small = rng.uniform(-1, 1, size=(max(2, h // 64), max(2, w // 64))).astype(np.float32)
    bg = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(level + 35.0 * bg, 0, 255).astype(np.float32)


def render(camera: Camera, R_site_from_cam: np.ndarray, p_cam_site: np.ndarray, tags: Sequence[Tag],
           rng: np.random.Generator | None = None, noise_sigma: float = 2.0, blur_sigma: float = 0.0,
           occluders: Sequence = (), background_level: float = 110.0, black: float = 30.0, white: float = 220.0,
           supersample: int = 4) -> np.ndarray:
    """An 8-bit gray frame of the tags seen from a camera at p_cam_site with attitude R_site_from_cam.

    occluders: (x0, y0, x1, y1, gray) rectangles in distorted pixels painted over the scene (a hand, a pipe).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    img = _background(camera, rng, background_level)
    for t in tags:
        _draw_tag(img, camera, R_site_from_cam, p_cam_site, t, black, white, supersample)
    if not camera.ideal():
        mx, my = _distort_maps(camera.key())
        img = cv2.remap(img, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    for (x0, y0, x1, y1, g) in occluders:
        img[int(max(0, y0)):int(max(0, y1)), int(max(0, x0)):int(max(0, x1))] = g
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        img = img + rng.normal(0.0, noise_sigma, size=img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _draw_tag(img, camera, R_sc, p_c, tag, black, white, S):
    cells, wab = tag_cells(tag.id, tag.family)
    tw = cells.shape[0]
    cell_m = tag.size_m / wab
    half_m = tw * cell_m / 2                                   # the white margin is part of the pattern
    R_st = np.asarray(tag.R_site_from_tag, float)
    # back face or behind the camera: not drawn
    normal = R_st[:, 2]
    if np.dot(normal, np.asarray(p_c, float) - np.asarray(tag.p_site_m, float)) <= 0:
        return
    outer = np.array([[-half_m, -half_m, 0], [half_m, -half_m, 0], [half_m, half_m, 0], [-half_m, half_m, 0]])
    outer_site = (R_st @ outer.T).T + tag.p_site_m
    uv, z = _ideal(camera, R_sc, p_c, outer_site)
    if np.any(z <= 0.05):
        return
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
    H_img, W_img = img.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W_img), min(y1, H_img)
    if x1 <= x0 or y1 <= y0:
        return
    ppc = np.max(np.linalg.norm(np.diff(np.vstack([uv, uv[:1]]), axis=0), axis=1)) / tw  # image px per cell
    tpc = int(np.clip(math.ceil(ppc * S), 2, 256))            # texels per cell
    tex = cv2.resize(np.where(cells > 127, white, black).astype(np.float32), (tw * tpc, tw * tpc),
                     interpolation=cv2.INTER_NEAREST)
    n = tw * tpc
    # texel (i, j) centre -> tag plane (x right, y up), m
    A = np.array([[2 * half_m / n, 0, -half_m + half_m / n], [0, -2 * half_m / n, half_m - half_m / n], [0, 0, 1]])
    R_ct = R_sc.T @ R_st
    t_ct = R_sc.T @ (tag.p_site_m - np.asarray(p_c, float))
    H = camera.K @ np.column_stack([R_ct[:, 0], R_ct[:, 1], t_ct])
    M = np.array([[S, 0, S * (0.5 - x0) - 0.5], [0, S, S * (0.5 - y0) - 0.5], [0, 0, 1]])
    Hp = M @ H @ A
    pw, ph = (x1 - x0) * S, (y1 - y0) * S
    patch = cv2.warpPerspective(tex, Hp, (pw, ph), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0)
    mask = cv2.warpPerspective(np.ones((n, n), np.float32), Hp, (pw, ph), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    patch = cv2.resize(patch, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    mask = cv2.resize(mask, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    roi = img[y0:y1, x0:x1]
    roi[:] = roi * (1 - mask) + patch


# ---------------------------------------------------------------- ready-made scenes for tests and benches

def wall_scene(n_cols: int = 2, n_rows: int = 2, spacing_m: float = 0.5, size_m: float = 0.16, wall_y_m: float = 6.0,
               centre_z_m: float = 1.5, first_id: int = 0, camera: Camera | None = None) -> RigScene:
    """Tags on a wall facing south (toward -y), centred at (0, wall_y_m, centre_z_m), with the example rig's
    extrinsics (camera looking along body x, lever arm 0.10/0/0.05 m)."""
    tags = []
    k = first_id
    for r in range(n_rows):
        for c in range(n_cols):
            x = (c - (n_cols - 1) / 2) * spacing_m
            z = centre_z_m + ((n_rows - 1) / 2 - r) * spacing_m
            p = np.array([x, wall_y_m, z])
            tags.append(Tag(k, size_m, p, facing(p, p - np.array([0.0, 1.0, 0.0]))))
            k += 1
    R_body_from_cam = quat_to_rot([0.5, -0.5, 0.5, -0.5])
    return RigScene(camera or Camera(), tags, R_body_from_cam, np.array([0.10, 0.0, 0.05]))


def view_of_wall(scene: RigScene, distance_m: float, angle_deg: float, rng: np.random.Generator, jitter_m: float = 0.05,
                 jitter_rad: float = 0.02, height_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A camera pose distance_m from the wall centre, angle_deg off the wall normal (in the horizontal plane),
    aimed at the centre with small random pointing errors; returns (R_site_from_cam, p_cam_site)."""
    centre = np.mean([t.p_site_m for t in scene.tags], axis=0)
    a = math.radians(angle_deg)
    p = centre + distance_m * np.array([math.sin(a), -math.cos(a), 0.0])
    p = p + rng.normal(0.0, jitter_m, 3)
    if height_m is not None:
        p[2] = height_m
    target = centre + rng.normal(0.0, jitter_rad * distance_m, 3)
    return look_at(p, target, roll_rad=float(rng.normal(0.0, 0.05))), p


def body_truth(scene: RigScene, R_site_from_cam: np.ndarray, p_cam_site: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMU origin and attitude in the site frame for a camera pose: (p_body_site, R_site_from_body)."""
    R_sb = np.asarray(R_site_from_cam) @ scene.R_body_from_cam.T
    return np.asarray(p_cam_site) - R_sb @ scene.p_cam_in_body_m, R_sb
