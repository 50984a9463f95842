"""The camera's views of the moving rig: renders each frame from the camera's pose at its mid-exposure, ahead of time,
for our fake camera's --scene-list (one "t_mid_host_ns path.pgm" line per view).

The fake free-runs at fps on its own grid: the renderer learns the grid's phase from the fake's first frames (its
truth file: exposure start and length of each frame, before any view is served) and renders view j for the instant
boundary_j - exposure / 2 - 2 ms; the fake serves each frame the view nearest its natural mid-exposure and declares
the view's instant as the frame's exposure, so the rendered pose is the pose at the frame's mid-exposure. During the
motion's outages the tag boards are out of view (the frame shows the background only). Views are written a little
ahead of their instant and deleted once past; the folder is removed at the end. Usage: python -m rigsync.sim.scenecam
--dir D --list F --start-ns NS --fps 2 ...
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import time

import numpy as np

NS = 1_000_000_000


class ViewRenderer:
    """Views of the run: the run's fixed background (blurred once), the tags drawn from the camera's pose, blurred
    around them, and one of a few fixed noise fields (rolled per frame). The same pixels as tagscene.render with the
    same blur for an undistorted camera, at a fraction of its cost; a distorted camera goes through tagscene.render."""

    def __init__(self, m, seed: int, noise_sigma: float = 3.0, blur_sigma: float = 0.8) -> None:
        import cv2

        from . import tagscene as ts
        self.m, self.seed, self.blur = m, seed, blur_sigma
        self.noise_sigma = noise_sigma
        cam = m.camera
        bg = ts._background(cam, np.random.default_rng([seed, 51]), 110.0)
        self.bg = cv2.GaussianBlur(bg, (0, 0), blur_sigma) if blur_sigma > 0 else bg
        rng = np.random.default_rng([seed, 52])
        self.noise = [rng.standard_normal((cam.height, cam.width), dtype=np.float32) * noise_sigma for _ in range(3)]

    def view(self, t_s: float, k: int) -> np.ndarray:
        import cv2

        from . import tagscene as ts
        m = self.m
        R, p = m.camera_pose(t_s)
        tags = m.tags if m.tags_in_view(t_s)[0] else []
        if not m.camera.ideal():
            return ts.render(m.camera, R, p, tags, np.random.default_rng([self.seed, 53, k]),
                             noise_sigma=self.noise_sigma, blur_sigma=self.blur)
        img = self.bg.copy()
        boxes = []
        for tag in tags:
            uv, z = ts._ideal(m.camera, R, p, tag.corners_site())
            if np.all(z > 0.05):
                boxes.append(np.concatenate([uv.min(0), uv.max(0)]))
            ts._draw_tag(img, m.camera, R, p, tag, 30.0, 220.0, 4)
        if boxes and self.blur > 0:
            # blur where the tags were drawn (their white margins included), as tagscene.render blurs the frame
            b = np.array(boxes)
            pad = int(6 * self.blur) + 30
            x0, y0 = (np.floor(b[:, :2].min(0)).astype(int) - pad).clip(0)
            x1 = int(min(img.shape[1], np.ceil(b[:, 2].max()) + pad))
            y1 = int(min(img.shape[0], np.ceil(b[:, 3].max()) + pad))
            if x1 > x0 and y1 > y0:
                img[y0:y1, x0:x1] = cv2.GaussianBlur(img[y0:y1, x0:x1], (0, 0), self.blur)
        n = self.noise[k % 3]
        if k % 2:
            n = n[::-1]
        return cv2.convertScaleAbs(cv2.add(img, n))


def render_view(m, t_s: float, seed: int, k: int) -> np.ndarray:
    """One view at motion time t_s (a renderer built for it)."""
    return ViewRenderer(m, seed).view(t_s, k)


def write_pgm_atomic(path: str, img: np.ndarray) -> None:
    from .camera import write_pgm
    write_pgm(path + ".tmp", img)
    os.replace(path + ".tmp", path)


def _learn_grid(truth_path: str, period_ns: int, end_ns: int, frames: int = 4) -> tuple[int, int] | None:
    """(a grid instant, exposure ns) of the fake's free-running frames from its first frames' truth lines (exposure
    start and length): its frames end on the grid (they are filled when due), the first one excepted (it comes when
    the acquisition starts). None when no frames came by end_ns."""
    from .camera import read_truth
    while time.clock_gettime_ns(time.CLOCK_MONOTONIC) < end_ns:
        rows = read_truth(truth_path)[1:]
        if len(rows) >= frames:
            ends = np.array([r["t_start_ns"] + r["exposure_us"] * 1000 for r in rows], np.int64)
            ph = (ends - ends[-1] + period_ns // 2) % period_ns - period_ns // 2   # about the newest frame's end
            return int(ends[-1] + np.median(ph)), int(rows[-1]["exposure_us"]) * 1000
        time.sleep(0.2)
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rigsync.sim.scenecam", description=__doc__)
    p.add_argument("--dir", required=True, help="folder for the views (created; removed at the end)")
    p.add_argument("--list", required=True, help="the list our fake camera reads (--scene-list)")
    p.add_argument("--start-ns", type=int, required=True, help="CLOCK_MONOTONIC ns of the motion's start")
    p.add_argument("--fps", type=float, default=1.0, help="the camera's frame rate, Hz")
    p.add_argument("--duration", type=float, required=True, help="seconds of views after --start-ns")
    p.add_argument("--motion", default="trolley")
    p.add_argument("--motion-duration", type=float, help="length of the motion, s (default --duration)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rig", help="rig file of the run (camera and mounting)")
    p.add_argument("--camera-truth", help="the fake camera's truth file (its frame grid's phase)")
    p.add_argument("--ahead", type=float, default=2.0, help="render this many seconds ahead (default 2)")
    p.add_argument("--first", help="write the view at the motion's start here and exit (the fake's --scene)")
    a = p.parse_args(argv)
    # (no larger CPU share than the other processes: the logger must not be starved; on a host too loaded to render
    # a view a second the fake serves blank frames, counted and said in the summary)
    from . import motion
    m = motion.from_args(a.motion, a.motion_duration or a.duration, a.seed, a.rig, camera=True)
    vr = ViewRenderer(m, a.seed)
    if a.first:
        write_pgm_atomic(a.first, vr.view(0.0, 0))
        return 0
    os.makedirs(a.dir, exist_ok=True)
    period_ns = int(NS / a.fps)
    end_ns = a.start_ns + int(a.duration * NS)
    rendered, late, written, render_s = 0, 0, [], []
    try:
        grid = _learn_grid(a.camera_truth, period_ns, end_ns) if a.camera_truth else (a.start_ns, 0)
        if grid is None:
            print("scenecam: the fake camera served no frame: no views rendered", file=sys.stderr)
            return 1
        phase_ns, exposure_ns = grid
        with open(a.list, "a") as lst:
            # the first view due after now (before the motion starts the rig stands still at its first pose)
            now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            j = (now - phase_ns) // period_ns + 1
            while True:
                t_mid = phase_ns + j * period_ns - exposure_ns // 2 - 2_000_000
                if t_mid > end_ns:
                    break
                now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                if t_mid < now + 50_000_000:           # too late to be served: skip it
                    j += 1
                    late += 1
                    continue
                if t_mid - now > a.ahead * NS:
                    time.sleep(min(0.5, (t_mid - now - a.ahead * NS) / NS))
                    continue
                t0 = time.perf_counter()
                path = os.path.join(a.dir, f"view-{j % 1000000:06d}.pgm")
                write_pgm_atomic(path, vr.view((t_mid - a.start_ns) / NS, int(j % 1000000)))
                render_s.append(time.perf_counter() - t0)
                lst.write(f"{t_mid} {path}\n")
                lst.flush()
                written.append((t_mid, path))
                rendered += 1
                j += 1
                # views well past their instant have been served: delete them
                while written and written[0][0] < now - 3 * NS:
                    try:
                        os.unlink(written.pop(0)[1])
                    except FileNotFoundError:
                        pass
            time.sleep(2.0)
    finally:
        shutil.rmtree(a.dir, ignore_errors=True)
    med = float(np.median(render_s)) * 1e3 if render_s else float("nan")
    print(f"scenecam: {rendered} views rendered (median {med:.0f} ms each), {late} too late", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
