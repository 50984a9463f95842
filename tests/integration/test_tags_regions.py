"""rigsync-tags' region detection on Manta-sized (2452 x 2056) rendered frames: the corners and the fix from the
predicted regions are the whole frame's, and a tag that leaves its region brings a whole-frame search that finds
it. (Speed is a benchmark, tests/bench/bench_tags.py, never asserted here.)"""
import dataclasses
import json
import os
import subprocess
import sys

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
    for i in range(4):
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
    walk = files[:4]
    full = run(rig, walk)                          # the baseline: every frame whole, at full resolution
    reg = run(rig, walk, "--regions", "1")         # the same frames as one camera's sequence, by regions
    assert [r["mode"] for r in full] == ["full"] * 4
    # the first frame has nothing to predict from: a whole-frame search; then the tags' regions only
    assert reg[0]["mode"] == "search" and reg[0]["search_reason"] == "first frame"
    assert [r["mode"] for r in reg[1:]] == ["regions"] * 3, [(r["mode"], r["search_reason"]) for r in reg]
    for f, r in zip(full, reg):
        assert len(f["detections"]) == 4
        d = corner_diff(f["detections"], r["detections"])
        assert d is not None and d <= CORNER_TOL_PX, (f["file"], d)
        assert f["fix"] and r["fix"], (f.get("why"), r.get("why"))
        dp = np.linalg.norm(np.array(f["fix"]["p_body_m"]) - np.array(r["fix"]["p_body_m"]))
        assert dp <= POSITION_TOL_M, (f["file"], dp)
        assert r["fix"]["tag_ids"] == f["fix"]["tag_ids"]
    # the regions are crops: far fewer pixels than the frame's 5 Mpx
    for r in reg[1:]:
        assert r["nregions"] >= 1 and r["region_px"] < 0.2 * 2452 * 2056, r["region_px"]
        assert r["from_regions"] == 4 and r["from_search"] == 0


def test_tags_regions_a_tag_that_leaves_its_region_brings_a_search_that_finds_it(frames):
    rig, files = frames
    seq = [files[3], files[4]]                     # tag 3 jumps 0.3 m (about 180 px) between the two frames
    reg = run(rig, seq, "--regions", "1", "--region-margin-px", "24")
    full = run(rig, [files[4]])[0]
    moved = reg[1]
    assert moved["mode"] == "search" and moved["search_reason"] == "missed 1", moved["search_reason"]
    assert moved["missed"] == [3]
    assert sorted(d["id"] for d in moved["detections"]) == [0, 1, 2, 3]
    assert moved["from_regions"] == 3 and moved["from_search"] == 1
    # found by the decimated search, its corners from a full-resolution crop: the full frame's
    d = corner_diff(full["detections"], moved["detections"])
    assert d is not None and d <= CORNER_TOL_PX, d


def test_tags_regions_off_line_defaults_and_help_document_the_choice():
    r = subprocess.run([syn.TAGS, "--help"], check=False, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0
    for word in ("--regions", "--search-every", "--threads", "0.7 Mpx", "--bench"):
        assert word in r.stdout + r.stderr, word
