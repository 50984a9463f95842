"""Camera throughput bench: full-resolution Mono8 frames from our fake GigE camera through rigsync-camera into LCM
udpm and the real lcm-logger (with the DMU-11 service running beside it): frames recorded / sent, MB/s, CPU of every
process, then a short sweep for the highest rate at which nothing is lost. Runs itself in a private netns.

usage: tests/bench/bench_camera.py [--duration 120] [--fps 10] [--sweep 10,15,20,25] [--sweep-s 15] [--json FILE]
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NETNS = os.path.join(REPO, "tests", "camera", "netns.sh")
sys.path.insert(0, os.path.join(REPO, "tools"))
from rigsync.procs import stop_process  # noqa: E402

PORT = 7730
URL = f"udpm://239.255.76.67:{PORT}?ttl=0"
TICK_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid):
    """utime + stime of a process and its threads, s."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            parts = f.read().rsplit(")", 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / TICK_S
    except (OSError, IndexError, ValueError):
        return float("nan")


def start(cmd, log, env=None):
    e = dict(os.environ)
    if env:
        e.update(env)
    return subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=e)


def stop(p, sig=signal.SIGINT, timeout=10):
    return stop_process(p, sig, timeout)


def count_log(path, channel="CAMERA"):
    """(frames recorded, counters in their pixels, bytes, IMU messages) from an LCM log."""
    import lcm
    import rigsync
    n, counters, nbytes, n_imu = 0, [], 0, 0
    health = {}
    for ev in lcm.EventLog(path, "r"):
        if ev.channel == "IMU":
            n_imu += 1
        if ev.channel == "HEALTH":
            h = rigsync.health_t.decode(ev.data)
            if h.service == "rigsync-camera":
                health = dict(zip(h.extra_names, h.extra_values), published=h.samples)
        if ev.channel != channel:
            continue
        m = rigsync.image_t.decode(ev.data)
        n += 1
        nbytes += m.size
        counters.append(int.from_bytes(bytes(m.data[:8]), "little"))
    return n, counters, nbytes, n_imu, health


