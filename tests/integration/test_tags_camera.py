"""Integration, in a netns: fake GigE camera serving rendered tag scenes -> rigsync-camera -> rigsync-tags -> FIX.

The fake serves one still scene per run, so the trajectory is a walk of stops: the fake is restarted with the
next pose's scene and rigsync-camera reconnects.  Run by pytest; the same file, started as
`netns.sh python test_tags_camera.py --inside OUT RIG SCENE...`, is the scenario inside the namespace.
"""
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))
from rigsync import paths  # noqa: E402
from rigsync.procs import stop_process  # noqa: E402

NETNS = os.path.join(REPO, "tests", "camera", "netns.sh")
PORT = 7740
URL = f"udpm://239.255.76.67:{PORT}?ttl=0&recv_buf_size=8388608"
FPS = 3.0
STOP_S = 3.0          # seconds of frames per stop once frames flow (then held until a fix from the stop)
STOP_DEADLINE_S = 120.0  # a broken program fails after this; a slow one only takes longer


def _start(cmd, log):
    return subprocess.Popen(cmd, stdout=open(log, "ab"), stderr=subprocess.STDOUT)


def _stop(p):
    return stop_process(p, timeout=8)


def inside(out, rig, *scenes):
    """The scenario, inside the namespace: writes out/summary.json (frames labelled with the stop they came from).

    Paced by the detector, not by the clock: each stop is held until rigsync-tags has published a fix from
    one of that stop's frames, and the run ends once its HEALTH says every frame it received is accounted for
    (detected, skipped or rejected), so a loaded machine makes the run longer, never wrong.  The deadlines are
    only there so a broken program fails instead of hanging.
    """
    import lcm
    import rigsync
    from rigsync.sim import camera as simcam

    frames, tags, fixes, health = [], [], [], []
    cam_sent = [0]                       # frames rigsync-camera published (its HEALTH samples; final at exit)
    stop = [0]
    lc = lcm.LCM(URL)

    def on_image(c, d):
        m = rigsync.image_t.decode(d)
        frames.append(dict(t_ns=m.header.t_ns, seq=m.header.seq, w=m.width, h=m.height, stop=stop[0]))

    def on_tags(c, d):
        m = rigsync.tag_detections_t.decode(d)
        tags.append(dict(t_ns=m.header.t_ns, image_seq=m.image_seq, ids=sorted(x.id for x in m.detections),
                         skipped=m.skipped_frames, detect_ms=m.detect_ms))

    def on_fix(c, d):
        m = rigsync.camera_fix_t.decode(d)
        fixes.append(dict(t_ns=m.header.t_ns, p=list(m.p_body_m), cov=list(m.cov_p_m2), ids=list(m.tag_ids),
                          q=list(m.q_site_from_body), reproj=m.reproj_rms_px))

    def on_health(c, d):
        m = rigsync.health_t.decode(d)
        if m.service == "rigsync-camera":
            cam_sent[0] = max(cam_sent[0], m.samples)
        if m.service == "rigsync-tags":
            health.append(dict(received=dict(zip(m.extra_names, m.extra_values)).get("received", -1),
                               samples=m.samples, skipped=m.skipped, dropped=m.dropped, errors=m.errors,
                               status=m.status))

    def pump(seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            lc.handle_timeout(50)
        return bool(until and until())

    def fixed_stop(k):
        ts_k = {f["t_ns"] for f in frames if f["stop"] == k}
        return any(fx["t_ns"] in ts_k for fx in fixes)

    def all_accounted():
        h = health[-1] if health else None
        return bool(h and h["received"] > 0 and h["samples"] + h["skipped"] + h["errors"] == h["received"])

    lc.subscribe("CAMERA", on_image)
    lc.subscribe("TAGS", on_tags)
    lc.subscribe("FIX", on_fix)
    lc.subscribe("HEALTH", on_health)
    waits = []
    fake = _start(simcam.fake_camera_cmd(serial="TG01", scene=scenes[0]), os.path.join(out, "fake.log"))
    time.sleep(0.5)
    tagsp = _start([paths.service("rigsync-tags"), "--rig", rig, "--lcm", URL, "--threads", "2"],
                   os.path.join(out, "tags.log"))
    cam = _start([paths.service("rigsync-camera"), "--camera", "Aravis-Fake-TG01", "--fps", str(FPS),
                  "--lcm", URL], os.path.join(out, "camera.log"))
    for i, scene in enumerate(scenes):
        if i > 0:
            fake.kill()                  # the camera is moved on: a new still scene, a new run of the fake
            fake.wait()
            pump(0.5)
            stop[0] = i
            fake = _start(simcam.fake_camera_cmd(serial="TG01", scene=scene), os.path.join(out, "fake.log"))
        n0 = len(frames)
        t0 = time.monotonic()
        pump(STOP_DEADLINE_S, until=lambda: len(frames) > n0)
        pump(STOP_S)
        pump(STOP_DEADLINE_S, until=lambda: fixed_stop(i))   # held until the detector got to this view
        waits.append(time.monotonic() - t0)
    _stop(cam)                           # camera stops; detection finishes what it holds
    n_h = len(health)
    pump(STOP_DEADLINE_S, until=lambda: len(health) > n_h and all_accounted())
    pump(1.5)                            # one more HEALTH after the last frame, to see the counts settled
    rcs = [_stop(tagsp), cam.returncode, _stop(fake)]
    logs = {}
    for n in ("fake", "tags", "camera"):
        with open(os.path.join(out, n + ".log"), errors="replace") as f:
            logs[n] = f.read()[-3000:]
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(dict(frames=frames, tags=tags, fixes=fixes, health=health, rcs=rcs, logs=logs, waits=waits,
                       cam_sent=cam_sent[0]), f)


def _ready():
    try:
        paths.service("rigsync-camera")
        paths.service("rigsync-tags")
        from rigsync.sim import camera as simcam
        simcam.fake_camera_binary()
    except (FileNotFoundError, ImportError):
        return "rigsync-camera, rigsync-tags or rs_fake_camera not built (aravis-0.8 missing?)"
    try:
        r = subprocess.run([NETNS, "true"], capture_output=True, timeout=10)
        if r.returncode != 0:
            return "cannot create a private network namespace (needs root)"
    except (OSError, subprocess.TimeoutExpired):
        return "cannot create a private network namespace (needs root)"
    return None


def test_tags_fixes_from_the_fake_camera_follow_a_walk_through_rigsync_camera(tmp_path):
    why = _ready()
    if why:
        pytest.skip(why)
    from rigsync.sim import tagscene as ts
    from rigsync.sim import camera as simcam

    scene = ts.wall_scene(2, 2)
    scene.camera.pixel_noise_px = 0.13
    rng = np.random.default_rng(41)
    stops = [ts.view_of_wall(scene, d, a, rng) for d, a in ((4.0, 30), (3.0, 15), (2.0, 0))]
    pgms = []
    for i, (R, p) in enumerate(stops):
        img = ts.render(scene.camera, R, p, scene.tags, rng, noise_sigma=6.0, blur_sigma=1.0)
        pgms.append(str(tmp_path / f"stop{i}.pgm"))
        simcam.write_pgm(pgms[-1], img)
    rig = str(tmp_path / "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    r = subprocess.run([NETNS, sys.executable, os.path.abspath(__file__), "--inside", str(tmp_path), rig, *pgms],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(tmp_path / "summary.json") as f:
        s = json.load(f)
    frames, tags, fixes = s["frames"], s["tags"], s["fixes"]
    assert frames and frames[0]["w"] == 2452 and frames[0]["h"] == 2056, s["logs"]
    assert tags and fixes, s["logs"]["tags"]
    stop_of = {f["t_ns"]: f["stop"] for f in frames}
    seq_of = {f["t_ns"]: f["seq"] for f in frames}
    for t in tags:
        assert t["t_ns"] in seq_of and seq_of[t["t_ns"]] == t["image_seq"]   # the frame's own time
        assert t["ids"] == [0, 1, 2, 3]
    # every frame rigsync-tags received is detected, skipped (busy) or rejected, none queued or forgotten;
    # every frame the camera sent and it did not receive is counted as lost (camera seq gaps)
    assert s["health"], s["logs"]["tags"]
    h = s["health"][-1]
    assert h["samples"] + h["skipped"] + h["errors"] == h["received"] and h["errors"] == 0, h
    assert len(tags) <= h["samples"] and h["samples"] - len(tags) <= 1 + h["samples"] // 10, (len(tags), h)
    sent = s["cam_sent"]              # the camera's seq runs on across the fake's restarts
    # the first and the last frame can be lost without a later one to show the gap; nothing else uncounted
    assert sent - 2 <= h["received"] + h["dropped"] <= sent, (sent, len(frames), h)
    truth = [ts.body_truth(scene, R, p)[0] for R, p in stops]
    seen = set()
    for fx in fixes:
        assert fx["t_ns"] in stop_of
        k = stop_of[fx["t_ns"]]
        e = np.array(fx["p"]) - truth[k]
        P = np.array(fx["cov"]).reshape(3, 3)
        assert np.linalg.norm(e) < 0.03 and e @ np.linalg.solve(P, e) < 16.27, (k, e, np.sqrt(np.diag(P)))
        assert sorted(fx["ids"]) == [0, 1, 2, 3]
        seen.add(k)
    assert seen == {0, 1, 2}, f"fixes from stops {sorted(seen)} only"
    assert s["rcs"][0] == 0, s["logs"]["tags"]
    print(f"\n{len(frames)} frames at {FPS} Hz over {len(stops)} stops, {len(tags)} detected, "
          f"{h['skipped']} skipped, {h['dropped']} lost, {len(fixes)} fixes; "
          f"stops took {', '.join(f'{w:.1f}' for w in s['waits'])} s; "
          f"detect {np.mean([t['detect_ms'] for t in tags]):.0f} ms per full frame")


if __name__ == "__main__" and len(sys.argv) >= 5 and sys.argv[1] == "--inside":
    inside(*sys.argv[2:])
