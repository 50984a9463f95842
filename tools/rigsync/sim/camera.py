"""Camera simulator: the fake GigE Vision cameras (ours, tests/camera/rs_fake_camera, and Aravis' own), the exact
pixels they serve, their truth files, and checks of received image_t frames against them.

Both fakes must run in a private network namespace (tests/camera/netns.sh): GigE Vision discovery broadcasts
on every interface, and no camera traffic may leave the machine.
"""
from __future__ import annotations

import os
import shutil

import numpy as np

from .. import paths

#: the Manta G-504B sensor our fake serves by default
MANTA_WIDTH = 2452
MANTA_HEIGHT = 2056


def fake_camera_binary() -> str:
    """Path of our fake camera (built into build/tests by `make`)."""
    p = os.path.join(paths.BUILD, "tests", "rs_fake_camera")
    if not os.path.exists(p):
        raise FileNotFoundError(f"rs_fake_camera not built: run `make` (looked for {p})")
    return p


def aravis_fake_binary() -> str | None:
    """Aravis' own fake camera (Debian aravis-tools), or None."""
    return shutil.which("arv-fake-gv-camera-0.8")


def fake_camera_cmd(serial: str = "RS01", truth: str | None = None, loss_permille: float = 0.0,
                    sensor: tuple[int, int] = (MANTA_WIDTH, MANTA_HEIGHT), skew_ppm: float = 40.0,
                    interface: str = "127.0.0.1", scene: str | None = None, latch: bool = False) -> list[str]:
    """Command line of our fake camera; it is found as Aravis-Fake-<serial> (device id <serial>)."""
    cmd = [fake_camera_binary(), "--interface", interface, "--serial", serial,
           "--sensor", f"{sensor[0]}x{sensor[1]}", "--skew-ppm", str(skew_ppm)]
    if loss_permille:
        cmd += ["--loss-permille", str(loss_permille)]
    if truth:
        cmd += ["--truth", truth]
    if scene:
        cmd += ["--scene", scene]  # the sensor takes the scene's size
    if latch:
        cmd += ["--latch"]  # GevTimestampControlLatch / GevTimestampValue, as on the Manta
    return cmd


def aravis_fake_cmd(serial: str = "GV01", loss_permille: float = 0.0, interface: str = "127.0.0.1") -> list[str]:
    cmd = [aravis_fake_binary() or "arv-fake-gv-camera-0.8", "-i", interface, "-s", serial]
    if loss_permille:
        cmd += ["-r", str(loss_permille)]
    return cmd


def our_pattern(counter: int, height: int, stride: int) -> np.ndarray:
    """The bytes our fake fills frame `counter` with: (x + 3 y + 7 n) & 0xff, counter in bytes 0..7 of row 0."""
    x = np.arange(stride, dtype=np.int64)[None, :]
    y = np.arange(height, dtype=np.int64)[:, None]
    img = ((x + 3 * y + 7 * counter) & 0xFF).astype(np.uint8)
    flat = img.reshape(-1)
    flat[:8] = np.frombuffer(int(counter).to_bytes(8, "little"), dtype=np.uint8)
    return img


def scene_frame(scene: np.ndarray, counter: int, height: int, width: int, x0: int = 0, y0: int = 0) -> np.ndarray:
    """What our fake serves with --scene: the scene cropped to the ROI, the counter in bytes 0..7."""
    img = np.zeros((height, width), np.uint8)
    crop = scene[y0:y0 + height, x0:x0 + width]
    img[:crop.shape[0], :crop.shape[1]] = crop
    flat = img.reshape(-1)
    flat[:8] = np.frombuffer(int(counter).to_bytes(8, "little"), dtype=np.uint8)
    return img


