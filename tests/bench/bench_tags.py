"""`make bench` figures for rigsync-tags: detection time per full-size frame, fix error vs distance and angle, NEES."""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tests", "integration"))
sys.path.insert(0, os.path.join(REPO, "tools"))
import cv2  # noqa: E402

import test_tags_synthetic as syn  # noqa: E402
from rigsync.procs import stop_process  # noqa: E402
from rigsync.sim import tagscene as ts  # noqa: E402


def detect_timing(tmp, repeat):
    """ms per full-resolution (2452 x 2056) frame, by threads and decimation, min and median of `repeat`."""
    scene = syn.wall(2)
    rng = np.random.default_rng(3)
    R, p = ts.view_of_wall(scene, 4.0, 20, rng)
    img = ts.render(scene.camera, R, p, scene.tags, rng, **syn.RENDER)
    path = os.path.join(tmp, "timing.png")
    cv2.imwrite(path, img)
    print(f"detection time per frame, {img.shape[1]} x {img.shape[0]} Mono8, 4 tags at 4 m "
          f"(this machine: {os.cpu_count()} cores, shared)")
    print(f"{'threads':>7} {'decimate':>8} {'min ms':>8} {'median ms':>9} {'max Hz':>7}")
    for threads in (1, 2):
        for dec in (1, 2):
            times = []
            for _ in range(repeat):
                r = subprocess.run([syn.TAGS, "--threads", str(threads), "--quad-decimate", str(dec),
                                    "--images", path], capture_output=True, text=True, check=True)
                times.append(json.loads(r.stdout)["detect_ms"])
            print(f"{threads:7d} {dec:8d} {min(times):8.0f} {np.median(times):9.0f} {1000 / min(times):7.1f}")


def accuracy(tmp, seeds, distances, angles, ntags_side, label):
    scene = syn.wall(ntags_side)
    cases = [(d, a) for d in distances for a in angles for _ in range(seeds)]
    rig, frames = syn.render_cases(scene, cases, os.path.join(tmp, label), seed=31 + ntags_side)
    rows = syn.evaluate(frames, syn.run_tags(rig, [f["file"] for f in frames]))
    print(f"\nfix error of the IMU position, {label}: corner noise {syn.PIXEL_NOISE_PX} px in the rig, "
          f"{seeds} frames per cell, 2452 x 2056, f 2400 px")
    print(f"{'dist m':>6} {'angle':>5} {'fixes':>5} {'err mm':>8} {'max mm':>8} {'horiz mm':>8} {'sigma mm':>8} "
          f"{'NEES':>6} {'att deg':>7}")
    for d in distances:
        for a in angles:
            cell = [r for r in rows if r["distance_m"] == d and r["angle_deg"] == a]
            ok = [r for r in cell if r["fix"]]
            if not ok:
                print(f"{d:6g} {a:5g} {0:5d}   no fix: {cell[0]['why'] if cell else ''}")
                continue
            print(f"{d:6g} {a:5g} {len(ok):5d} {1000 * np.mean([r['err_m'] for r in ok]):8.1f} "
                  f"{1000 * max(r['err_m'] for r in ok):8.1f} {1000 * np.mean([r['err_h_m'] for r in ok]):8.1f} "
                  f"{1000 * np.mean([r['sigma_m'] for r in ok]):8.1f} {np.mean([r['nees'] for r in ok]):6.2f} "
                  f"{np.mean([r['att_err_deg'] for r in ok]):7.3f}")
    nees = [r["nees"] for r in rows if r["fix"]]
    lo, hi = syn.mean_nees_band(len(nees))
    print(f"fixes {len(nees)}/{len(rows)}; mean NEES {np.mean(nees):.2f} (95 % band for a consistent covariance "
          f"[{lo:.2f}, {hi:.2f}]); NEES > 16.27 (chi2 3 dof 99.9 %): {sum(n > 16.27 for n in nees)}")
    print(f"mean detection time per frame {np.mean([r['detect_ms'] for r in rows]):.0f} ms")


