"""rigsync-tags' region detection on Manta-sized (2452 x 2056) rendered frames: the corners and the fix from the
predicted regions are the whole frame's, and a tag that leaves its region brings a whole-frame search that finds
it. (Speed is a benchmark, tests/bench/bench_tags.py, never asserted here.)"""
import dataclasses
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cv2  # noqa: E402

import test_tags_synthetic as syn  # noqa: E402
from rigsync.sim import tagscene as ts  # noqa: E402

CORNER_TOL_PX = 0.01     # the bound: region corners equal the full frame's
POSITION_TOL_M = 0.001


def run(rig, files, *extra):
    if not os.path.exists(syn.TAGS):
        pytest.fail(f"{syn.TAGS} not built: run `make build`")
    r = subprocess.run([syn.TAGS, "--rig", rig, "--threads", "2", *extra, "--images", *files],
                       check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines()]


def walk_frames(tmp, nframes):
    """The bench's walk (tests/bench/bench_tags.py): a camera passing the wall of four tags 4 m away at 0.5 m/s and
    3 deg/s, 5 cm and 0.3 deg a 10 fps frame; Manta-sized frames. Returns the rig file and the frames."""
    scene = syn.wall(2)
    rig = os.path.join(tmp, "rig-walk.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    rng = np.random.default_rng(8)
    R0, p0 = ts.view_of_wall(scene, 4.0, 15, rng)
    files = []
    for i in range(nframes):
        a = np.radians(0.3 * i)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        img = ts.render(scene.camera, Rz @ R0, p0 + np.array([0.05 * i, 0.0, 0.0]), scene.tags, rng, **syn.RENDER)
        files.append(os.path.join(tmp, f"walk{i:02d}.png"))
        cv2.imwrite(files[-1], img)
    return rig, files


PHOTOS = sorted(glob.glob(os.path.join(REPO, "tests", "data", "apriltag-photos", "*.jpg")))


def bench(files, *extra):
    """`rigsync-tags --bench`: the files as one camera's sequence, each frame detected whole and by regions; its
    summary (corner_max_px, pos_max_mm, missing, ...)."""
    r = subprocess.run([syn.TAGS, "--threads", "2", *extra, "--bench", *files], check=False, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads([x for x in r.stdout.splitlines() if x.startswith('{"bench"')][0])["bench"]


def corner_diff(a, b):
    """Largest corner distance between two detection lists, matched by id and centre (None if one is missing)."""
    worst = 0.0
    if len(a) != len(b):
        return None
    for d in a:
        c = np.array(d["corners_px"])
        m = [e for e in b if e["id"] == d["id"] and np.abs(np.array(e["corners_px"]) - c).max() < 3]
        if len(m) != 1:
            return None
        worst = max(worst, float(np.linalg.norm(np.array(m[0]["corners_px"]) - c, axis=1).max()))
    return worst


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """A camera gliding 3 cm and 0.3 deg a frame past a wall of four tags 4 m away (a 10 fps walk), then the
    same view with tag 3 moved 0.3 m along the wall (it leaves its predicted region)."""
    tmp = tmp_path_factory.mktemp("tags-regions")
    scene = syn.wall(2)
    rig = str(tmp / "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    rng = np.random.default_rng(20)
    R0, p0 = ts.view_of_wall(scene, 4.0, 15, rng)
    files = []
    for i in range(3):
        a = np.radians(0.3 * i)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        R, p = Rz @ R0, p0 + np.array([0.03 * i, 0.0, 0.0])
        img = ts.render(scene.camera, R, p, scene.tags, rng, **syn.RENDER)
        files.append(str(tmp / f"walk{i}.png"))
        cv2.imwrite(files[-1], img)
    moved = [dataclasses.replace(t, p_site_m=t.p_site_m + np.array([0.3, 0.0, 0.0])) if t.id == 3 else t
             for t in scene.tags]
    img = ts.render(scene.camera, R, p, moved, rng, **syn.RENDER)
    files.append(str(tmp / "moved.png"))
    cv2.imwrite(files[-1], img)
    return rig, files


def test_tags_regions_give_the_full_frames_corners_and_fix(frames):
    rig, files = frames
    walk = files[:3]
    full = run(rig, walk)                          # the baseline: every frame whole, at full resolution
    reg = run(rig, walk, "--regions", "1")         # the same frames as one camera's sequence, by regions
    assert [r["mode"] for r in full] == ["full"] * 3
    # the first frame has nothing to predict from: a whole-frame search; then the tags' regions only
    assert reg[0]["mode"] == "search" and reg[0]["search_reason"] == "first frame"
    assert [r["mode"] for r in reg[1:]] == ["regions"] * 2, [(r["mode"], r["search_reason"]) for r in reg]
    for f, r in zip(full, reg):
        assert len(f["detections"]) == 4
        d = corner_diff(f["detections"], r["detections"])
        assert d is not None and d <= CORNER_TOL_PX, (f["file"], d)
        assert f["fix"] and r["fix"], (f.get("why"), r.get("why"))
        dp = np.linalg.norm(np.array(f["fix"]["p_body_m"]) - np.array(r["fix"]["p_body_m"]))
        assert dp <= POSITION_TOL_M, (f["file"], dp)
        assert r["fix"]["tag_ids"] == f["fix"]["tag_ids"]
        # every corner is the final refinement's (libapriltag's alone differ by up to 0.03 px here)
        for x in (f, r):
            assert x["refined"] == len(x["detections"]) and x["refine_kept"] == 0, x["file"]
    # the regions are crops: far fewer pixels than the frame's 5 Mpx
    for r in reg[1:]:
        assert r["nregions"] >= 1 and r["region_px"] < 0.2 * 2452 * 2056, r["region_px"]
        assert r["from_regions"] == 4 and r["from_search"] == 0


def test_tags_regions_two_crops_at_a_time_give_the_corners_of_one_at_a_time(frames):
    # with 2 threads the crops are shared between two detectors (two at a time); with 1, one after the other (the
    # first frame's search is decimated by the thread count: its crops differ, their corners do not)
    rig, files = frames
    two = run(rig, files[:3], "--regions", "1")
    one = run(rig, files[:3], "--regions", "1", "--threads", "1")
    for a, b in zip(one, two):
        assert [d["id"] for d in a["detections"]] == [d["id"] for d in b["detections"]], a["file"]
        assert [d["corners_px"] for d in a["detections"]] == [d["corners_px"] for d in b["detections"]], a["file"]
    for a, b in zip(one[1:], two[1:]):
        assert a["mode"] == b["mode"] == "regions"
        assert a["nregions"] == b["nregions"] >= 4 and a["region_px"] == b["region_px"]


def test_tags_regions_a_tag_that_leaves_its_region_brings_a_search_that_finds_it(frames):
    rig, files = frames
    seq = [files[2], files[3]]                     # tag 3 jumps 0.3 m (about 180 px) between the two frames
    reg = run(rig, seq, "--regions", "1", "--region-margin-px", "24")
    full = run(rig, [files[3]])[0]
    moved = reg[1]
    assert moved["mode"] == "search" and moved["search_reason"] == "missed 1", moved["search_reason"]
    assert moved["missed"] == [3]
    assert sorted(d["id"] for d in moved["detections"]) == [0, 1, 2, 3]
    assert moved["from_regions"] == 3 and moved["from_search"] == 1
    # found by the decimated search, its corners from a full-resolution crop: the full frame's
    d = corner_diff(full["detections"], moved["detections"])
    assert d is not None and d <= CORNER_TOL_PX, d


def test_tags_regions_equal_the_full_frame_on_the_benchs_walk_and_the_photos(tmp_path):
    """The issue's bound on the frames the bench compares: the first 6 of its walk (libapriltag's own corners
    differed by 0.026 px on the 6th, 0.008 on the 3rd: its quad fit moves with the crop; the bench has 12, a minute
    on a loaded box) and each real photo as a standing camera (0.05 px on the small tags of one): with the final
    corner refinement 0.01 px and 1 mm."""
    rig, files = walk_frames(str(tmp_path), 6)
    s = bench(files, "--rig", rig)
    assert s["frames"] == 6 and s["search_frames"] == 1, s           # the first frame searched, then regions
    assert s["missing"] == 0 and s["extra"] == 0 and s["fix_mismatch"] == 0 and s["fixes_compared"] == 6, s
    assert s["corner_max_px"] <= CORNER_TOL_PX, s
    assert s["pos_max_mm"] <= 1000 * POSITION_TOL_M, s
    assert len(PHOTOS) == 3
    for ph in PHOTOS:
        s = bench([ph], "--repeat", "3")
        assert s["frames"] == 3 and s["search_frames"] == 1 and s["missing"] == 0 and s["extra"] == 0, (ph, s)
        assert s["corner_max_px"] <= CORNER_TOL_PX, (ph, s)


def test_tags_regions_off_line_defaults_and_help_document_the_choice():
    r = subprocess.run([syn.TAGS, "--help"], check=False, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0
    for word in ("--regions", "--search-every", "--threads", "0.7 Mpx", "--bench", "--corner-refine"):
        assert word in r.stdout + r.stderr, word


def _pose_msg(t_ns, R_site_from_body, p_body, sigma_att_rad, sigma_p_m):
    import rigsync
    m = rigsync.pose_t()
    m.header = rigsync.header_t()
    m.header.t_ns = t_ns
    m.header.sync = rigsync.header_t.SYNC_LOCKED
    m.p_m = [float(x) for x in p_body]
    m.q_site_from_body = [float(x) for x in ts.rot_to_quat(R_site_from_body)]
    m.cov_att_rad2 = [float(x) for x in (np.eye(3) * sigma_att_rad ** 2 / 3).ravel()]
    m.cov_p_m2 = [float(x) for x in (np.eye(3) * sigma_p_m ** 2 / 3).ravel()]
    m.cov_v_m2_s2 = [float(x) for x in (np.eye(3) * 0.01).ravel()]
    m.reliable = True
    return m.encode()


def test_tags_regions_live_the_fused_pose_puts_a_tag_unseen_last_frame_in_a_region():
    """Live: tag 3 hidden in one frame, visible in the next. With the fused POSE at the frame's instant its region
    comes from the pose and the map, so the frame is detected by regions alone and has all four tags; without a
    POSE only the last detections predict and tag 3 waits for the next whole-frame search."""
    import test_tags_service as svc
    from rigsync.procs import stop_process
    cam = ts.Camera(width=1226, height=1028, fx=1200.0, fy=1200.0, cx=613.0, cy=514.0)
    scene = ts.wall_scene(2, 2, camera=cam)
    url = "udpm://239.255.76.67:7745?ttl=0&recv_buf_size=4194304"
    tmp = tempfile.TemporaryDirectory(prefix="tags-regions-live-")
    rig = os.path.join(tmp.name, "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    bus = svc.Bus(url)
    p = subprocess.Popen([syn.TAGS, "--rig", rig, "--lcm", url, "--threads", "2"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        assert bus.wait(lambda: bus.health, svc.WAIT_S), "no HEALTH from rigsync-tags"
        rng = np.random.default_rng(26)
        R, pc = ts.view_of_wall(scene, 3.0, 15, rng)
        corners, _ = ts.project(cam, R, pc, scene.tags[3].corners_site())
        (x0, y0), (x1, y1) = corners.min(0) - 15, corners.max(0) + 15
        hidden = ts.render(cam, R, pc, scene.tags, rng, noise_sigma=4.0, blur_sigma=0.8,
                           occluders=[(x0, y0, x1, y1, 110.0)])
        pc2 = pc + np.array([0.01, 0.0, 0.0])
        shown = ts.render(cam, R, pc2, scene.tags, rng, noise_sigma=4.0, blur_sigma=0.8)
        p_b, R_sb = ts.body_truth(scene, R, pc2)

        def frame(img, seq, t_ns):
            bus.publish_frame(img, seq=seq, t_ns=t_ns)
            assert bus.wait(lambda: any(t.header.t_ns == t_ns for t in bus.tags), svc.WAIT_S), seq
            h = len(bus.health)
            assert bus.wait(lambda: len(bus.health) > h, svc.WAIT_S)
            return sorted(d.id for d in [t for t in bus.tags if t.header.t_ns == t_ns][0].detections)

        for with_pose, t0 in ((True, svc.T0_NS), (False, svc.T0_NS + 60_000_000_000)):
            assert frame(hidden, 1, t0) == [0, 1, 2]
            searched0, pose0 = bus.extra("frames_searched"), bus.extra("frames_pose_predicted")
            regions0 = bus.extra("frames_regions")
            t1 = t0 + 100_000_000
            if with_pose:
                bus.lc.publish("POSE", _pose_msg(t1 - 1_000_000, R_sb, p_b, np.radians(0.5), 0.02))
                time.sleep(0.2)
            ids = frame(shown, 2, t1)
            assert bus.extra("frames_searched") == searched0, "the frame was searched whole"
            assert bus.extra("frames_regions") == regions0 + 1
            if with_pose:
                assert ids == [0, 1, 2, 3], ids
                assert bus.extra("frames_pose_predicted") == pose0 + 1
            else:
                assert ids == [0, 1, 2], ids          # nothing predicted tag 3: not looked for in this frame
                assert bus.extra("frames_pose_predicted") == pose0
        assert bus.extra("fixes") == 4 and bus.extra("frames_without_fix") == 0
    finally:
        stop_process(p, timeout=10)
        bus.close()
        tmp.cleanup()