def run_once(out, fps, duration_s, with_dmu11=True, recv_buf=8388608, service_args=(), keep_log=False, fake_args=()):
    from rigsync import paths
    from rigsync.sim import camera as simcam
    os.makedirs(out, exist_ok=True)
    truth = os.path.join(out, "truth.txt")
    log = os.path.join(out, "camera.lcm")
    procs = {}
    url_rx = f"{URL}&recv_buf_size={recv_buf}"
    procs["lcm-logger"] = start([paths.lcm_logger(), "--quiet", f"--lcm-url={url_rx}", log],
                                os.path.join(out, "logger.log"))
    procs["rs_fake_camera"] = start(simcam.fake_camera_cmd(truth=truth) + list(fake_args),
                                    os.path.join(out, "fake.log"))
    if with_dmu11:
        link = os.path.join(out, "dmu11")
        procs["dmu11-sim"] = start([sys.executable, "-m", "rigsync.sim.dmu11", "--link", link, "--truth",
                                    os.path.join(out, "dmu11_truth.csv"), "--duration", str(duration_s + 30)],
                                   os.path.join(out, "dmu11_sim.log"), env={"PYTHONPATH": os.path.join(REPO, "tools")})
        for _ in range(100):
            if os.path.exists(link):
                break
            time.sleep(0.05)
        procs["rigsync-dmu11"] = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", URL],
                                       os.path.join(out, "dmu11.log"), env={"LD_PRELOAD": paths.pty_shim()})
    time.sleep(0.5)
    procs["rigsync-camera"] = start([paths.service("rigsync-camera"), "--camera", "Aravis-Fake-RS01", "--fps",
                                     str(fps), "--lcm", URL, *service_args], os.path.join(out, "camera.log"))
    # wait for streaming, then measure over exactly duration_s
    t_wait = time.monotonic() + 20
    while time.monotonic() < t_wait and (not os.path.exists(truth) or os.path.getsize(truth) == 0):
        time.sleep(0.1)
    time.sleep(1.0)
    lines0 = sum(1 for _ in open(truth))
    cpu0 = {k: cpu_s(p.pid) for k, p in procs.items()}
    t0 = time.monotonic()
    time.sleep(duration_s)
    t1 = time.monotonic()
    cpu1 = {k: cpu_s(p.pid) for k, p in procs.items()}
    lines1 = sum(1 for _ in open(truth))
    stop(procs["rigsync-camera"])
    time.sleep(1.0)
    stop(procs["rs_fake_camera"])
    for k in ("rigsync-dmu11", "dmu11-sim"):
        if k in procs:
            stop(procs[k], signal.SIGTERM)
    time.sleep(1.0)
    stop(procs["lcm-logger"])
    rows = simcam.read_truth(truth)
    n_log, counters, nbytes, n_imu, health = count_log(log)
    if not keep_log:
        os.unlink(log)  # 50 MB/s of frames: do not leave gigabytes behind
    sent = [r["counter"] for r in rows]
    rec = set(counters)
    # frames the camera sent while the service was up: from the first recorded to the last recorded
    # (nothing recorded: every frame the camera sent while the service ran counts as lost)
    lo, hi = (min(rec), max(rec)) if rec else (0, len(sent) - 1)
    sent_window = [c for c in sent if lo <= c <= hi]
    lost = [c for c in sent_window if c not in rec]
    with open(os.path.join(out, "camera.log"), errors="replace") as f:
        svc_log = f.read()
    dt = t1 - t0
    return dict(fps=fps, duration_s=round(dt, 1), frames_sent=len(sent_window), frames_recorded=len(rec),
                frames_lost=len(lost), duplicates=n_log - len(rec),
                sent_in_window=lines1 - lines0, achieved_fps=round((lines1 - lines0) / dt, 2),
                mb_s=round((lines1 - lines0) * 2452 * 2056 / dt / 1e6, 1),
                log_mb=round(nbytes / 1e6, 1), imu_recorded=n_imu,
                camera_health={k: health.get(k) for k in ("published", "completed", "failures", "underruns",
                                                          "missing_frames", "resent_packets", "png_cpu_ms",
                                                          "ptp_frames", "ptp_fallback_frames")},
                cpu_percent={k: round(100 * (cpu1[k] - cpu0[k]) / dt, 1) for k in procs},
                service_log_tail=svc_log[-600:])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--sweep", default="10,15,20,25", help="rates for the no-loss sweep ('' to skip)")
    ap.add_argument("--sweep-s", type=float, default=15.0)
    ap.add_argument("--no-dmu11", action="store_true")
    ap.add_argument("--png", action="store_true", help="also measure --encoding png for the sweep-s duration")
    ap.add_argument("--recv-buf", type=int, default=8388608, help="recv_buf_size of the logger's LCM URL, bytes")
    ap.add_argument("--ptp", action="store_true", help="the main run's fake camera is a PTP slave (frames on PTP time)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    if os.environ.get("RS_NETNS_INSIDE") != "1":
        os.execv(NETNS, [NETNS, sys.executable, *sys.argv])
    out = a.out or tempfile.mkdtemp(prefix="bench_camera_")
    with open("/proc/sys/net/core/rmem_max") as f:
        rmem_max = int(f.read())
    with open("/proc/sys/net/core/rmem_default") as f:
        rmem_default = int(f.read())
    print(f"bench_camera: net.core.rmem_max {rmem_max}, rmem_default {rmem_default} (host values; not per-netns); "
          f"logger recv_buf_size {a.recv_buf}")
    results = {"rmem_max": rmem_max, "rmem_default": rmem_default}
    main_run = run_once(os.path.join(out, "main"), a.fps, a.duration, with_dmu11=not a.no_dmu11, recv_buf=a.recv_buf,
                        fake_args=["--ptp"] if a.ptp else [])
    results["main"] = main_run
    r = main_run
    print(f"camera {a.fps:g} fps {a.duration:.0f} s, 2452x2056 Mono8{'' if a.no_dmu11 else ' (+ DMU-11 service)'}: "
          f"recorded "
          f"{r['frames_recorded']}/{r['frames_sent']} frames ({r['frames_lost']} lost), {r['mb_s']} MB/s, "
          f"achieved {r['achieved_fps']} fps; IMU messages recorded {r['imu_recorded']}")
    print("  CPU %: " + ", ".join(f"{k} {v}" for k, v in r["cpu_percent"].items()))
    if a.ptp:
        ch = r["camera_health"]
        print(f"  PTP: {ch.get('ptp_frames')} of {ch.get('published')} published frames on the camera's PTP time, "
              f"{ch.get('ptp_fallback_frames')} on passive sync")
    if a.png:
        p = run_once(os.path.join(out, "png"), 2.0, a.sweep_s, with_dmu11=False, service_args=["--encoding", "png"])
        results["png"] = p
        png_ms = (p["camera_health"].get("png_cpu_ms") or 0) / max(p["camera_health"].get("published") or 1, 1)
        print(f"  png (2 fps): rigsync-camera CPU {p['cpu_percent']['rigsync-camera']} %, {png_ms:.0f} ms CPU per "
              f"frame to encode, {p['log_mb'] / max(p['frames_recorded'], 1):.2f} MB per frame (raw 5.04)")
    sweep = []
    best = None
    for fps in [float(x) for x in a.sweep.split(",") if x.strip()]:
        s = run_once(os.path.join(out, f"sweep_{fps:g}"), fps, a.sweep_s, with_dmu11=False, recv_buf=a.recv_buf)
        sweep.append(s)
        lossless = s["frames_lost"] == 0 and s["frames_recorded"] > 0
        ok = lossless and s["achieved_fps"] >= 0.9 * fps
        verdict = "no loss" if ok else ("LOSS" if not lossless else
                                        f"no loss, but the camera side delivered only {s['achieved_fps']} fps")
        print(f"  sweep {fps:g} fps: recorded {s['frames_recorded']}/{s['frames_sent']} (service published "
              f"{s['camera_health']['published']}, failures {s['camera_health']['failures']}), {s['mb_s']} MB/s, "
              f"achieved {s['achieved_fps']} fps, CPU camera {s['cpu_percent']['rigsync-camera']} % "
              f"logger {s['cpu_percent']['lcm-logger']} % -> {verdict}")
        if ok:
            best = s["mb_s"], fps
        else:
            break
    results["sweep"] = sweep
    if best:
        print(f"  highest rate without loss: {best[1]:g} fps = {best[0]} MB/s (GigE tops out near 115 MB/s)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    print(f"bench_camera: logs in {out}")
    return 0 if main_run["frames_lost"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
