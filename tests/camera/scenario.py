"""One camera test scenario, run INSIDE a private network namespace (tests/camera/netns.sh): a fake camera,
rigsync-camera, and an LCM subscriber that checks every frame; writes a JSON summary for the pytest side."""
import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))

import lcm  # noqa: E402
import numpy as np  # noqa: E402

import rigsync  # noqa: E402
from rigsync import paths  # noqa: E402
from rigsync.procs import stop_process as stop  # noqa: E402
from rigsync.sim import camera as simcam  # noqa: E402


def start(cmd, log_path):
    log = open(log_path, "ab")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)


def read_ptp_truth(path):
    """Our PTP fake's truth: {counter: (true exposure start, GPS ns; its master was there at that instant)}."""
    rows = {}
    if os.path.exists(path):
        with open(path) as f:
            for line in f:
                p = line.split()
                if len(p) == 3:  # the last line may be cut short by a kill
                    rows[int(p[0])] = dict(t_start_gps_ns=int(p[1]), slave=p[2] == "1")
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, help="directory for logs, truth files and summary.json")
    ap.add_argument("--fake", choices=["ours", "aravis"], default="ours")
    ap.add_argument("--loss", type=float, default=0.0, help="GVSP packets lost per thousand")
    ap.add_argument("--fps", type=float, default=5.0)
    ap.add_argument("--duration", type=float, default=6.0, help="seconds of streaming")
    ap.add_argument("--sensor", default=f"{simcam.MANTA_WIDTH}x{simcam.MANTA_HEIGHT}")
    ap.add_argument("--kill-at", type=float, default=0.0, help="kill the fake camera after this many seconds")
    ap.add_argument("--down-s", type=float, default=3.0, help="seconds the fake stays dead")
    ap.add_argument("--url", default="udpm://239.255.76.67:7730?ttl=0")
    ap.add_argument("--recv-buf", type=int, default=8388608)
    ap.add_argument("--no-fps", action="store_true", help="do not pass --fps to the service (trigger tests)")
    ap.add_argument("--latch", action="store_true", help="our fake offers GevTimestampControlLatch")
    ap.add_argument("--scene", default=None, help="PGM our fake serves (a rendered tag scene)")
    ap.add_argument("--scene-offset", default="0,0",
                    help="X,Y of the region the service asks (its --roi): the scene's pixels expected from there")
    ap.add_argument("--ptp", action="store_true", help="our fake is a PTP slave (its clock on TAI)")
    ap.add_argument("--ptp-style", default="sfnc", choices=["sfnc", "gev", "avt"], help="its PTP feature names")
    ap.add_argument("--ptp-drop-at", type=float, default=0.0,
                    help="its master goes away this long after the first frame")
    ap.add_argument("--ptp-drop-for", type=float, default=0.0, help="and stays away this long, s")
    ap.add_argument("--triggers", action="store_true",
                    help="play the sync board: publish a TRIGGER (seq 1000 + counter, t_ns = exposure start) per frame")
    ap.add_argument("--stop-at-report", type=int, default=-1,
                    help="the board holds back the report of the frame with this counter, the service is stopped "
                         "(SIGINT) 100 ms after that frame was sent, and the report follows the stop by "
                         "--report-after-stop-ms (negative: never)")
    ap.add_argument("--report-after-stop-ms", type=float, default=30.0)
    ap.add_argument("--stall-ms", type=float, default=0.0,
                    help="a loaded box: stop the fake camera or the service (SIGSTOP) for up to this long, every "
                         "0.2-0.8 s, the board's reports late by as much (seeded)")
    ap.add_argument("--stall-seed", type=int, default=13)
    ap.add_argument("--stall-every", type=float, default=1.0, help="scales the 0.2-0.8 s between stalls")
    ap.add_argument("--stall-fake-share", type=float, default=0.5, help="share of the stalls that stop the fake")
    ap.add_argument("service_args", nargs="*", help="extra rigsync-camera arguments (after --)")
    a = ap.parse_args()
    # the collector stands for the recorder, which the appliance runs ahead of the busy box: as root it reads under
    # SCHED_FIFO (its LCM thread inherits it), else a 5 MB frame overflows its socket buffer (rmem_max caps the 8 MB
    # asked) while a busy loop holds the CPU, and the test counts a frame the service did publish as missing
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    except (PermissionError, OSError):
        pass
    os.makedirs(a.out, exist_ok=True)

    serial = "RS01" if a.fake == "ours" else "GV01"
    runs = []

    def fake_cmd(run):
        if a.fake == "ours":
            w, h = (int(v) for v in a.sensor.split("x"))
            cmd = simcam.fake_camera_cmd(serial=serial, truth=os.path.join(a.out, f"truth.{run}.txt"),
                                         loss_permille=a.loss, sensor=(w, h), scene=a.scene,
                                         latch=a.latch)
            if a.ptp:
                cmd += ["--ptp", "--ptp-style", a.ptp_style, "--ptp-truth", os.path.join(a.out, f"ptp.{run}.txt")]
                if a.ptp_drop_for:
                    cmd += ["--ptp-drop-at", str(a.ptp_drop_at), "--ptp-drop-for", str(a.ptp_drop_for)]
            return cmd
        return simcam.aravis_fake_cmd(serial=serial, loss_permille=a.loss)

    scene = simcam.read_pgm(a.scene) if a.scene else None
    frames = []
    health = []
    sub_url = a.url + ("&" if "?" in a.url else "?") + f"recv_buf_size={a.recv_buf}"
    lc = lcm.LCM(sub_url)

    raw = []  # (t_rx_ns, run, message): checked after the run so that the receive loop never falls behind

    def on_image(channel, data):
        raw.append((time.monotonic_ns(), len(runs) - 1, rigsync.image_t.decode(data)))

    def check(t_rx, run, m):
        rec = dict(frame_id=m.frame_id, seq=m.header.seq, t_ns=m.header.t_ns, t_host_ns=m.header.t_host_ns,
                   t_dev=m.header.t_dev, sync=m.header.sync, width=m.width, height=m.height, stride=m.stride,
                   size=m.size, encoding=m.encoding, pixel_format=m.pixel_format, exposure_us=m.exposure_us,
                   trigger_seq=m.trigger_seq, t_rx_ns=t_rx, run=run, time_source=m.time_source,
                   t_sigma_ns=m.header.t_sigma_ns)
        if a.fake == "ours" and scene is not None:
            px = simcam.frame_pixels(m)
            rec["counter"] = int.from_bytes(px.reshape(-1)[:8].tobytes(), "little")
            x0, y0 = (int(v) for v in a.scene_offset.split(","))
            rec["exact"] = bool(np.array_equal(px, simcam.scene_frame(scene, rec["counter"], m.height, m.stride,
                                                                      x0, y0)))
        elif a.fake == "ours":
            rec["counter"], rec["exact"] = simcam.check_our_frame(m)
        else:
            rec["exact"] = simcam.check_aravis_frame(m)
        return rec

    def on_health(channel, data):
        m = rigsync.health_t.decode(data)
        if m.service == "rigsync-camera":
            health.append(dict(t=time.monotonic(), connected=m.connected, samples=m.samples, dropped=m.dropped,
                               errors=m.errors, reconnects=m.reconnects, status=m.status,
                               clock_skew_ppm=m.clock_skew_ppm, clock_residual_ns=m.clock_residual_ns,
                               extra=dict(zip(m.extra_names, m.extra_values))))

    lc.subscribe("CAMERA", on_image)
    lc.subscribe("HEALTH", on_health)

    stop_board = threading.Event()

    def board():
        """The sync board: reports each exposure start (from our fake's truth file) on TRIGGER, as it happens."""
        blc = lcm.LCM(a.url)
        board_rng = random.Random(7)
        path = os.path.join(a.out, "truth.0.txt")
        pos = 0
        while not stop_board.is_set():
            if os.path.exists(path):
                with open(path) as f:
                    f.seek(pos)
                    chunk = f.read()
                    cut = chunk.rfind("\n") + 1
                    pos += cut
                for line in chunk[:cut].splitlines():
                    if a.stall_ms > 0 and board_rng.random() < 0.2:
                        time.sleep(board_rng.uniform(0.0, a.stall_ms / 1e3))  # the board's thread was not run
                    p = line.split()
                    if int(p[0]) == a.stop_at_report:
                        # the frame was sent as its truth line was written: it has reached the service by now
                        time.sleep(0.1)
                        svc_holder[0].send_signal(signal.SIGINT)
                        if a.report_after_stop_ms < 0:
                            stop_board.set()
                            break
                        time.sleep(a.report_after_stop_ms / 1e3)
                    t = rigsync.trigger_t()
                    t.header = rigsync.header_t()
                    t.header.t_ns = int(p[3])
                    t.header.t_host_ns = time.monotonic_ns()
                    # the board's timer at the edge (a 1 GHz one here): what rigsync-trigger puts in t_dev. Not
                    # a trigger count: these triggers follow the fake's frames, not a timer's grid
                    t.header.t_dev = int(p[3])
                    t.header.seq = int(p[0])
                    t.trigger_seq = 1000 + int(p[0])
                    t.rate_hz = a.fps
                    blc.publish("TRIGGER", t.encode())
            time.sleep(0.002)

    svc_holder = [None]
    if a.triggers:
        board_thread = threading.Thread(target=board, daemon=True)
        board_thread.start()
    fake = start(fake_cmd(0), os.path.join(a.out, "fake.log"))
    runs.append(time.monotonic())
    time.sleep(0.5)
    svc_cmd = [paths.service("rigsync-camera"), "--camera", f"Aravis-Fake-{serial}", "--lcm", a.url] + \
        ([] if a.no_fps else ["--fps", str(a.fps)]) + a.service_args
    svc = start(svc_cmd, os.path.join(a.out, "service.log"))
    svc_holder[0] = svc

    def staller():
        """The scheduler of a loaded box, exaggerated: processes stopped for a while, one at a time."""
        rng = random.Random(a.stall_seed)
        while not stop_board.is_set():
            time.sleep(rng.uniform(0.2, 0.8) * a.stall_every)
            victim = fake if rng.random() < a.stall_fake_share else svc
            if victim.poll() is not None:
                continue
            try:
                victim.send_signal(signal.SIGSTOP)
                time.sleep(rng.uniform(0.3, 1.0) * a.stall_ms / 1e3)
            finally:
                victim.send_signal(signal.SIGCONT)

    if a.stall_ms > 0:
        threading.Thread(target=staller, daemon=True).start()

    t0 = time.monotonic()
    killed_at = None
    restarted = False
    # wait for the first frame (discovery + configuration), then stream for the duration
    first_deadline = t0 + 15.0
    while not raw and time.monotonic() < first_deadline and svc.poll() is None:
        lc.handle_timeout(50)
    t_first = time.monotonic()
    end = t_first + a.duration
    while time.monotonic() < end:
        lc.handle_timeout(50)
        now = time.monotonic()
        if a.kill_at and killed_at is None and now - t_first >= a.kill_at:
            fake.kill()  # the cable is pulled: no goodbye
            fake.wait()
            killed_at = now
        if killed_at is not None and not restarted and now - killed_at >= a.down_s:
            fake = start(fake_cmd(1), os.path.join(a.out, "fake.log"))
            runs.append(time.monotonic())
            restarted = True
    # let the last frames and one more health message arrive
    t_drain = time.monotonic() + 1.5
    while time.monotonic() < t_drain:
        lc.handle_timeout(50)
    service_alive = svc.poll() is None
    # the board reports until the service is gone (a rig's board does not stop with the logger): a frame the
    # service still holds at its stop waits for a report that comes
    stop(svc)
    stop_board.set()
    t_drain = time.monotonic() + 0.5
    while time.monotonic() < t_drain:
        lc.handle_timeout(50)
    stop(fake)
    frames.extend(check(*r) for r in raw)
    truth = [simcam.read_truth(os.path.join(a.out, f"truth.{r}.txt")) for r in range(len(runs))] \
        if a.fake == "ours" else []
    with open(os.path.join(a.out, "service.log"), errors="replace") as f:
        service_log = f.read()
    ptp_truth = [read_ptp_truth(os.path.join(a.out, f"ptp.{r}.txt")) for r in range(len(runs))] if a.ptp else []
    summary = dict(frames=frames, health=health, truth=truth, ptp_truth=ptp_truth, service_alive=service_alive,
                   service_rc=svc.returncode, service_log=service_log[-4000:], killed=killed_at is not None,
                   restarted=restarted)
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(summary, f)
    print(f"scenario: {len(frames)} frames, {len(health)} health messages, service alive {service_alive}")


if __name__ == "__main__":
    main()