def live(seconds, fps):
    """rigsync-tags over udpm fed full-resolution frames at fps: frames processed, skipped, fix latency."""
    import time
    sys.path.insert(0, os.path.join(REPO, "tests", "integration"))
    import test_tags_service as svc

    scene = syn.wall(2)
    with tempfile.TemporaryDirectory(prefix="bench-tags-live-") as tmp:
        rig = os.path.join(tmp, "rig.yaml")
        with open(rig, "w") as f:
            f.write(ts.rig_yaml(scene))
        bus = svc.Bus()
        p = subprocess.Popen([syn.TAGS, "--rig", rig, "--lcm", svc.SUB_URL], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        try:
            if not bus.wait(lambda: bus.health, 10):
                print("live: no HEALTH from rigsync-tags")
                return
            rng = np.random.default_rng(5)
            R, pc = ts.view_of_wall(scene, 4.0, 20, rng)
            img = ts.render(scene.camera, R, pc, scene.tags, rng, **syn.RENDER)
            sent = {}
            n = int(seconds * fps)
            t_next = time.monotonic()
            for i in range(n):
                t_ns = svc.T0_NS + i * int(1e9 / fps)
                sent[t_ns] = time.monotonic()
                bus.publish_frame(img, seq=i, t_ns=t_ns)
                t_next += 1.0 / fps
                time.sleep(max(0.0, t_next - time.monotonic()))
            bus.wait(lambda: bus.tags and bus.tags[-1].header.t_ns == max(sent), 15)
            time.sleep(0.5)
            lat = []
            skipped = bus.tags[-1].skipped_frames if bus.tags else 0
            h0 = len(bus.health)
            bus.wait(lambda: len(bus.health) > h0, 3)
            lost = bus.health[-1].dropped
            print(f"\nlive over udpm, {img.shape[1]} x {img.shape[0]} Mono8 at {fps:g} Hz for {seconds:g} s: "
                  f"{n} frames sent, {len(bus.tags)} detected ({len(bus.tags) / seconds:.1f} per s), "
                  f"{skipped} skipped by rigsync-tags, {lost} lost on the bus (udpm buffer), {len(bus.fixes)} fixes, "
                  f"every fix stamped with its frame's t_ns: "
                  f"{all(f.header.t_ns in sent for f in bus.fixes)}")
            for i in range(5):                       # one frame at a time: latency from publish to FIX
                t_ns = svc.T0_NS + 10**12 + i
                nf = len(bus.fixes)
                t0 = time.monotonic()
                bus.publish_frame(img, seq=10000 + i, t_ns=t_ns)
                if bus.wait(lambda: len(bus.fixes) > nf, 20):
                    lat.append(1000 * (time.monotonic() - t0))
            if lat:
                print(f"latency frame published -> FIX received (idle service): median {np.median(lat):.0f} ms, "
                      f"max {max(lat):.0f} ms over {len(lat)} frames")
        finally:
            stop_process(p, timeout=10)
            bus.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=2, help="frames per (distance, angle) cell")
    ap.add_argument("--repeat", type=int, default=3, help="timing repetitions")
    ap.add_argument("--live-s", type=float, default=4.0, help="seconds of 15 Hz frames in the live figure")
    a = ap.parse_args()
    if not os.path.exists(syn.TAGS):
        sys.exit(f"{syn.TAGS} not built: run `make build`")
    with tempfile.TemporaryDirectory(prefix="bench-tags-") as tmp:
        detect_timing(tmp, a.repeat)
        accuracy(tmp, a.seeds, (1, 2, 4, 7, 10), (0, 20, 40), 2, "4 tags (2 x 2, 0.5 m apart, 0.16 m)")
        accuracy(tmp, a.seeds, (1, 2, 4, 7, 10), (0, 40), 1, "1 tag (0.16 m)")
    live(a.live_s, 15.0)


if __name__ == "__main__":
    main()
