"""Accuracy of rigsync-tags fixes on tag scenes rendered from known poses: distance, angle, NEES, occlusion, lenses."""
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))
import cv2  # noqa: E402

from rigsync.sim import tagscene as ts  # noqa: E402

TAGS = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin", "rigsync-tags")

# Rendering: sensor noise 10 grey levels, optics blur 1.2 px, a dull print (black 60, white 180).  At that
# image quality the refined corners (estimator/tags/tags_refine.cpp) are off the truth by 0.11 px median, but the
# errors of one tag's corners are correlated (they come from four fitted edges), so the effective corner noise that
# makes the fix covariance consistent is 0.10 px (the rig's camera.pixel_noise_px), the value that puts two
# independent seed sets (11 and 33: mean NEES 3.1 and 2.9) inside the 95 % NEES band; with libapriltag's corners it
# was 0.13 (at 0.13 the refined corners' NEES were 1.85 and 1.72, under the band).
RENDER = dict(noise_sigma=10.0, blur_sigma=1.2, black=60.0, white=180.0)
PIXEL_NOISE_PX = float(os.environ.get("RIGSYNC_TAGS_PIXEL_NOISE_PX", "0.10"))
SEED = int(os.environ.get("RIGSYNC_TAGS_SEED", "11"))
CHI2_3_999 = 16.27   # chi-square, 3 dof, 99.9 %


def chi2_ppf(p, k):
    """Chi-square quantile (Wilson-Hilferty; good to a percent for k >= 3)."""
    z = {0.025: -1.959964, 0.975: 1.959964, 0.005: -2.575829, 0.995: 2.575829}[p]
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


def mean_nees_band(n, dof=3):
    """95 % band of the mean of n NEES values of dof degrees of freedom each."""
    return chi2_ppf(0.025, n * dof) / n, chi2_ppf(0.975, n * dof) / n


