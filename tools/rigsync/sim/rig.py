"""The whole rig, simulated: sensor simulators drive the real services, lcm-logger records, truth is compared."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from .. import paths

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


class Proc:
    def __init__(self, name, cmd, log, env=None):
        self.name = name
        self.log = log
        e = dict(os.environ)
        e.update(env or {})
        self.p = subprocess.Popen(cmd, env=e, stdout=open(log, "w"), stderr=subprocess.STDOUT)

    def alive(self):
        return self.p.poll() is None

    def stop(self, timeout=5):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        return self.p.returncode


def _wait_link(path, timeout=10):
    end = time.time() + timeout
    while time.time() < end:
        if os.path.lexists(path):
            return True
        time.sleep(0.02)
    return False


class Rig:
    """Starts simulators and services for the sensors asked for; records everything with lcm-logger."""

    def __init__(self, out_dir, url=DEFAULT_URL, sensors=("dmu11",), seed=0, drift_ppm=35.0, quiet=False,
                 realtime=False):
        self.out = out_dir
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

    def say(self, msg):
        if not self.quiet:
            print(msg, flush=True)

    def _start(self, name, cmd, env=None):
        if self.realtime and name.startswith(("rigsync-", "sim-")):
            cmd = ["chrt", "-f", "20", *cmd]
        p = Proc(name, cmd, os.path.join(self.out, name + ".log"), env)
        self.procs.append(p)
        return p

    def start(self, duration_s):
        os.makedirs(self.out, exist_ok=True)
        if os.path.exists(self.log_path):
            os.unlink(self.log_path)
        self._start("lcm-logger", [paths.lcm_logger(), "--quiet", f"--lcm-url={self.url}", self.log_path])
        t_start = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 1_500_000_000
        shim = {"LD_PRELOAD": paths.pty_shim()}   # simulators serve ptys; libserialport needs the test shim
        py = sys.executable
        if "dmu11" in self.sensors:
            link = os.path.join(self.out, "dmu11")
            self.truth["IMU"] = os.path.join(self.out, "dmu11-truth.csv")
            self.sims.append(self._start("sim-dmu11", [py, "-m", "rigsync.sim.dmu11", "--link", link,
                                                        "--truth", self.truth["IMU"], "--duration", str(duration_s),
                                                        "--drift-ppm", str(self.drift_ppm), "--seed", str(self.seed),
                                                        "--start-ns", str(t_start)]))
            if not _wait_link(link):
                raise RuntimeError("the DMU-11 simulator did not create its pty")
            self._start("rigsync-dmu11", [paths.service("rigsync-dmu11"), "--port", link, "--lcm", self.url], shim)
        self.say(f"rig: {', '.join(self.sensors)} simulated for {duration_s:.0f} s; recording {self.log_path}")

    def wait(self, duration_s, progress=True):
        end = time.time() + duration_s + 3.0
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

    def stop(self):
        # services first (they publish a last HEALTH), the logger last
        for p in reversed(self.procs):
            if p.name != "lcm-logger":
                p.stop()
        time.sleep(0.5)
        for p in self.procs:
            if p.name == "lcm-logger":
                p.stop()


def summarise(log_path, truth_files):
    """Per-channel counts, rates, sequence drops and t_ns error against the simulator's truth (text lines)."""
    import csv

    import lcm

    import rigsync
    rigsync.require_types()
    decoders = {"IMU": rigsync.imu_t, "HEALTH": rigsync.health_t}
    chans = {}
    last_health = {}
    imu = []
    for ev in lcm.EventLog(log_path, "r"):
        c = chans.setdefault(ev.channel, {"n": 0, "first": ev.timestamp, "last": ev.timestamp, "seq_gaps": 0,
                                          "last_seq": None, "bytes": 0})
        c["n"] += 1
        c["last"] = ev.timestamp
        c["bytes"] += len(ev.data)
        typ = decoders.get(ev.channel)
        if typ is None:
            continue
        m = typ.decode(ev.data)
        if ev.channel == "HEALTH":
            last_health[m.service] = m
            continue
        seq = m.header.seq
        if c["last_seq"] is not None and seq != c["last_seq"] + 1:
            c["seq_gaps"] += 1
        c["last_seq"] = seq
        if ev.channel == "IMU":
            imu.append(m)
    lines = [f"{'channel':<10} {'count':>7} {'rate Hz':>8} {'seq gaps':>8} {'MB':>7}"]
    for name, c in sorted(chans.items()):
        span = (c["last"] - c["first"]) / 1e6
        rate = (c["n"] - 1) / span if span > 0 else 0.0
        lines.append(f"{name:<10} {c['n']:>7} {rate:>8.1f} {c['seq_gaps']:>8} {c['bytes'] / 1e6:>7.2f}")
    lines.append("")
    for svc, h in sorted(last_health.items()):
        lines.append(f"{svc}: samples {h.samples}, checksum errors {h.checksum_errors}, resyncs {h.resyncs}, "
                     f"dropped {h.dropped}, reconnects {h.reconnects}, sync {['FREE', 'LOCKED', 'HOLDOVER'][h.sync]}, "
                     f"clock skew {h.clock_skew_ppm:+.2f} ppm")
    errs = {}
    if "IMU" in truth_files and imu and os.path.exists(truth_files["IMU"]):
        truth = list(csv.DictReader(open(truth_files["IMU"])))
        by_counter_k = {int(r["k"]): r for r in truth}
        first = imu[0]
        k0 = next(int(r["k"]) for r in truth if r["status"] != "unplugged" and int(r["counter"]) == first.counter)
        e_rs, e_naive = [], []
        for m in imu:
            r = by_counter_k.get(m.header.t_dev - first.header.t_dev + k0)
            if r is None or int(r["k"]) < 400:   # the first 2 s: the envelope is still forming
                continue
            e_rs.append((m.header.t_ns - int(r["t_sample_ns"])) / 1e3)
            e_naive.append((m.header.t_host_ns - int(r["t_sample_ns"])) / 1e3)
        errs["IMU"] = (e_rs, e_naive)
        lines.append("")
        lines.append(f"IMU timestamp error against the simulator's truth ({len(e_rs)} samples after the first 2 s):")
        for label, e in (("naive (arrival time)", e_naive), ("rigsync t_ns", e_rs)):
            a = sorted(abs(x) for x in e)
            if a:
                q = lambda p: a[min(len(a) - 1, int(p * (len(a) - 1) + 0.5))]
                lines.append(f"  {label:<22} median {q(0.5):9.1f} us   p99 {q(0.99):9.1f} us   max {a[-1]:9.1f} us")
    return lines, errs


def run(duration_s=20.0, out_dir=None, url=DEFAULT_URL, sensors=("dmu11",), seed=0, quiet=False):
    out = out_dir or tempfile.mkdtemp(prefix="rigsync-sim-")
    rig = Rig(out, url, sensors, seed, quiet=quiet)
    try:
        rig.start(duration_s)
        rig.wait(duration_s)
    finally:
        rig.stop()
    lines, errs = summarise(rig.log_path, rig.truth)
    return out, lines, errs
