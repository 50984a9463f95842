"""The tag scene renderer: real tag36h11 codes in the right orientation, corner order, and rig files that round-trip."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))
import cv2  # noqa: E402

from rigsync.sim import tagscene as ts  # noqa: E402

TAGS = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin", "rigsync-tags")


def test_tags_scene_patterns_are_the_family_codes():
    cells, wab = ts.tag_cells(0)
    assert cells.shape == (10, 10) and wab == 8
    assert np.all(cells[0, :] == 255) and np.all(cells[:, 0] == 255)          # white margin
    assert np.all(cells[1, 1:9] == 0) and np.all(cells[8, 1:9] == 0)          # black border
    assert not np.array_equal(ts.tag_cells(0)[0], ts.tag_cells(1)[0])
    with pytest.raises(ValueError):
        ts.tag_cells(587)                                                      # tag36h11 has 587 codes


def test_tags_scene_rendered_ids_and_corner_order_are_detected_as_drawn(tmp_path):
    cam = ts.Camera(width=900, height=700, fx=900.0, fy=900.0, cx=450.0, cy=350.0)
    ids = [0, 7, 123, 586]
    tags = []
    for k, tid in enumerate(ids):
        p = np.array([(k - 1.5) * 0.3, 2.0, 1.5 + 0.1 * (k % 2)])
        R = ts.facing(p, p - np.array([0, 1.0, 0]))
        if k == 2:   # one tag printed upside down: the detector's corner 0 must follow the tag, not the image
            R = R @ np.diag([-1.0, -1.0, 1.0])
        tags.append(ts.Tag(tid, 0.16, p, R))
    p_c = np.array([0.1, 0.0, 1.55])
    R_c = ts.look_at(p_c, [0.0, 2.0, 1.55])
    img = ts.render(cam, R_c, p_c, tags, np.random.default_rng(1), noise_sigma=3.0, blur_sigma=0.8)
    path = str(tmp_path / "ids.png")
    cv2.imwrite(path, img)
    r = subprocess.run([TAGS, "--images", path], capture_output=True, text=True, check=True)
    dets = {d["id"]: np.array(d["corners_px"]) for d in json.loads(r.stdout)["detections"]}
    assert sorted(dets) == ids
    for t in tags:
        want, _ = ts.project(cam, R_c, p_c, t.corners_site())
        assert np.abs(dets[t.id] - want).max() < 0.5, (t.id, dets[t.id] - want)


def test_tags_scene_rig_file_round_trips_and_loads_in_the_service(tmp_path):
    scene = ts.wall_scene(2, 2)
    text = ts.rig_yaml(scene)
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    back = ts.load_rig(str(path))
    assert back.camera.key() == scene.camera.key()
    assert np.allclose(back.R_body_from_cam, scene.R_body_from_cam)
    assert np.allclose(back.p_cam_in_body_m, scene.p_cam_in_body_m)
    for a, b in zip(back.tags, scene.tags):
        assert a.id == b.id and a.size_m == b.size_m
        assert np.allclose(a.p_site_m, b.p_site_m) and np.allclose(a.R_site_from_tag, b.R_site_from_tag)
    example = ts.load_rig(os.path.join(REPO, "estimator", "rig.example.yaml"))
    assert [t.id for t in example.tags] == [0, 1]
    # the service names the file and the key of a bad value
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("fx: 2400.0", "fx: -3"))
    img = tmp_path / "x.png"
    cv2.imwrite(str(img), np.zeros((8, 8), np.uint8))
    r = subprocess.run([TAGS, "--rig", str(bad), "--images", str(img)], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.yaml" in r.stderr and "camera.fx" in r.stderr, r.stderr
