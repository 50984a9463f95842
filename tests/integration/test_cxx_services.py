"""rigsync-estimator and rigsync-tags as services: any input bytes (live, replay), sd_notify/watchdog, SIGHUP, CLI."""
import os
import select
import signal
import socket
import struct
import subprocess
import time

import numpy as np
import pytest

from rigsync.procs import stop_process
from rigtest import replayed_poses

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin")
ESTIMATOR = os.path.join(BIN, "rigsync-estimator")
TAGS = os.path.join(BIN, "rigsync-tags")
URL = "udpm://239.255.76.67:7761?ttl=0"
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"   # the C services' default (logger/core/rs_service.c)
FIX_NTAGS_OFFSET = 8 + 37 + 3 * 8 + 9 * 8 + 1 + 4 * 8 + 9 * 8 + 8   # hash, header, fields before ntags
# every test on a network of its own: nothing else on this group and port reaches it (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("private_lcm_net")


def bad_fixes(good):
    """The issue-14 messages: a real camera_fix_t with ntags -1 and 0x7fffffff (the tags stay where they were)."""
    out = []
    for n in (-1, 0x7FFFFFFF):
        b = bytearray(good)
        b[FIX_NTAGS_OFFSET:FIX_NTAGS_OFFSET + 4] = struct.pack(">i", n)
        out.append(bytes(b))
    return out


def bad_images():
    import rigsync as t
    m = t.image_t()
    m.width, m.height, m.stride, m.pixel_format, m.size, m.data = 8, 8, 8, "Mono8", 64, bytes(64)
    good = m.encode()
    fmt = 8 + 37 + 12
    size = fmt + 4 + len("Mono8") + 1 + 1 + 8 + 4 + 4 + 8
    out = []
    for off, n in ((size, -1), (size, 0x7FFFFFFF), (fmt, 0), (fmt, -1), (fmt, 0x7FFFFFFF)):
        b = bytearray(good)
        b[off:off + 4] = struct.pack(">i", n)
        out.append(bytes(b))
    return out


class Bus:
    """One LCM handle: publish, and collect what comes back per channel."""

    def __init__(self, url=URL, service=None):
        import lcm
        import rigsync as t
        self.t = t
        self.lc = lcm.LCM(url)
        self.health, self.poses, self.tags = [], [], []
        self.service = service
        self.lc.subscribe("HEALTH", self._on_health)
        s = self.lc.subscribe("POSE", lambda c, d: self.poses.append(t.pose_t.decode(d)))
        s.set_queue_capacity(100000)
        self.lc.subscribe("TAGS", lambda c, d: self.tags.append(t.tag_detections_t.decode(d)))

    def _on_health(self, c, d):
        m = self.t.health_t.decode(d)
        if self.service is None or m.service == self.service:
            self.health.append((time.monotonic(), m))

    def drain(self, seconds):
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            r, _, _ = select.select([self.lc.fileno()], [], [], left)
            if r:
                self.lc.handle()

    def wait(self, pred, seconds):
        end = time.monotonic() + seconds
        while not pred() and time.monotonic() < end:
            self.drain(0.05)
        return pred()


def extra(h, name):
    return dict(zip(h.extra_names, h.extra_values)).get(name)


def stop(p, sig=signal.SIGINT):
    return stop_process(p, sig, timeout=10)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    for b in (ESTIMATOR, TAGS):
        if not os.path.exists(b):
            pytest.fail(f"{b} not built: run make")
    from rigsync.sim import logsim
    d = tmp_path_factory.mktemp("cxxsvc")
    log, rig = str(d / "walk.lcm"), str(d / "rig.yaml")
    logsim.simulate(log, scenario="walk", duration_s=4.0, seed=5, truth=False)
    logsim.write_rig(rig)
    return log, rig, d


def log_events(path, channels=("IMU", "FIX")):
    import lcm
    return [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(path, "r") if e.channel in channels]


