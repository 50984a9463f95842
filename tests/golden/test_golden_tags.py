"""Golden test of the AprilTag wrapper on real photos (tests/data/apriltag-photos): all listed tags, corners to 1 px."""
import json
import os
import re
import subprocess

import pytest
from rigtest import data_file

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TAGS = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin", "rigsync-tags")
STEMS = ["33369213973_9d9bb4cc96_c", "34085369442_304b6bafd9_c", "34139872896_defdb2f8d9_c"]
# The listed corners come from tag36h11 with quad_decimate 1 and no edge refinement (refine_edges moves
# corners of small, blurred tags by up to 2 px on these photos and loses one tag), in libapriltag's own pixel
# convention (pixel centres at +0.5); rigsync-tags reports OpenCV's (centres at integers), so add it back.
# Our own final corner refinement (--corner-refine, estimator/tags/tags_refine.cpp) is an edge refinement too: off
# for the listed corners to 1 px; on (the default) every listed tag is still found, its corners within 1.5 px
# (measured: median 0.46, worst 1.19 px; libapriltag's refine_edges: median 0.49, and it loses one tag).
DETECT_ARGS = ["--family", "tag36h11", "--quad-decimate", "1", "--quad-sigma", "0", "--refine-edges", "0"]
APRILTAG_PIXEL_CENTRE = 0.5
LINE = re.compile(r"^\s*(\d+)\s*,\s*" + r"\s*,\s*".join([r"\(\s*([-\d.]+)\s+([-\d.]+)\s*\)"] * 4) + r"\s*$")


def expected(stem):
    out = []
    with open(data_file(f"apriltag-photos/{stem}.txt")) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            m = LINE.match(line)
            assert m, f"{stem}.txt:{n}: unparsable expectation {line!r}"
            v = [float(x) for x in m.groups()[1:]]
            out.append((int(m.group(1)), [(v[2 * k], v[2 * k + 1]) for k in range(4)]))
    return out


def detect(stem, *extra):
    if not os.path.exists(TAGS):
        pytest.fail(f"{TAGS} not built: run `make build`")
    r = subprocess.run([TAGS, *DETECT_ARGS, *extra, "--images", data_file(f"apriltag-photos/{stem}.jpg")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    dets = json.loads(r.stdout.splitlines()[0])["detections"]
    for d in dets:
        d["corners_px"] = [[x + APRILTAG_PIXEL_CENTRE, y + APRILTAG_PIXEL_CENTRE] for x, y in d["corners_px"]]
    return dets


def corner_error_px(want, got):
    return max(max(abs(a[0] - b[0]), abs(a[1] - b[1])) for a, b in zip(want, got))


@pytest.mark.parametrize("refine,tol_px", [("0", 1.0), ("1", 1.5)])
@pytest.mark.parametrize("stem", STEMS)
def test_golden_tags_every_listed_tag_found_where_listed(stem, refine, tol_px):
    want = expected(stem)
    got = detect(stem, "--threads", "1", "--corner-refine", refine)
    assert want, f"{stem}: no expectations"
    unused = list(got)
    worst = 0.0
    for tag_id, corners in want:
        cands = [d for d in unused if d["id"] == tag_id]
        assert cands, f"{stem}: tag {tag_id} at {corners[0]} not found"
        best = min(cands, key=lambda d: corner_error_px(corners, d["corners_px"]))
        err = corner_error_px(corners, best["corners_px"])
        assert err <= tol_px, f"{stem}: tag {tag_id} at {corners[0]}: corner off by {err:.3f} px"
        worst = max(worst, err)
        unused.remove(best)
    assert not unused, f"{stem}: {len(unused)} detections not listed: {[d['corners_px'][0] for d in unused]}"
    print(f"{stem}: {len(want)} tags, worst corner {worst:.3f} px")


def test_golden_tags_two_threads_give_the_same_detections():
    one = detect(STEMS[1], "--threads", "1")
    two = detect(STEMS[1], "--threads", "2")
    key = lambda d: (d["id"], d["corners_px"][0][0])
    assert sorted(one, key=key) == sorted(two, key=key)