def write_pgm(path: str, img: np.ndarray) -> None:
    """An 8-bit grey image as a binary PGM (the format our fake's --scene reads)."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    with open(path, "wb") as f:
        f.write(b"P5 %d %d 255\n" % (img.shape[1], img.shape[0]))
        f.write(img.tobytes())


def read_pgm(path: str) -> np.ndarray:
    with open(path, "rb") as f:
        data = f.read()
    parts = data.split(maxsplit=4)
    w, h = int(parts[1]), int(parts[2])
    return np.frombuffer(parts[4][:w * h], dtype=np.uint8).reshape(h, w)


def render_tag_scene(path: str, seed: int = 0, distance_m: float = 3.0, angle_deg: float = 15.0) -> tuple:
    """Renders a wall of AprilTags seen by the Manta (rigsync.sim.tagscene) into a PGM for --scene.
    Returns (image, scene, R_site_from_cam, p_cam_site) so tests know the truth of the view."""
    from . import tagscene
    rng = np.random.default_rng(seed)
    scene = tagscene.wall_scene()
    R, p = tagscene.view_of_wall(scene, distance_m, angle_deg, rng)
    img = tagscene.render(scene.camera, R, p, scene.tags, rng=rng)
    write_pgm(path, img)
    return img, scene, R, p


def aravis_pattern(frame_id: int, height: int, width: int) -> np.ndarray:
    """Aravis' fake (diagonal ramp, Mono8, default exposure and gain): (x + y + frame_id) % 255."""
    x = np.arange(width, dtype=np.int64)[None, :]
    y = np.arange(height, dtype=np.int64)[:, None]
    return ((x + y + int(frame_id)) % 255).astype(np.uint8)


def frame_pixels(msg: object) -> np.ndarray:
    """The pixels of an image_t as a (height, stride) uint8 array (raw Mono8, or decoded from PNG)."""
    if msg.encoding == 1:  # ENCODING_PNG
        import io

        from PIL import Image
        img = np.asarray(Image.open(io.BytesIO(bytes(msg.data))))
        return img.reshape(msg.height, -1)
    return np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.stride)


def counter_of(msg: object) -> int:
    """The counter our fake burnt into bytes 0..7 of the frame."""
    return int.from_bytes(frame_pixels(msg).reshape(-1)[:8].tobytes(), "little")


def check_our_frame(msg: object) -> tuple[int, bool]:
    """(counter, exact): the counter in the pixels and whether every byte is the one our fake sent."""
    px = frame_pixels(msg)
    n = int.from_bytes(px.reshape(-1)[:8].tobytes(), "little")
    return n, bool(np.array_equal(px, our_pattern(n, px.shape[0], px.shape[1])))


def check_aravis_frame(msg: object) -> bool:
    px = frame_pixels(msg)
    return bool(np.array_equal(px[:, :msg.width], aravis_pattern(msg.frame_id, msg.height, msg.width)))


def read_truth(path: str) -> list[dict]:
    """Our fake's truth file: one dict per frame it filled (counter, frame_id, t_dev, t_start_ns, exposure_us, w, h)."""
    rows = []
    if not os.path.exists(path):
        return rows
    with open(path) as f:
        for line in f:
            p = line.split()
            if len(p) != 7:
                continue  # the last line may be cut short by a kill
            rows.append(dict(counter=int(p[0]), frame_id=int(p[1]), t_dev=int(p[2]), t_start_ns=int(p[3]),
                             exposure_us=int(p[4]), width=int(p[5]), height=int(p[6])))
    return rows


def truth_mid_exposure_ns(row: dict) -> int:
    """The true middle of exposure (host CLOCK_MONOTONIC) of a truth row: what image_t.header.t_ns should be."""
    return row["t_start_ns"] + row["exposure_us"] * 500


#: what an LCM receiver of full frames must add to its udpm URL (see systemd/README.md: without it, none arrive)
RECV_BUF_QUERY = "recv_buf_size=8388608"


def with_recv_buf(url: str) -> str:
    """The udpm URL with a receive buffer big enough for full frames (unchanged when it has one already)."""
    if not url.startswith("udpm://") or "recv_buf_size=" in url:
        return url
    return url + ("&" if "?" in url else "?") + RECV_BUF_QUERY


def rig_parts(out_dir: str, url: str, fps: float = 2.0, scene: bool = True, seed: int = 0,
              serial: str = "RS01") -> tuple:
    """The camera's (simulator, service) pair for rigsync.sim.rig: our fake serving a rendered tag scene (or the
    counter pattern) and rigsync-camera on it. The whole rig must then run inside tests/camera/netns.sh, and
    the rig's lcm-logger URL needs with_recv_buf(url). Returns ((name, argv, False), (name, argv, False)) and
    the truth file of the fake."""
    truth = os.path.join(out_dir, "camera-truth.txt")
    pgm = None
    if scene:
        pgm = os.path.join(out_dir, "camera-scene.pgm")
        render_tag_scene(pgm, seed=seed)
    sim = ("sim-camera", fake_camera_cmd(serial=serial, truth=truth, scene=pgm), False)
    svc = ("rigsync-camera", [paths.service("rigsync-camera"), "--camera", f"Aravis-Fake-{serial}", "--fps", str(fps),
                              "--lcm", url], False)
    return sim, svc, truth