def run_tags(rig_path, files, *extra):
    if not os.path.exists(TAGS):
        pytest.fail(f"{TAGS} not built: run `make build`")
    r = subprocess.run([TAGS, "--rig", rig_path, "--threads", "2", *extra, "--images", *files],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(out) == len(files)
    return out


def render_cases(scene, cases, out_dir, seed, occluders=None, render=RENDER):
    """cases: (distance_m, angle_deg) pairs; returns a list of dicts with the file and the truth."""
    os.makedirs(out_dir, exist_ok=True)
    rig = os.path.join(out_dir, "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    rng = np.random.default_rng(seed)
    frames = []
    for i, (d, a) in enumerate(cases):
        R, p = ts.view_of_wall(scene, d, a, rng)
        occ = occluders(scene, R, p) if occluders else ()
        img = ts.render(scene.camera, R, p, scene.tags, rng, occluders=occ, **render)
        path = os.path.join(out_dir, f"f{i:03d}_d{d:g}_a{a:g}.png")
        cv2.imwrite(path, img)
        p_b, R_sb = ts.body_truth(scene, R, p)
        frames.append(dict(file=path, distance_m=d, angle_deg=a, p_body=p_b, R_site_from_body=R_sb,
                           R_site_from_cam=R, p_cam=p))
    return rig, frames


def evaluate(frames, results):
    rows = []
    for fr, res in zip(frames, results):
        row = dict(distance_m=fr["distance_m"], angle_deg=fr["angle_deg"], ntags=len(res["detections"]),
                   detect_ms=res["detect_ms"], fix=res["fix"] is not None, why=res.get("why", ""))
        if res["fix"]:
            e = np.array(res["fix"]["p_body_m"]) - fr["p_body"]
            P = np.array(res["fix"]["cov_p_m2"]).reshape(3, 3)
            row.update(err_m=float(np.linalg.norm(e)), err_h_m=float(np.linalg.norm(e[:2])),
                       sigma_m=float(math.sqrt(np.trace(P))), nees=float(e @ np.linalg.solve(P, e)),
                       used=len(res["fix"]["tag_ids"]), ids=res["fix"]["tag_ids"],
                       ambiguous=res["fix"]["ambiguous"], reproj_px=res["fix"]["reproj_rms_px"])
            q = np.array(res["fix"]["q_site_from_body"])
            dR = ts.quat_to_rot(q).T @ fr["R_site_from_body"]
            row["att_err_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2))))
        rows.append(row)
    return rows


def table(rows):
    lines = [f"{'dist m':>6} {'angle':>5} {'tags':>4} {'err mm':>8} {'horiz mm':>8} {'sigma mm':>8} {'NEES':>6} "
             f"{'att deg':>7} {'detect ms':>9}"]
    for r in rows:
        if r["fix"]:
            lines.append(f"{r['distance_m']:6g} {r['angle_deg']:5g} {r['used']:4d} {1000 * r['err_m']:8.1f} "
                         f"{1000 * r['err_h_m']:8.1f} {1000 * r['sigma_m']:8.1f} {r['nees']:6.2f} "
                         f"{r['att_err_deg']:7.3f} {r['detect_ms']:9.0f}")
        else:
            lines.append(f"{r['distance_m']:6g} {r['angle_deg']:5g} {r['ntags']:4d}   no fix: {r['why']}")
    return "\n".join(lines)


def wall(n=2, camera=None):
    scene = ts.wall_scene(n, n, camera=camera)
    scene.camera.pixel_noise_px = PIXEL_NOISE_PX
    return scene


@pytest.fixture(scope="module")
def wall_rows():
    cases = [(d, a) for d in (1, 2, 4, 7, 10) for a in (0, 40) for _ in range(2)]
    with tempfile.TemporaryDirectory(prefix="tags-syn-") as tmp:
        rig, frames = render_cases(wall(2), cases, tmp, seed=SEED)
        return evaluate(frames, run_tags(rig, [f["file"] for f in frames]))


def test_tags_synthetic_fix_from_four_tags_at_1_to_10_m(wall_rows):
    print("\n" + table(wall_rows))
    assert all(r["fix"] for r in wall_rows), [r["why"] for r in wall_rows if not r["fix"]]
    for r in wall_rows:
        assert r["used"] >= 3
        # error bounds by distance: a few mm close in, the frontal planar ambiguity dominates far out
        bound = 0.01 if r["distance_m"] <= 2 else 0.05 if r["distance_m"] <= 4 else 0.6
        assert r["err_m"] < bound, r
        assert r["att_err_deg"] < 2.0, r
    near = [r["err_m"] for r in wall_rows if r["distance_m"] <= 2]
    assert max(near) < 0.005


def test_tags_synthetic_four_tag_covariance_is_consistent(wall_rows):
    nees = [r["nees"] for r in wall_rows]
    lo, hi = mean_nees_band(len(nees))
    print(f"\nmean NEES {np.mean(nees):.2f} over {len(nees)} fixes, 95 % band [{lo:.2f}, {hi:.2f}]")
    assert lo <= np.mean(nees) <= hi
    assert sum(n > CHI2_3_999 for n in nees) <= 1


def test_tags_synthetic_single_tag_covariance_covers_the_error():
    cases = [(d, a) for d in (1, 2, 4) for a in (0, 30)]
    with tempfile.TemporaryDirectory(prefix="tags-syn1-") as tmp:
        rig, frames = render_cases(wall(1), cases, tmp, seed=SEED + 1)
        rows = evaluate(frames, run_tags(rig, [f["file"] for f in frames]))
    print("\n" + table(rows))
    assert all(r["fix"] for r in rows)
    nees = [r["nees"] for r in rows]
    # a lone tag is conservative by design (correlated corner errors, pose flips): the mean may be low, not high
    assert np.mean(nees) <= mean_nees_band(len(nees))[1]
    assert sum(n > CHI2_3_999 for n in nees) <= 1
    assert max(r["err_m"] for r in rows if r["distance_m"] <= 2) < 0.05


def _hide_tag0_and_half_of_tag1(scene, R, p):
    occ = []
    for t, frac in ((scene.tags[0], 1.0), (scene.tags[1], 0.5)):
        uv, _ = ts.project(scene.camera, R, p, t.corners_site())
        x0, y0 = uv.min(axis=0) - 8
        x1, y1 = uv.max(axis=0) + 8
        occ.append((x0, y0, x0 + frac * (x1 - x0), y1, 90.0))
    return occ


def test_tags_synthetic_partial_occlusion_keeps_a_fix_from_the_visible_tags():
    with tempfile.TemporaryDirectory(prefix="tags-occ-") as tmp:
        rig, frames = render_cases(wall(2), [(3, 20), (5, 0)], tmp, seed=SEED + 2,
                                   occluders=_hide_tag0_and_half_of_tag1)
        results = run_tags(rig, [f["file"] for f in frames])
        rows = evaluate(frames, results)
    print("\n" + table(rows))
    for r, res in zip(rows, results):
        seen = {d["id"] for d in res["detections"]}
        assert 0 not in seen and 1 not in seen, seen
        assert r["fix"] and r["used"] == 2 and sorted(r["ids"]) == [2, 3]
        assert r["nees"] < CHI2_3_999, r


@pytest.mark.parametrize("model,dist", [("pinhole", (-0.18, 0.06, 0.0004, -0.0003, 0.0)),
                                        ("equidistant", (0.03, -0.01, 0.002, 0.0))])
def test_tags_synthetic_distorted_lens_is_undistorted_before_the_solve(model, dist):
    # a 2x2-binned Manta (1226 x 1028) keeps the distortion maps small
    cam = ts.Camera(width=1226, height=1028, fx=700.0 if model == "equidistant" else 1200.0,
                    fy=700.0 if model == "equidistant" else 1200.0, cx=613.0, cy=514.0, distortion=dist,
                    model=model)
    scene = wall(3, camera=cam)   # 3 x 3 tags reach well off-axis, where the distortion is large
    with tempfile.TemporaryDirectory(prefix="tags-lens-") as tmp:
        rig, frames = render_cases(scene, [(2.0, 25)], tmp, seed=SEED + 3)
        rows = evaluate(frames, run_tags(rig, [f["file"] for f in frames]))
        # the same frames solved as if the lens had no distortion must be clearly worse
        with open(rig) as f:
            text = f.read()
        zero = ", ".join(["0.0"] * 5)
        bad_rig = os.path.join(tmp, "rig-nodist.yaml")
        with open(bad_rig, "w") as f:
            f.write(text.replace("distortion: [" + ", ".join(repr(float(v)) for v in dist) + "]",
                                 f"distortion: [{zero}]").replace("model: equidistant", "model: pinhole"))
        bad = evaluate(frames, run_tags(bad_rig, [f["file"] for f in frames], "--max-reproj-px", "1000"))
    print("\n" + table(rows))
    for r, b in zip(rows, bad):
        assert r["fix"] and r["err_m"] < 0.01 and r["att_err_deg"] < 0.5, r
        assert r["reproj_px"] < 0.5
        assert not b["fix"] or (b["reproj_px"] > 3 * r["reproj_px"] and b["err_m"] > 2 * r["err_m"]), (r, b)


def _angle_deg(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def test_tags_synthetic_published_tag_poses_are_the_refined_fixs_near_head_on():
    """Near head-on a tag's own corners leave its tilt loose (IPPE alone was 1-6 deg off, the fix 0.1-0.3): the
    pose published for a tag the fix used is the refined fix's camera pose with the map, so it agrees with FIX."""
    scene = wall(2)
    with tempfile.TemporaryDirectory(prefix="tags-head-") as tmp:
        rig, frames = render_cases(scene, [(d, a) for d in (3.0, 5.0, 7.0) for a in (0, 5)], tmp, seed=SEED + 4)
        results = run_tags(rig, [f["file"] for f in frames])
    worst_fix, worst_truth = 0.0, 0.0
    for fr, res in zip(frames, results):
        assert res["fix"], res.get("why")
        R_sc_fix = ts.quat_to_rot(res["fix"]["q_site_from_cam"])
        p_c_fix = np.array(res["fix"]["p_cam_m"])
        assert sorted(d["id"] for d in res["detections"]) == [0, 1, 2, 3]
        for d in res["detections"]:
            t = scene.tags[d["id"]]
            R_ct = ts.quat_to_rot(d["q_cam_from_tag"])
            worst_fix = max(worst_fix, _angle_deg(R_ct, R_sc_fix.T @ t.R_site_from_tag))
            assert np.linalg.norm(np.array(d["p_tag_in_cam_m"]) - R_sc_fix.T @ (t.p_site_m - p_c_fix)) < 1e-6
            worst_truth = max(worst_truth, _angle_deg(R_ct, fr["R_site_from_cam"].T @ t.R_site_from_tag))
    print(f"\ntag poses: worst {worst_fix:.4f} deg from the fix's, {worst_truth:.2f} deg from the truth")
    assert worst_fix < 0.01
    assert worst_truth < 1.0
