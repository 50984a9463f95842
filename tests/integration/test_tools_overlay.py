"""rigsync overlay on synthetic frames: assets land within 2 px of their true projection (distorted camera, pose
interpolated between POSE records), assets behind the camera get arrows pointing the way to turn, unreliable
poses draw unreliable labels, and a log without POSE is refused clearly."""
import csv
import math
import os

import cv2
import numpy as np
import pytest
import rigsync
import yaml
from rigsync import logwrite, overlay

T0 = 1_400_000_000 * 10**9
W, H = 320, 240
CAM = {"model": "pinhole", "width": W, "height": H, "fx": 300.0, "fy": 310.0, "cx": 160.3, "cy": 119.7,
       "distortion": [-0.25, 0.08, 0.001, -0.0005, 0.0],
       "q_body_from_cam": [0.5, -0.5, 0.5, -0.5], "p_cam_in_body_m": [0.10, 0.0, 0.05]}
# body frame: x forward, y left, z up; camera z along body x, camera x = -body y (right), camera y = -body z (down)
ASSETS = [  # id, label, position in the body frame at t = 0 (turned into site below)
    ("A", "flange", (4.0, 0.3, 0.2)), ("B", "valve", (6.0, -1.5, -0.6)), ("C", "gauge", (3.0, 1.0, 0.7)),
    ("L", "behind left", (-3.0, 2.0, 0.05)), ("R", "behind right", (-2.0, -4.0, -0.05)),
    ("U", "behind up", (-3.0, 0.0, 2.5))]
V = np.array([1.0, 0.2, 0.0])        # m/s
YAW0, YAW_RATE = 0.3, 0.15            # rad, rad/s


def body_pose(t):
    yaw = YAW0 + YAW_RATE * t
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.array([2.0, -1.0, 1.5]) + V * t


def true_pixel(p_site, t):
    """Plumb-bob projection written out here (not through OpenCV) of a site point at time t."""
    R, p = body_pose(t)
    w, x, y, z = CAM["q_body_from_cam"]
    Rbc = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    pc = (R @ Rbc).T @ (p_site - (p + R @ np.array(CAM["p_cam_in_body_m"])))
    a, b = pc[0] / pc[2], pc[1] / pc[2]
    k1, k2, p1, p2, k3 = CAM["distortion"]
    r2 = a * a + b * b
    rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
    yd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    return np.array([CAM["fx"] * xd + CAM["cx"], CAM["fy"] * yd + CAM["cy"]]), pc


def site_assets():
    R, p = body_pose(0.0)
    return [(i, lab, p + R @ np.array(b)) for i, lab, b in ASSETS]


def write_log(path, pose=True, n_frames=8, unreliable_after_s=1.0):
    ev = []
    for k in range(int(2.0 * 100)):                  # POSE at 100 Hz
        t = k / 100.0
        _, p = body_pose(t)
        m = rigsync.pose_t()
        m.header.t_ns, m.header.t_host_ns, m.header.sync = T0 + k * 10_000_000, T0 + k * 10_000_000, 1
        m.p_m = p.tolist()
        m.q_site_from_body = [math.cos((YAW0 + YAW_RATE * t) / 2), 0.0, 0.0, math.sin((YAW0 + YAW_RATE * t) / 2)]
        m.reliable = t < unreliable_after_s
        if pose:
            ev.append((T0 + k * 10_000_000 + 1000, "POSE", m.encode()))
    rng = np.random.default_rng(3)
    for j in range(n_frames):                        # frames off the POSE instants
        t_ns = T0 + 37_000_000 + j * 200_000_000 + 3_700_000
        im = rigsync.image_t()
        im.header.t_ns, im.header.t_host_ns, im.header.sync, im.header.seq = t_ns, t_ns, 1, j
        im.width, im.height, im.stride, im.pixel_format, im.encoding = W, H, W, "Mono8", 0
        im.data = rng.integers(40, 80, (H, W), dtype=np.uint8).tobytes()
        im.size, im.trigger_seq, im.frame_id = len(im.data), j, j
        ev.append((t_ns + 20_000_000, "CAMERA", im.encode()))
    logwrite.write_events(path, ev, epoch_us=0)


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    d = tmp_path_factory.mktemp("overlay")
    log, rig, assets = str(d / "ov.lcm"), str(d / "rig.yaml"), str(d / "assets.yaml")
    write_log(log)
    with open(rig, "w") as f:
        yaml.safe_dump({"site": {"origin": {"lat_deg": 45.0, "lon_deg": 5.0, "alt_m": 200.0}}, "camera": CAM}, f)
    with open(assets, "w") as f:
        yaml.safe_dump({"assets": [{"id": i, "label": lab, "p_site_m": p.tolist()} for i, lab, p in site_assets()]},
                       f)
    out = str(d / "out")
    r = overlay.run(log, assets, rig, out, progress=False, video_scale=1.0)
    with open(r["csv"]) as f:
        rows = list(csv.DictReader(f))
    return d, out, r, rows