def test_estimator_live_survives_camera_fix_with_impossible_ntags_and_junk(sim):
    log, rig, d = sim
    import rigsync as t
    events = log_events(log)
    good_fix = next(data for _, ch, data in events if ch == "FIX")
    rng = np.random.default_rng(3)
    junk = [("FIX", b) for b in bad_fixes(good_fix)]
    junk += [(ch, rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes())
             for ch in ("IMU", "FIX", "INS") * 3]
    imu_t = [t.imu_t.decode(data).header.t_ns for _, ch, data in events if ch == "IMU"]
    half = len(events) // 2
    t_junk = max(t.imu_t.decode(data).header.t_ns for _, ch, data in events[:half] if ch == "IMU")
    p = subprocess.Popen([ESTIMATOR, "--rig", rig, "--lcm", URL], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    try:
        bus = Bus(service="rigsync-estimator")
        assert bus.wait(lambda: bus.health, 10), "no HEALTH from rigsync-estimator"
        t0_us, wall0 = events[0][0], time.monotonic()
        try:
            for k, (ts, ch, data) in enumerate(events):
                if k == half:       # in the middle of the run, after the filter started
                    for jch, jdata in junk:
                        bus.lc.publish(jch, jdata)
                if k == len(events) * 9 // 10:     # what load does, made certain: the last tenth comes late, in
                    p.send_signal(signal.SIGSTOP)   # a burst (85 messages: the stock socket buffer holds them)
                while time.monotonic() < wall0 + (ts - t0_us) * 1e-6 / 4.0:   # 4x real time
                    bus.drain(0.001)
                bus.lc.publish(ch, data)
        finally:
            p.send_signal(signal.SIGCONT)
        # poses come in order: once the last sample's is in, all are (under load the backlog in the service and in
        # this process takes a while; counting at once called 70 of 397 poses missing that were only late)
        bus.wait(lambda: bus.poses and bus.poses[-1].header.t_ns == imu_t[-1], 15)
        bus.wait(lambda: bus.health and extra(bus.health[-1][1], "malformed") == len(junk), 5)
        assert p.poll() is None, "rigsync-estimator died: " + p.stdout.read()
        h = bus.health[-1][1]
        assert extra(h, "malformed") == len(junk), (h.extra_names, h.extra_values)
        assert h.errors >= len(junk)
    finally:
        rc = stop(p)
    out = p.stdout.read()
    assert rc == 0, out
    assert f"{len(junk)} malformed" in out
    # it kept going: exactly one pose per IMU sample from the start on, the junk's neighbours included, in order
    got = [m.header.t_ns for m in bus.poses]
    assert got and got[0] < t_junk, "the filter had not started before the junk"
    want = imu_t[imu_t.index(got[0]):]
    missing = sorted(set(want) - set(got))
    assert not missing, (f"{len(missing)} of {len(want)} poses missing, {sum(x > t_junk for x in missing)} "
                         f"after the junk")
    assert got == want, "poses out of order or repeated"
    assert [m.header.seq for m in bus.poses] == list(range(len(got))), "POSE header.seq has gaps"
    assert f"stopping: {len(got)} poses, {len(junk)} malformed messages, 0 IMU messages lost" in out, out
    # and they are the clean replay's, byte for byte: the junk changed nothing, nor did the load
    ref = replayed_poses(ESTIMATOR, rig, log, str(d))
    differ = sum(m.encode() != b for m, b in zip(bus.poses, ref))
    assert len(ref) == len(got) and differ == 0, f"{differ} of {len(ref)} live poses differ from the clean replay's"


def test_estimator_replay_with_impossible_fixes_gives_the_clean_runs_output(sim, tmp_path):
    import lcm

    from rigsync.logwrite import write_events
    log, rig, d = sim
    events = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(log, "r")]
    good_fix = next(data for _, ch, data in events if ch == "FIX")
    bad = bad_fixes(good_fix)
    dirty = str(tmp_path / "dirty.lcm")
    out_events = []
    inserted = 0
    for k, (ts, ch, data) in enumerate(events):
        if k % 37 == 20:
            out_events.append((ts * 1000, "FIX", bad[inserted % 2]))
            inserted += 1
        out_events.append((ts * 1000, ch, data))
    write_events(dirty, out_events, epoch_us=0, sort=False)
    outs = []
    for name, src in (("clean", log), ("dirty", dirty)):
        out = str(tmp_path / f"{name}.out.lcm")
        r = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", src, "--out", out], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0, r.stderr
        outs.append((r.stderr, open(out, "rb").read()))
    assert inserted > 10
    assert "decode errors 0," in outs[0][0]
    assert f"decode errors {inserted}," in outs[1][0], outs[1][0]
    assert outs[0][1] == outs[1][1], "the malformed fixes changed the output"


