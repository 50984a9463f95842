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

import test_tags_regions  # noqa: E402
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


def regions_offline(tmp, nframes):
    """`rigsync-tags --bench`: whole frame at full resolution vs regions, same frames, same run: a camera walking
    past the wall at 10 fps (Manta-sized frames), then each real photo as a standing camera."""
    rig, files = test_tags_regions.walk_frames(tmp, nframes)
    scene = syn.wall(2)
    print(f"\nfull frame vs regions, same frames, one run (rigsync-tags --bench): {nframes} frames "
          f"{scene.camera.width} x {scene.camera.height}, camera walking 5 cm and 0.3 deg a frame, 4 tags at 4 m")
    r = subprocess.run([syn.TAGS, "--rig", rig, "--bench", *files], capture_output=True, text=True, check=True)
    print("\n".join(line for line in r.stdout.splitlines() if not line.startswith("{")))
    for ph in test_tags_regions.PHOTOS:
        r = subprocess.run([syn.TAGS, "--bench", ph, "--repeat", "6"], capture_output=True, text=True, check=True)
        s = json.loads([x for x in r.stdout.splitlines() if x.startswith("{")][0])["bench"]
        img = cv2.imread(ph, cv2.IMREAD_GRAYSCALE)
        print(f"photo {os.path.basename(ph)} {img.shape[1]} x {img.shape[0]}, 6 frames: full "
              f"{s['full_ms_median']:.1f} ms, "
              f"regions {s['regions_only_ms_median']:.1f} ms (median of the region-only frames), corners max "
              f"{s['corner_max_px']:.3g} px, {s['missing']} missing; load {s['load_end']:.2f}")


