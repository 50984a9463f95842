"""The whole rig, simulated: sensor simulators drive the real services, lcm-logger records, truth is compared."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time

from .. import paths
from ..procs import stop_process, wait_path
from . import sensors as registry

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


class Proc:
    def __init__(self, name: str, cmd: list[str], log: str, env: dict[str, str] | None = None) -> None:
        self.name = name
        self.log = log
        e = dict(os.environ)
        e.update(env or {})
        self.p = subprocess.Popen(cmd, env=e, stdout=open(log, "w"), stderr=subprocess.STDOUT)

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, timeout: float = 5) -> int | None:
        return stop_process(self.p, signal.SIGINT, timeout)


#: how long a simulator may take to create its pty link (its Python start-up on a busy box, under strace)
LINK_WAIT_S = 30.0


class Rig:
    """Starts simulators and services for the sensors asked for; records everything with lcm-logger."""

    def __init__(self, out_dir: str, url: str = DEFAULT_URL, sensors: tuple[str, ...] = ("dmu11",), seed: int = 0,
                 drift_ppm: float = 35.0, quiet: bool = False, realtime: bool = False, calibrate_latency: bool = True,
                 low_latency: bool = True, motion: str | None = None) -> None:
        self.out = out_dir
        # the rig's one motion (rigsync.sim.motion preset) driving every simulator, None: the rig stands still
        self.motion = motion
        self.motion_obj = None
        self.duration_s = 0.0
        self.url = url
        self.sensors = sensors
        self.seed = seed
        self.drift_ppm = drift_ppm
        self.quiet = quiet
        # SCHED_FIFO for simulators and services (as the appliance's units ask), when we may
        self.realtime = realtime and os.geteuid() == 0 and shutil.which("chrt") is not None
        self.procs = []
        self.sims = []
        self.log_path = os.path.join(out_dir, "rig.lcm")
        self.truth = {}
        self.origin = (45.0, 5.0, 200.0)
        self.scene_truth = None
        self.camera_fps = 1.0
        self.tags_args: list[str] = []    # extra rigsync-tags options (tests/bench/bench_tags.py: the baseline)
        self.calibrate_latency = calibrate_latency
        self.latency_us = 0.0
        # the serial services hold CPU wake-ups at 0 us (PM QoS) as the appliance's units ask; the rig holds the
        # same request for itself, so the latency probe measures the transport the services will see
        self.low_latency = low_latency
        self.qos_fd = None
        self.serial_opts: list[str] = []
        self.pps_lead_s = 0.0
        self.scene_pgm = self.rig_yaml = None

    def say(self, msg: str) -> None:
        if not self.quiet:
            print(msg, flush=True)

    def start_process(self, name: str, cmd: list[str], env: dict[str, str] | None = None) -> Proc:
        """Starts one process of the rig (its output in OUT/<name>.log); sensor services under SCHED_FIFO."""
        if self.realtime and name in registry.realtime_services():
            cmd = ["chrt", "-f", "20", *cmd]
        elif self.realtime and name == "lcm-logger":
            # the recorder below the sensor services but above the busy box: LCM's receive thread drops what the
            # logger's queue (30 messages) cannot hold while the logger waits for a CPU (one IMU sample a stall
            # on a loaded box); systemd/rigsync-recorder.service gives it Nice=-10 for the same reason
            cmd = ["chrt", "-f", "10", *cmd]
        p = Proc(name, cmd, os.path.join(self.out, name + ".log"), env)
        self.procs.append(p)
        return p

    def sim_and_service(self, sim: tuple, svc: tuple, link: str | None) -> None:
        """Starts a simulator, waits for its pty link (when it has one), then the service."""
        name, argv, _ = sim
        self.sims.append(self.start_process(name, argv))
        if link and not wait_path(link, timeout=LINK_WAIT_S):
            raise RuntimeError(f"{name} did not create {link}; see {os.path.join(self.out, name + '.log')}")
        sname, sargv, wants_shim = svc
        # simulators serve ptys; libserialport needs the test shim to open them
        self.start_process(sname, sargv, {"LD_PRELOAD": paths.pty_shim()} if wants_shim else None)

    def start(self, duration_s: float) -> None:
        """Starts lcm-logger, then every asked sensor's simulator and service in the registry's order."""
        os.makedirs(self.out, exist_ok=True)
        if os.path.exists(self.log_path):
            os.unlink(self.log_path)
        self.start_process("lcm-logger", [paths.lcm_logger(), "--quiet", f"--lcm-url={self.url}", self.log_path])
        chosen = [registry.get(n) for n in registry.ordered(self.sensors)]
        if self.motion and "trigger" in self.sensors:
            self.say("rig: the sync board's triggers are not predicted by the view renderer yet: the rig stands still")
            self.motion = None
        # with PPS the sensors start once the time base has had a few edges to lock on
        self.pps_lead_s = 12.0 if "pps" in self.sensors else 0.0
        # a moving rig's simulators build the motion first (NumPy): a little more time before the first sample
        lead_ns = 2_500_000_000 if self.motion else 1_500_000_000
        t_start = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + lead_ns + int(self.pps_lead_s * 1e9)
        self.duration_s = duration_s
        for s in chosen:
            if s.time_base:
                s.start(self, t_start, duration_s)
        if self.motion:
            self._start_motion(t_start, duration_s)
        for s in chosen:
            if s.prepare:
                s.prepare(self)
        if any(s.serial for s in chosen):
            self._prepare_serial()
        for s in chosen:
            if not s.time_base:
                s.start(self, t_start, duration_s)
        self.say(f"rig: {', '.join(s.name for s in chosen)} simulated for {duration_s:.0f} s; recording "
                 f"{self.log_path}")

    def motion_args(self) -> list[str]:
        """What every simulator of the moving rig is given to rebuild the one motion."""
        return ["--motion", self.motion, "--motion-duration", repr(float(self.duration_s)), "--seed", str(self.seed),
                "--rig", self.rig_yaml]

    def _start_motion(self, t_start_ns: int, duration_s: float) -> None:
        """The rig file of the moving rig (its mounting) and the TRUTH publisher, on the rig time base."""
        import sys

        from . import motion
        self.motion_obj = motion.RigMotion(self.motion, duration_s, self.seed)
        self.rig_yaml = os.path.join(self.out, "rig.yaml")
        with open(self.rig_yaml, "w") as f:
            f.write(self.motion_obj.rig_yaml(self.origin))
            if self.motion == "trolley":   # the estimator's trolley preset (NHC, flat floor)
                f.write("platform: trolley\n")
        self.truth["RIG"] = self.rig_yaml
        pps = ["--pps-truth", self.truth["PPS"]] if "PPS" in self.truth else []
        # the DMU-11 simulator's sample spacing (its clock drift included): TRUTH at every IMU sample's instant
        period_ns = 1e9 / 200.0 * (1.0 + self.drift_ppm * 1e-6) if "dmu11" in self.sensors else 1e7
        self.sims.append(self.start_process("sim-truth", [sys.executable, "-m", "rigsync.sim.truth", "--lcm", self.url,
                                                          "--duration", str(duration_s + 1.0),
                                                          "--start-ns", str(t_start_ns), *pps,
                                                          "--period-ns", repr(period_ns),
                                                          *self.motion_args()]))

    def _prepare_serial(self) -> None:
        """PM QoS and the pty latency calibration the serial services get (--cpu-latency-us, --latency-us)."""
        if self.low_latency:
            from .ptyprobe import hold_cpu_latency
            self.qos_fd = hold_cpu_latency(0)
            if self.qos_fd is not None:
                self.serial_opts = ["--cpu-latency-us", "0"]
            else:
                self.say("rig: no PM QoS here (needs root): CPU wake-ups stay slow and so do the serial stamps")
        if self.calibrate_latency:
            from .ptyprobe import pty_floor_ns
            self.latency_us = pty_floor_ns() / 1e3
            self.say(f"rig: pty delivery floor {self.latency_us:.1f} us, given to the serial services as "
                     f"--latency-us (the latency calibration a real adapter gets once)")

    def prepare_scene(self) -> None:
        """A wall of four tags seen from 3 m; the rig stands still, so IMU, camera and truth agree. A moving rig:
        the camera's first view (the fake's --scene; the renderer serves the others)."""
        import numpy as np
        if self.motion_obj is not None:
            from . import camera as simcam
            from . import scenecam
            self.scene_pgm = os.path.join(self.out, "scene.pgm")
            simcam.write_pgm(self.scene_pgm, scenecam.render_view(self.motion_obj, 0.0, self.seed, 0))
            return

        from . import camera as simcam
        from . import tagscene as ts
        scene = ts.wall_scene(2, 2)
        rng = np.random.default_rng(self.seed + 7)
        R_sc, p_c = ts.view_of_wall(scene, 3.0, 20.0, rng)
        img = ts.render(scene.camera, R_sc, p_c, scene.tags, rng, noise_sigma=3.0, blur_sigma=0.8)
        self.scene_pgm = os.path.join(self.out, "scene.pgm")
        simcam.write_pgm(self.scene_pgm, img)
        self.rig_yaml = os.path.join(self.out, "rig.yaml")
        with open(self.rig_yaml, "w") as f:
            f.write(ts.rig_yaml(scene, self.origin))
        p_b, R_sb = ts.body_truth(scene, R_sc, p_c)
        self.scene_truth = {"p_body_m": [float(v) for v in p_b],
                            "q_site_from_body": [float(v) for v in ts.rot_to_quat(R_sb)]}
        with open(os.path.join(self.out, "scene-truth.json"), "w") as f:
            json.dump(self.scene_truth, f)
        self.truth["SCENE"] = os.path.join(self.out, "scene-truth.json")

    def wait(self, duration_s: float, progress: bool = True) -> None:
        end = time.time() + duration_s + 3.0 + getattr(self, "pps_lead_s", 0.0)
        last = -1
        while time.time() < end and any(s.alive() for s in self.sims):
            left = int(end - time.time())
            if progress and left != last and left % 5 == 0 and not self.quiet:
                print(f"rig: {left} s left", flush=True)
            last = left
            for p in self.procs:
                if p not in self.sims and not p.alive():
                    raise RuntimeError(f"{p.name} died; see {p.log}:\n" + open(p.log).read()[-2000:])
            time.sleep(0.2)

    def stop(self) -> None:
        # services first (they publish a last HEALTH), the logger last
        for p in reversed(self.procs):
            if p.name != "lcm-logger":
                p.stop()
        time.sleep(0.5)
        for p in self.procs:
            if p.name == "lcm-logger":
                p.stop()
        if self.qos_fd is not None:
            os.close(self.qos_fd)
            self.qos_fd = None


CHANNEL_TYPES = {"IMU": "imu_t", "INS": "ins_t", "PPS": "pps_t", "HEALTH": "health_t", "CAMERA": "image_t",
                 "TAGS": "tag_detections_t", "FIX": "camera_fix_t", "POSE": "pose_t", "INNOVATION": "innovation_t",
                 "TRIGGER": "trigger_t", "TRUTH": "truth_t"}
SYNC_NAMES = ["FREE", "LOCKED", "HOLDOVER"]


def _q(values):
    a = sorted(abs(x) for x in values)
    if not a:
        return float("nan"), float("nan"), float("nan")
    pick = lambda p: a[min(len(a) - 1, int(p * (len(a) - 1) + 0.5))]
    return pick(0.5), pick(0.99), a[-1]


def summarise(log_path: str, truth_files: dict[str, str]) -> tuple[list[str], dict]:
    """Per-channel counts, rates, sequence gaps and sync states; each service's health; the timestamp error of
    every sensor against its simulator's truth (text lines), and the raw errors by channel."""
    import csv

    import lcm

    import rigsync
    rigsync.require_types()
    chans = {}
    last_health = {}
    first_health = {}
    stamps = {}
    msgs = {"IMU": [], "PPS": [], "INS": [], "CAMERA": [], "TRIGGER": []}
    for ev in lcm.EventLog(log_path, "r"):
        c = chans.setdefault(ev.channel, {"n": 0, "first": ev.timestamp, "last": ev.timestamp, "seq_gaps": 0,
                                          "last_seq": None, "bytes": 0, "sync": [0, 0, 0]})
        c["n"] += 1
        c["last"] = ev.timestamp
        c["bytes"] += len(ev.data)
        stamps.setdefault(ev.channel, []).append(ev.timestamp)
        tname = CHANNEL_TYPES.get(ev.channel)
        if tname is None or not hasattr(rigsync, tname):
            continue
        try:
            if ev.channel == "CAMERA":
                # the header and the frame id are all the summary needs: skip decoding megabytes of pixels
                m = _image_head(rigsync, ev.data)
            else:
                m = getattr(rigsync, tname).decode(ev.data)
        except ValueError:
            continue
        if ev.channel == "HEALTH":
            last_health[m.service] = (m, ev.timestamp)
            first_health.setdefault(m.service, (m, ev.timestamp))
            continue
        seq = m.header.seq
        if c["last_seq"] is not None and seq != c["last_seq"] + 1:
            c["seq_gaps"] += 1
        c["last_seq"] = seq
        if 0 <= m.header.sync <= 2:
            c["sync"][m.header.sync] += 1
        if ev.channel in msgs:
            msgs[ev.channel].append(m)
    lines = [f"{'channel':<11} {'count':>7} {'rate Hz':>8} {'seq gaps':>8} {'MB':>8}   sync (FREE/LOCKED/HOLDOVER)"]
    for name, c in sorted(chans.items()):
        span = (c["last"] - c["first"]) / 1e6
        rate = (c["n"] - 1) / span if span > 0 else 0.0
        sync = "/".join(str(x) for x in c["sync"]) if any(c["sync"]) else "-"
        lines.append(f"{name:<11} {c['n']:>7} {rate:>8.1f} {c['seq_gaps']:>8} {c['bytes'] / 1e6:>8.2f}   {sync}")
    lines.append("")
    import numpy as np

    from ..commands.inspect import loss_lines, published_vs_recorded
    hl = {svc: {"channel": m.channel, "samples": m.samples, "log_t_us": t,
                "extra": dict(zip(m.extra_names, m.extra_values))} for svc, (m, t) in last_health.items()}
    hf = {svc: {"samples": m.samples, "log_t_us": t} for svc, (m, t) in first_health.items()}
    losses = loss_lines({"losses": published_vs_recorded(
        {ch: {"log_t_us": np.array(v)} for ch, v in stamps.items()}, hf, hl)})
    losses += [f"WARNING: {name}: {c['seq_gaps']} sequence gaps: messages lost between the service and the log"
               for name, c in sorted(chans.items()) if c["seq_gaps"]]
    if losses:
        lines.extend([""] + losses)
    last_health = {svc: m for svc, (m, _) in last_health.items()}
    for svc, h in sorted(last_health.items()):
        lines.append(f"{svc}: samples {h.samples}, checksum errors {h.checksum_errors}, resyncs {h.resyncs}, "
                     f"dropped {h.dropped}, reconnects {h.reconnects}, sync {SYNC_NAMES[h.sync % 3]}, "
                     f"clock skew {h.clock_skew_ppm:+.2f} ppm")
    errs = {}
    model = None
    if "PPS" in truth_files and os.path.exists(truth_files["PPS"]):
        from . import pps as pps_sim
        model, _ = pps_sim.load_truth(truth_files["PPS"])
        pps = msgs["PPS"]
        locked = [m for m in pps if m.state == 1]
        lines.append("")
        lines.append(f"PPS: {len(pps)} edges, {len(locked)} published LOCKED; host clock rate error fitted "
                     f"{pps[-1].rate_error_ppm if pps else float('nan'):+.3f} ppm (simulated {model.rate_ppm:+.3f})")
        # the mapping error at each locked edge: the published GPS time against the true GPS time of its stamp
        e_map = [(m.header.t_ns - model.gps_of_host_ns(m.edge_host_ns)) / 1e3 for m in locked]
        if e_map:
            med, p99, mx = _q(e_map)
            lines.append(f"  host->GPS mapping error at the edges: median {med:.2f} us, p99 {p99:.2f} us, "
                         f"max {mx:.2f} us")
        errs["PPS"] = e_map
    def sync_rows(label, pairs):
        """Error lines of (sync, t_ns, t_host_ns, true host instant) tuples: naive, then rigsync by sync state."""
        by_sync = {0: [], 1: [], 2: []}
        naive = []
        for sync, t_ns, t_host, t_true in pairs:
            if sync in (1, 2) and model is not None:
                by_sync[sync].append((t_ns - model.gps_of_host_ns(t_true)) / 1e3)
                naive.append((model.gps_of_host_ns(t_host) - model.gps_of_host_ns(t_true)) / 1e3)
            else:
                by_sync[0].append((t_ns - t_true) / 1e3)
                naive.append((t_host - t_true) / 1e3)
        out = ["", f"{label} timestamp error against the simulator's true instants ({len(naive)} samples):"]
        for name, e in [("naive (arrival time)", naive)] + [(f"rigsync t_ns, {SYNC_NAMES[k]}", by_sync[k])
                                                             for k in (0, 1, 2) if by_sync[k]]:
            med, p99, mx = _q(e)
            base = "host base" if name.endswith(("FREE", "time)")) else "GPS time"
            out.append(f"  {name:<24} median {med:9.1f} us   p99 {p99:9.1f} us   max {mx:9.1f} us  ({base})")
        return out, by_sync, naive

    imu = msgs["IMU"]
    if "IMU" in truth_files and imu and os.path.exists(truth_files["IMU"]):
        truth = list(csv.DictReader(open(truth_files["IMU"])))
        by_k = {int(r["k"]): r for r in truth}
        first = imu[0]
        k0 = next(int(r["k"]) for r in truth if r["status"] != "unplugged" and int(r["counter"]) == first.counter)
        pairs = []
        for m in imu:
            r = by_k.get(m.header.t_dev - first.header.t_dev + k0)
            if r is None or int(r["k"]) < 400:   # the first 2 s: the envelope is still forming
                continue
            pairs.append((m.header.sync, m.header.t_ns, m.header.t_host_ns, int(r["t_sample_ns"])))
        rows, by_sync, naive = sync_rows("IMU (after its first 2 s)", pairs)
        lines.extend(rows)
        errs["IMU"] = (by_sync[0] + by_sync[1] + by_sync[2], naive)
        errs["IMU_by_sync"] = by_sync
    if "INS" in truth_files and msgs["INS"] and os.path.exists(truth_files["INS"]):
        by_k = {int(r["k"]): r for r in csv.DictReader(open(truth_files["INS"]))}
        pairs = [(m.header.sync, m.header.t_ns, m.header.t_host_ns, int(by_k[m.counter]["t_sample_ns"]))
                 for m in msgs["INS"][20:] if m.counter in by_k]
        rows, by_sync, _ = sync_rows("INS (after its first 2 s)", pairs)
        lines.extend(rows)
        errs["INS_by_sync"] = by_sync
    if "TRIGGER" in truth_files and msgs["TRIGGER"] and os.path.exists(truth_files["TRIGGER"]):
        from . import trigger as trig_sim
        truth = trig_sim.read_truth(truth_files["TRIGGER"])
        # the service's trigger_seq starts at the board's first seq it saw; the board's own seqs are the truth's
        on_gps = [m for m in msgs["TRIGGER"] if m.header.sync == 1 and m.trigger_seq in truth]
        e_trig = [(m.header.t_ns - truth[m.trigger_seq]) / 1e3 for m in on_gps]
        seqs = [m.trigger_seq for m in msgs["TRIGGER"]]
        steps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
        lines.append("")
        lines.append(f"TRIGGER: {len(seqs)} reports, {len(on_gps)} LOCKED on GPS seconds, {steps} sequence steps "
                     f"other than +1")
        if e_trig:
            med, p99, mx = _q(e_trig)
            lines.append(f"  trigger edge t_ns - true GPS time: median {med:.3f} us, p99 {p99:.3f} us, "
                         f"max {mx:.3f} us")
        errs["TRIGGER"] = e_trig
    cam_truth = truth_files.get("CAMERA")
    if cam_truth and msgs["CAMERA"] and os.path.exists(cam_truth):
        from . import camera as simcam
        by_id = {r["frame_id"]: simcam.truth_mid_exposure_ns(r) for r in simcam.read_truth(cam_truth)}
        pairs = [(m.header.sync, m.header.t_ns, m.header.t_host_ns, by_id[m.frame_id])
                 for m in msgs["CAMERA"][3:] if m.frame_id in by_id]
        rows, by_sync, _ = sync_rows("CAMERA mid-exposure (after its first 3 frames)", pairs)
        lines.extend(rows)
        errs["CAMERA_by_sync"] = by_sync
    if "TRIGGER" in truth_files and cam_truth and msgs["CAMERA"] and msgs["TRIGGER"] and os.path.exists(cam_truth):
        lines.extend(_triggered_frames(msgs, cam_truth, last_health.get("rigsync-camera"), model, errs))
    if "SCENE" in truth_files and os.path.exists(truth_files["SCENE"]):
        lines.append("")
        lines.extend(_visual_summary(log_path, truth_files["SCENE"]))
    if "TRUTH" in chans:
        lines.append("")
        lines.extend(_truth_summary(log_path, truth_files, errs))
    if "INS" in truth_files and "INS" in chans:
        from . import rovins
        lines.append("")
        lines.extend(rovins.summary_lines(log_path, truth_files["INS"]))
    return lines, errs