def test_tags_live_survives_malformed_frames_and_keeps_detecting(sim):
    log, rig, d = sim
    import rigsync as t
    p = subprocess.Popen([TAGS, "--lcm", URL, "--threads", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    try:
        bus = Bus(service="rigsync-tags")
        assert bus.wait(lambda: bus.health, 10), "no HEALTH from rigsync-tags"
        bad = bad_images()
        rng = np.random.default_rng(8)
        bad += [rng.integers(0, 256, int(rng.integers(0, 500)), dtype=np.uint8).tobytes() for _ in range(5)]
        for b in bad:
            bus.lc.publish("CAMERA", b)
        m = t.image_t()
        m.width, m.height, m.stride, m.pixel_format, m.size = 64, 48, 64, "Mono8", 64 * 48
        m.data = bytes(64 * 48)
        m.trigger_seq = -1
        for seq in range(3):
            m.header.seq = seq
            bus.lc.publish("CAMERA", m.encode())
            bus.drain(0.3)
        assert bus.wait(lambda: bus.tags and extra(bus.health[-1][1], "malformed") == len(bad), 5)
        assert p.poll() is None, "rigsync-tags died: " + p.stdout.read()
        h = bus.health[-1][1]
        assert extra(h, "malformed") == len(bad) and h.errors >= len(bad)
        assert bus.tags[-1].ndetections == 0
    finally:
        rc = stop(p)
    assert rc == 0, p.stdout.read()


class NotifySocket:
    """A stand-in for systemd's notify socket: collects the datagrams a service sends, with their arrival times."""

    def __init__(self, path):
        self.path = path
        self.s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.s.bind(path)
        self.s.setblocking(False)
        self.msgs = []

    def poll(self):
        while True:
            try:
                self.msgs.append((time.monotonic(), self.s.recv(4096).decode()))
            except BlockingIOError:
                return self.msgs

    def times(self, state):
        return [t for t, m in self.poll() if state in m.split("\n")]


@pytest.mark.parametrize("service", ["rigsync-estimator", "rigsync-tags"])
def test_service_notifies_ready_pings_the_watchdog_and_stops_on_sighup_after_a_last_health(sim, tmp_path, service):
    log, rig, d = sim
    ns = NotifySocket(str(tmp_path / "notify.sock"))
    cmd = [ESTIMATOR, "--rig", rig, "--lcm", URL] if service == "rigsync-estimator" else [TAGS, "--lcm", URL]
    env = dict(os.environ, NOTIFY_SOCKET=ns.path, WATCHDOG_USEC="400000")
    bus = Bus(service=service)
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 10
        while not ns.times("READY=1") and time.monotonic() < end:
            time.sleep(0.05)
        assert ns.times("READY=1"), f"no READY=1 from {service}: {ns.poll()}"
        bus.drain(2.0)
        t_ready = ns.times("READY=1")[0]
        pings = [t for t in ns.times("WATCHDOG=1") if t >= t_ready]
        # WATCHDOG_USEC 0.4 s: a ping at least every 0.2 s; over ~2 s at least 6 even on a loaded machine
        assert len(pings) >= 6, pings
        assert len(bus.health) >= 2
        n_health = len(bus.health)
        t_hup = time.monotonic()
        p.send_signal(signal.SIGHUP)
        p.wait(10)
        bus.drain(0.5)
    finally:
        rc = stop(p)
    out = p.stdout.read()
    assert rc == 0, out
    assert ns.times("STOPPING=1"), ns.poll()
    assert any(t >= t_hup for t, _ in bus.health[n_health:]), "no HEALTH after SIGHUP"


def test_services_share_the_cli_conventions(tmp_path):
    for b in (ESTIMATOR, TAGS):
        name = os.path.basename(b)
        r = subprocess.run([b, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and DEFAULT_URL in r.stdout and "--version" in r.stdout, r.stdout
        assert "SIGHUP" in r.stdout
        r = subprocess.run([b, "--version"], capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout.startswith(name + " "), r.stdout
        r = subprocess.run([b, "--no-such-option"], capture_output=True, text=True)
        assert r.returncode == 2 and "--no-such-option" in r.stderr
        r = subprocess.run([b, "--lcm"], capture_output=True, text=True)
        assert r.returncode == 2 and "--lcm needs a value" in r.stderr
    r = subprocess.run([TAGS, "--help"], capture_output=True, text=True)
    for opt in ("--camera-channel", "--tags-channel", "--fix-channel"):
        assert opt in r.stdout
    r = subprocess.run([ESTIMATOR, "--help"], capture_output=True, text=True)
    for opt in ("--imu-channel", "--fix-channel", "--ins-channel", "--pose-channel", "--innovation-channel"):
        assert opt in r.stdout


@pytest.mark.parametrize("unit", ["rigsync-estimator.service", "rigsync-tags.service"])
def test_cxx_units_are_notify_services_under_the_watchdog(unit):
    text = open(os.path.join(REPO, "systemd", unit)).read()
    keys = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            keys[k.strip()] = v.strip()
    assert keys.get("Type") == "notify" and keys.get("NotifyAccess") == "main", keys
    assert float(keys["WatchdogSec"]) >= 2.0     # pings come at least every second (HEALTH's period)
    assert "--lcm ${RIGSYNC_LCM_URL}" in keys["ExecStart"]


def test_estimator_health_counts_imu_messages_lost_before_it(sim):
    """Published and received can be compared: the IMU messages that never reached the filter (gaps in the
    publisher's header.seq) are HEALTH's dropped."""
    log, rig, d = sim
    import rigsync as t
    imus = [t.imu_t.decode(data) for _, ch, data in log_events(log, ("IMU",))][:300]
    lost = set(range(100, 107)) | {200, 250}
    p = subprocess.Popen([ESTIMATOR, "--rig", rig, "--lcm", URL], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    try:
        bus = Bus(service="rigsync-estimator")
        assert bus.wait(lambda: bus.health, 10), "no HEALTH from rigsync-estimator"
        for k, m in enumerate(imus):
            m.header.seq = k
            if k not in lost:
                bus.lc.publish("IMU", m.encode())
            if k % 10 == 0:
                bus.drain(0.005)
        assert bus.wait(lambda: bus.health[-1][1].dropped == len(lost), 5), bus.health[-1][1].dropped
    finally:
        rc = stop(p)
    out = p.stdout.read()
    assert rc == 0, out
    assert f"{len(lost)} IMU messages lost" in out, out