def _threads_cpu(pid):
    """CPU seconds (user + system) of each thread of a process, by thread name (same names summed); {} when gone."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                head, tail = f.read().rsplit(")", 1)
        except OSError:
            continue
        name = head.split("(", 1)[1]
        fields = tail.split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
        # minor page faults: a 5 MB buffer allocated afresh for every frame faults in 1230 zeroed pages
        out[" minflt"] = out.get(" minflt", 0) + int(fields[7])
    return out


def _rig_phase(seconds, fps, tags_args, url):
    """The simulated rig (PPS, DMU-11, Rovins, camera; lcm-logger recording) with rigsync-tags given tags_args;
    what its log says about the camera, detection, fixes and the fused pose."""
    import threading
    import time

    import lcm

    import rigsync
    from rigsync.sim.rig import Rig
    out = tempfile.mkdtemp(prefix="bench-tags-rig-")
    rig = Rig(out, url, ("pps", "dmu11", "rovins", "camera"), seed=0, quiet=True, realtime=False)
    rig.camera_fps = fps
    rig.tags_args = tags_args
    load0 = os.getloadavg()[0]
    cpu, threads, faults = {}, {}, {}
    try:
        rig.start(seconds)
        t0 = time.monotonic()
        done = threading.Event()

        def sample():                   # CPU seconds each process and each of its threads used, the last reading
            while True:                 # before it ends (the serial simulators end before the camera)
                for pr in rig.procs:
                    t = _threads_cpu(pr.p.pid)
                    if t and pr.p.poll() is None:
                        faults[pr.name] = t.pop(" minflt")
                        cpu[pr.name] = sum(t.values())
                        threads[pr.name] = t
                if done.wait(0.5):
                    return
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            rig.wait(seconds, progress=False)
        finally:
            done.set()
            sampler.join()
        wall = time.monotonic() - t0
    finally:
        rig.stop()
    load1 = os.getloadavg()[0]
    with open(rig.truth["SCENE"]) as f:
        p_true = np.array(json.load(f)["p_body_m"])
    frames, tags, fixes, fix_rx, poses, health, cam_health = [], [], [], [], 0, None, None
    for ev in lcm.EventLog(rig.log_path, "r"):
        if ev.channel == "CAMERA":
            frames.append(ev.timestamp)
        elif ev.channel == "TAGS":
            tags.append(rigsync.tag_detections_t.decode(ev.data))
        elif ev.channel == "FIX":
            fixes.append(rigsync.camera_fix_t.decode(ev.data))
            fix_rx.append(ev.timestamp)
        elif ev.channel == "POSE":
            poses += 1
        elif ev.channel == "HEALTH":
            h = rigsync.health_t.decode(ev.data)
            if h.service == "rigsync-tags":
                health = h
            elif h.service == "rigsync-camera":
                cam_health = h
    res = dict(out=out, load0=load0, load1=load1, frames=len(frames), tags=len(tags), fixes=len(fixes), poses=poses,
               cpu=cpu, threads=threads, faults=faults, wall=wall)
    # rates over the camera's stream (its first to its last frame, log time): what the filter gets
    span = (frames[-1] - frames[0]) / 1e6 if len(frames) > 1 else float("nan")
    res["cam_hz"] = (len(frames) - 1) / span
    # fixes per second while the camera streams (log receive times: a frame's t_ns may be FREE, then GPS)
    n_in = sum(1 for t in fix_rx if frames[0] <= t <= frames[-1] + 1e6)
    res["fix_hz"] = n_in / span if len(frames) > 1 else 0.0
    res["detect_ms_median"] = float(np.median([t.detect_ms for t in tags])) if tags else float("nan")
    res["detect_ms_p90"] = float(np.percentile([t.detect_ms for t in tags], 90)) if tags else float("nan")
    res["skipped"] = tags[-1].skipped_frames if tags else 0
    P = np.array([f.p_body_m for f in fixes])
    res["p_med"] = np.median(P, axis=0) if len(P) else None
    res["err_mm"] = float(1000 * np.linalg.norm(res["p_med"] - p_true)) if len(P) else float("nan")
    res["corners"] = {}
    for t in tags[len(tags) // 2:]:
        for d in t.detections:
            res["corners"].setdefault(d.id, []).append(np.array(d.corners_px))
    res["corners"] = {k: np.median(v, axis=0) for k, v in res["corners"].items()}
    res["health"] = dict(zip(health.extra_names, health.extra_values)) if health else {}
    res["cam_health"] = dict(zip(cam_health.extra_names, cam_health.extra_values)) if cam_health else {}
    with open(rig.truth["CAMERA"]) as f:        # the frames the fake camera filled (its truth file, a line each)
        res["fake_frames"] = sum(1 for _ in f)
    import shutil
    shutil.rmtree(out, ignore_errors=True)      # the recording holds every frame: about 1 GB a run
    return res


#: the simulators of the rig: what they cost is the measurement's, not the product's
SIMULATORS = ("sim-camera", "sim-views", "sim-pps", "sim-dmu11", "sim-rovins", "sim-truth")
#: the processes whose threads the table shows (where a frame's CPU goes on its way)
FRAME_PATH = ("sim-camera", "rigsync-camera", "lcm-logger", "rigsync-tags")


def _cpu_table(label, r):
    """CPU ms per camera frame delivered, each process of the rig (and the threads of the frame's path), with the
    simulators' share apart: a simulator that eats the box makes the product's figures meaningless."""
    c, n = r["cpu"], max(r["frames"], 1)
    total = sum(c.values())
    sims = sum(v for k, v in c.items() if k in SIMULATORS)
    print(f"{label:>10}: CPU per camera frame ({r['frames']} frames, {r['wall']:.0f} s): the rig "
          f"{1000 * total / n:.1f} ms, of it the simulators {1000 * sims / n:.1f} ms "
          f"({100 * sims / max(total, 1e-9):.0f} %), the product {1000 * (total - sims) / n:.1f} ms; at the camera's "
          f"{r['cam_hz']:.1f} Hz the product needs {(total - sims) / n * r['cam_hz']:.2f} of the {os.cpu_count()} "
          f"cores, the simulators {sims / n * r['cam_hz']:.2f} (CPU time, whatever the machine's load)")
    for name, v in sorted(c.items(), key=lambda kv: -kv[1]):
        th = r["threads"].get(name, {})
        detail = ""
        if name in FRAME_PATH and len(th) > 1:
            detail = " (" + ", ".join(f"{t} {1000 * x / n:.1f}" for t, x in sorted(th.items(), key=lambda kv: -kv[1])
                                      if x > 0) + ")"
        print(f"{'':>12}{name:<18} {1000 * v / n:7.1f} ms/frame {v / r['wall']:5.2f} cores "
              f"{r['faults'].get(name, 0) / n:6.0f} page faults/frame{' [simulator]' if name in SIMULATORS else ''}"
              f"{detail}")


def rig_live(seconds, fps, port, nice=0):
    """Done-means figures of issue 20: the estimator on the simulated rig at fps, full-resolution frames, on this
    machine (2 cores), recorder and serial services running: first the full-frame baseline (--regions 0, full
    resolution, the cores' threads), then the regions (the default), one run of this bench."""
    from rigsync import netns
    if not netns.inside():
        why = netns.available()
        if why:
            print(f"\nrig: skipped, the camera needs a private network namespace: {why}")
            return
        # 5 MB frames over LCM need the appliance's socket buffers (the host's keys): raised for this run only
        with netns.socket_buffers(os.path.join(REPO, "systemd", "rigsync-lcm.conf")) as note:
            print(f"\nrig: {note}", flush=True)
            rc = netns.reexec([sys.executable, os.path.abspath(__file__), "--only-rig", "--rig-s", str(seconds),
                               "--rig-fps", str(fps), "--rig-nice", str(nice)])
        if rc:
            print(f"rig bench failed ({rc})")
        return
    if nice:
        # the rig's own box runs the rig alone: every process of the rig (the services, simulators, lcm-logger,
        # the estimator) at this nice value approximates that on a machine others load too (root only)
        os.nice(nice)
    url = f"udpm://239.255.76.67:{port}?ttl=0&recv_buf_size=33554432"
    print(f"\nthe simulated rig (pps, dmu11, rovins, camera at {fps:g} fps, 2452 x 2056 Mono8; lcm-logger, "
          f"rigsync-estimator), {seconds:g} s each, {os.cpu_count()} cores"
          + (f", the whole rig at nice {os.nice(0)} (the machine's other load at its own)" if nice else ""))
    runs = {}
    for label, args in (("full frame", ["--regions", "0"]), ("regions", [])):
        runs[label] = r = _rig_phase(seconds, fps, args, url)
        h = r["health"]
        print(f"{label:>10}: load {r['load0']:.2f} -> {r['load1']:.2f}; {r['frames']} frames ({r['cam_hz']:.2f} Hz), "
              f"{r['tags']} detected, {r['skipped']} skipped; fixes {r['fixes']} = {r['fix_hz']:.2f} Hz; detection "
              f"median {r['detect_ms_median']:.0f} ms, p90 {r['detect_ms_p90']:.0f} ms; median fix "
              f"{r['err_mm']:.1f} mm from the truth; POSE {r['poses']}; HEALTH frames_regions "
              f"{h.get('frames_regions')}, frames_searched {h.get('frames_searched')} (missed "
              f"{h.get('searches_missed')}), searches_background {h.get('searches_background')}, frames_whole "
              f"{h.get('frames_whole')}, frames_pose_predicted {h.get('frames_pose_predicted')}, detection CPU "
              f"mean {(h.get('detect_cpu_us_mean') or 0) / 1000:.1f} ms")
        ch = r["cam_health"]
        print(f"{'':>12}the fake camera filled {r['fake_frames']} frames; rigsync-camera HEALTH completed "
              f"{ch.get('completed')}, underruns {ch.get('underruns')}, missing_packets {ch.get('missing_packets')}, "
              f"missing_frames {ch.get('missing_frames')}, incomplete_dropped {ch.get('incomplete_dropped')}")
    for label, r in runs.items():
        c = r["cpu"]
        tags_ms = 1000 * c.get("rigsync-tags", float("nan")) / max(r["tags"], 1)
        print(f"{label:>10}: CPU of the rig {sum(c.values()) / r['wall']:.2f} cores over its {r['wall']:.0f} s "
              f"(rigsync-tags {c.get('rigsync-tags', 0) / r['wall']:.2f}, camera + fake camera "
              f"{(c.get('rigsync-camera', 0) + c.get('sim-camera', 0)) / r['wall']:.2f}, lcm-logger "
              f"{c.get('lcm-logger', 0) / r['wall']:.2f}, estimator {c.get('rigsync-estimator', 0) / r['wall']:.2f}); "
              f"rigsync-tags {tags_ms:.0f} ms CPU per frame it processed")
        _cpu_table(label, r)
    a, b = runs["full frame"], runs["regions"]
    if a["p_med"] is not None and b["p_med"] is not None:
        dp = 1000 * float(np.linalg.norm(a["p_med"] - b["p_med"]))
        dc = max((float(np.abs(a["corners"][k] - b["corners"][k]).max()) for k in a["corners"] if k in b["corners"]),
                 default=float("nan"))
        print(f"regions vs full frame (same scene): median fix {dp:.3f} mm apart, median corners {dc:.4f} px apart; "
              f"fix rate {b['fix_hz'] / max(a['fix_hz'], 1e-9):.1f}x, detection "
              f"{a['detect_ms_median'] / b['detect_ms_median']:.1f}x faster")
        print(f"done means (>= 9 Hz fixes, median detection <= 100 ms, <= 1 mm): fixes {b['fix_hz']:.2f} Hz "
              f"{'ok' if b['fix_hz'] >= 9 else 'NOT MET'}, detection {b['detect_ms_median']:.0f} ms "
              f"{'ok' if b['detect_ms_median'] <= 100 else 'NOT MET'}, fix {dp:.3f} mm "
              f"{'ok' if dp <= 1 else 'NOT MET'}")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=2, help="frames per (distance, angle) cell")
    ap.add_argument("--repeat", type=int, default=3, help="timing repetitions")
    ap.add_argument("--live-s", type=float, default=4.0, help="seconds of 15 Hz frames in the live figure")
    ap.add_argument("--walk-frames", type=int, default=12, help="frames of the full-frame vs regions walk")
    ap.add_argument("--rig-s", type=float, default=30.0, help="seconds of each simulated-rig run (0: none)")
    ap.add_argument("--rig-fps", type=float, default=10.0, help="the simulated rig's camera rate")
    ap.add_argument("--only-rig", action="store_true", help="only the simulated-rig figures")
    ap.add_argument("--rig-nice", type=int, default=0,
                    help="run the simulated rig at this nice value (root: e.g. -10, the rig's box to itself)")
    ap.add_argument("--only-regions", action="store_true", help="only full frame vs regions (walk, photos, rig)")
    a = ap.parse_args()
    if not os.path.exists(syn.TAGS):
        sys.exit(f"{syn.TAGS} not built: run `make build`")
    if a.only_rig:
        rig_live(a.rig_s, a.rig_fps, 7787, a.rig_nice)
        return
    if a.only_regions:
        with tempfile.TemporaryDirectory(prefix="bench-tags-") as tmp:
            regions_offline(tmp, a.walk_frames)
        if a.rig_s > 0:
            rig_live(a.rig_s, a.rig_fps, 7787, a.rig_nice)
        return
    with tempfile.TemporaryDirectory(prefix="bench-tags-") as tmp:
        detect_timing(tmp, a.repeat)
        accuracy(tmp, a.seeds, (1, 2, 4, 7, 10), (0, 20, 40), 2, "4 tags (2 x 2, 0.5 m apart, 0.16 m)")
        accuracy(tmp, a.seeds, (1, 2, 4, 7, 10), (0, 40), 1, "1 tag (0.16 m)")
        regions_offline(tmp, a.walk_frames)
    live(a.live_s, 15.0)
    if a.rig_s > 0:
        rig_live(a.rig_s, a.rig_fps, 7787, a.rig_nice)


if __name__ == "__main__":
    main()