def _truth_summary(log_path, truth_files, errs):
    """The moving rig against its TRUTH (rigsync.sim.scoring): the camera, the fixes, the fused pose, the INS; the
    plots in the log's folder."""
    import numpy as np

    from . import scoring
    msgs = scoring.read_log(log_path)
    res = scoring.score(msgs, truth_files.get("RIG"))
    errs["SCORE"] = res
    out = []
    dets = msgs["TAGS"]
    folder = os.path.dirname(os.path.abspath(log_path))
    views = _last_line(os.path.join(folder, "sim-views.log"), "scenecam:")
    served = _last_line(os.path.join(folder, "sim-camera.log"), "rs_fake_camera: scene list:")
    if dets:
        out.append(f"camera: {len(dets)} frames detected (median {np.median([d.detect_ms for d in dets]):.0f} ms "
                   f"each, {dets[-1].skipped_frames} skipped while busy); every frame a view from the camera's pose "
                   f"at its mid-exposure, full resolution ({views or 'renderer: no report'}; "
                   f"{served.split(': ', 1)[-1] if served else 'fake: no report'})")
    out.extend(scoring.summary_lines(res))
    try:
        paths = scoring.plots(res, folder)
        out.append("plots: " + "  ".join(paths))
    except Exception as e:  # a summary without its plots still says what it found
        out.append(f"plots: not written ({e})")
    return out