def test_assets_within_2_px_of_their_true_projection(drawn):
    _, out, r, rows = drawn
    assert r["frames"] == 8
    pos = {i: p for i, _, p in site_assets()}
    errs, seen = [], set()
    for row in rows:
        t = (int(row["t_ns"]) - T0) / 1e9
        uv, pc = true_pixel(pos[row["asset"]], t)
        inside = pc[2] > 0 and 0 <= uv[0] < W and 0 <= uv[1] < H
        assert bool(int(row["in_view"])) == inside, row
        if inside:
            errs.append(float(np.hypot(float(row["u_px"]) - uv[0], float(row["v_px"]) - uv[1])))
            seen.add(row["asset"])
    assert seen >= {"A", "B", "C"} and max(errs) < 2.0, (seen, max(errs))
    print(f"overlay pixel error: max {max(errs):.4f} px, median {np.median(errs):.4f} px over {len(errs)} markers")
    # the marker is drawn where the asset is: the frame's pixels there carry the reliable colour
    f0 = cv2.imread(os.path.join(out, "frames", "frame_000000.png"))
    row = next(x for x in rows if x["frame"] == "0" and x["asset"] == "A")
    u, v = round(float(row["u_px"])), round(float(row["v_px"]))
    patch = f0[max(0, v - 10):v + 11, max(0, u - 10):u + 11].reshape(-1, 3)
    assert np.any(np.all(patch == overlay.RELIABLE_BGR, axis=1))


def test_arrows_point_the_way_to_assets_behind_the_camera(drawn):
    _, out, _, rows = drawn
    want = {"L": (-1, 0), "R": (1, 0), "U": (0, -1)}     # left, right, up in the image
    for row in rows:
        if row["asset"] in want:
            assert row["in_view"] == "0" and float(row["depth_m"]) < 0, row
            dx, dy = float(row["arrow_dx"]), float(row["arrow_dy"])
            ex, ey = want[row["asset"]]
            assert dx * ex + dy * ey > 0.9, row
    # drawn at the matching border: reliable-coloured pixels in the left and right edge bands, the top band
    f0 = cv2.imread(os.path.join(out, "frames", "frame_000000.png"))
    col = np.all(f0 == overlay.RELIABLE_BGR, axis=2)
    assert col[:, :12].any() and col[:, -12:].any() and col[:12, :].any()


def test_unreliable_pose_draws_unreliable_labels_and_video_sheet_written(drawn):
    _, out, r, rows = drawn
    late = [x for x in rows if (int(x["t_ns"]) - T0) / 1e9 > 1.05]
    assert late and all(x["reliable"] == "0" for x in late)
    f7 = cv2.imread(os.path.join(out, "frames", "frame_000007.png"))
    assert np.all(f7 == overlay.UNRELIABLE_BGR, axis=2).any()
    assert not np.all(f7 == overlay.RELIABLE_BGR, axis=2).any()
    cap = cv2.VideoCapture(r["video"])
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 8
    sheet = cv2.imread(r["contact_sheet"])
    assert sheet is not None and sheet.shape[1] == 4 * 480


def test_log_without_pose_is_refused(tmp_path, drawn, capsys):
    from rigsync import cli
    d, *_ = drawn
    log = str(tmp_path / "nopose.lcm")
    write_log(log, pose=False, n_frames=2)
    assert cli.main(["overlay", log, "--assets", str(d / "assets.yaml"), "--rig", str(d / "rig.yaml"), "-o",
                     str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "no fused pose channel POSE" in err and "Traceback" not in err