def _last_line(path, prefix):
    if not os.path.exists(path):
        return None
    found = [ln.strip() for ln in open(path, errors="replace") if ln.startswith(prefix)]
    return found[-1].split(prefix, 1)[1].strip() if found else None


def _triggered_frames(msgs, cam_truth, cam_health, model, errs):
    """Frames timed by the sync board: t_ns = their trigger's t_ns + exposure / 2 exactly, the middle of exposure
    against the fake's truth, and what the camera service flagged (frames without trigger, triggers without
    frame)."""
    from . import camera as simcam
    trig = {m.trigger_seq: m for m in msgs["TRIGGER"]}
    by_id = {r["frame_id"]: simcam.truth_mid_exposure_ns(r) for r in simcam.read_truth(cam_truth)}
    timed = [m for m in msgs["CAMERA"] if m.time_source == 1 and m.trigger_seq in trig]
    exact = sum(1 for m in timed
                if m.header.t_ns == trig[m.trigger_seq].header.t_ns + int(round(m.exposure_us * 1000)) // 2)
    e_mid = [(m.header.t_ns - model.gps_of_host_ns_int(by_id[m.frame_id])) / 1e3 for m in timed
             if m.header.sync == 1 and m.frame_id in by_id and model is not None]
    x = dict(zip(cam_health.extra_names, cam_health.extra_values)) if cam_health else {}
    out = ["", f"CAMERA x TRIGGER: {len(msgs['CAMERA'])} frames, {len(timed)} timed by the sync board, "
               f"{exact} with t_ns = trigger t_ns + exposure / 2 exactly; camera flags: "
               f"{x.get('frames_without_trigger', 0)} frames without trigger, "
               f"{x.get('triggers_without_frame', 0)} triggers without frame"]
    if e_mid:
        med, p99, mx = _q(e_mid)
        out.append(f"  mid-exposure t_ns - true GPS time: median {med:.3f} us, p99 {p99:.3f} us, max {mx:.3f} us "
                   f"({len(e_mid)} LOCKED frames)")
    errs["CAMERA_TRIGGERED"] = e_mid
    out.extend(_frames_against_exposures(msgs["CAMERA"], trig, cam_truth, x))
    return out


def _frames_against_exposures(frames, trig, cam_truth, health):
    """Every recorded frame against the fake's truth: the frames it exposed on a board trigger must carry that
    trigger's seq and time (t_ns = trigger t_ns + exposure / 2); those it exposed on none (its own frames) must
    carry none, counted in HEALTH (trigger_unmatched; while the match acquires, trigger_unmatched_acquiring)."""
    from . import camera as simcam
    rows = {r["frame_id"]: r for r in simcam.read_truth(cam_truth)}
    board = os.path.join(os.path.dirname(cam_truth), "trigger-truth.txt")
    seq_of_host = {}
    if os.path.exists(board):
        with open(board) as f:
            for w in (line.split() for line in f):
                if len(w) >= 3:
                    seq_of_host[int(w[2])] = int(w[0])
    on_trigger = own = right = 0
    wrong, own_late, own_taken = [], [], []
    for i, m in enumerate(frames):
        r = rows.get(m.frame_id)
        if r is None:
            continue
        seq = seq_of_host.get(r["t_start_ns"])
        if seq is None:
            own += 1
            if m.trigger_seq != -1:
                own_taken.append(m.frame_id)
            elif i >= 5:
                own_late.append(m.frame_id)
            continue
        on_trigger += 1
        t = trig.get(m.trigger_seq)
        if (m.trigger_seq == seq and t is not None and m.header.t_ns == t.header.t_ns +
                int(round(m.exposure_us * 1000)) // 2):
            right += 1
        else:
            wrong.append((m.frame_id, seq, m.trigger_seq))
    lost = sorted(set(r["frame_id"] for r in rows.values()) - set(m.frame_id for m in frames))
    lost = [f for f in lost if f < max((m.frame_id for m in frames), default=0)]
    # the board's triggers between the first and the last frame the service tied to one that the camera exposed
    # no frame on, or only the frame it lost in transport on purpose: what triggers_without_frame must count
    taken = [m.trigger_seq for m in frames if m.trigger_seq >= 0]
    dropped = registry.TRIGGER_DROPPED_FRAME
    exposed = {seq_of_host.get(r["t_start_ns"]) for r in rows.values() if r["counter"] != dropped}
    no_frame = [s for s in range(min(taken), max(taken)) if s not in exposed] if taken else []
    g = lambda k: health.get(k, 0)
    return [f"  frames against the camera's exposures: {on_trigger} exposed on a board trigger, {right} of them "
            f"with its seq and t_ns = trigger t_ns + exposure / 2; {len(wrong)} wrong {wrong[:5]}",
            f"  {own} exposed on no trigger (the camera's own), {len(own_taken)} of them with a trigger "
            f"{own_taken[:5]}, {len(own_late)} after the first 5 frames; {len(lost)} lost in transport "
            f"{lost[:5]}; {len(no_frame)} board triggers without a frame {no_frame[:5]}",
            f"  camera HEALTH: trigger_matched {g('trigger_matched')}, trigger_unmatched {g('trigger_unmatched')} "
            f"(acquiring {g('trigger_unmatched_acquiring')}), triggered_before_reports "
            f"{g('triggered_before_reports')}, tied back {g('trigger_tied_back')}, "
            f"frames_without_trigger {g('frames_without_trigger')}, triggers_without_frame "
            f"{g('triggers_without_frame')}, missing_frames {g('missing_frames')}, incomplete_dropped "
            f"{g('incomplete_dropped')}"]


def _image_head(rigsync, data):
    """An image_t's header and frame id without its pixels (the fields before `data` have a fixed layout)."""
    import struct
    from types import SimpleNamespace
    if len(data) < 8 or data[:8] != rigsync.image_t._get_packed_fingerprint():
        raise ValueError("not an image_t")
    h = rigsync.header_t._decode_one(__import__("io").BytesIO(data[8:]))
    off = 8 + 8 * 4 + 1 + 4 + 4 * 3            # header (4 int64, int8, float), width, height, stride
    n = struct.unpack_from(">I", data, off)[0]
    off += 4 + n + 1                          # pixel_format string, encoding
    frame_id = struct.unpack_from(">q", data, off)[0]
    exposure_us, _gain_db, trigger_seq = struct.unpack_from(">ffq", data, off + 8)
    # time_source is the last field, after the pixels
    return SimpleNamespace(header=h, frame_id=frame_id, exposure_us=exposure_us, trigger_seq=trigger_seq,
                           time_source=data[-1])


def _visual_summary(log_path, scene_truth_path):
    """Camera frames, tag detections, fixes and the fused pose against the standing rig's true position."""
    import lcm
    import numpy as np

    import rigsync
    with open(scene_truth_path) as f:
        truth = json.load(f)
    p_true = np.array(truth["p_body_m"])
    frames, dets, fixes, poses = 0, [], [], []
    for ev in lcm.EventLog(log_path, "r"):
        if ev.channel == "CAMERA":
            frames += 1
        elif ev.channel == "TAGS":
            dets.append(rigsync.tag_detections_t.decode(ev.data))
        elif ev.channel == "FIX":
            fixes.append(rigsync.camera_fix_t.decode(ev.data))
        elif ev.channel == "POSE":
            poses.append(rigsync.pose_t.decode(ev.data))
    lines = [f"camera: {frames} full frames recorded; tags: {len(dets)} frames detected"
             + (f" (median {np.median([d.detect_ms for d in dets]):.0f} ms each, {dets[-1].skipped_frames} skipped"
                f" while busy)" if dets else "")]
    if fixes:
        e = [float(np.linalg.norm(np.array(f.p_body_m) - p_true)) for f in fixes]
        sd = [float(np.sqrt(np.trace(np.array(f.cov_p_m2).reshape(3, 3)))) for f in fixes]
        lines.append(f"FIX: {len(fixes)} camera fixes from tags {sorted(set(fixes[-1].tag_ids))}: position error "
                     f"median {np.median(e) * 100:.1f} cm, max {max(e) * 100:.1f} cm (stated 1-sigma "
                     f"{np.median(sd) * 100:.1f} cm)")
    if poses:
        last = poses[-1]
        e = float(np.linalg.norm(np.array(last.p_m) - p_true))
        rel = sum(1 for p in poses if p.reliable) / len(poses)
        names = {0: "INERTIAL", 1: "CAMERA", 2: "ZUPT"}
        lines.append(f"POSE: {len(poses)} fused poses; last {e * 100:.1f} cm from the true position, aiding "
                     f"{names.get(last.aiding, last.aiding)}, predicted 2-sigma horizontal "
                     f"{last.horiz_err_2sigma_m * 100:.1f} cm, reliable {rel * 100:.0f} % of the time")
    else:
        lines.append("POSE: none (the estimator waits for its first camera fix)")
    return lines


def run(duration_s: float = 20.0, out_dir: str | None = None, url: str = DEFAULT_URL,
        sensors: tuple[str, ...] | None = None, seed: int = 0, quiet: bool = False,
        realtime: bool = True, motion: str | None = None) -> tuple[str, list[str], dict]:
    """Runs the rig for duration_s (default sensors: the registry's that need no network namespace); returns
    (output folder, summary lines, errors by channel)."""
    if sensors is None:
        sensors = tuple(s.name for s in registry.SENSORS if s.default and not s.needs_netns)
    out = out_dir or tempfile.mkdtemp(prefix="rigsync-sim-")
    rig = Rig(out, url, sensors, seed, quiet=quiet, realtime=realtime, motion=motion)
    try:
        rig.start(duration_s)
        rig.wait(duration_s)
    finally:
        rig.stop()
    lines, errs = summarise(rig.log_path, rig.truth)
    return out, lines, errs
