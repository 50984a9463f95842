"""rigsync-estimator live on LCM (udpm loopback, port 7750): POSE per IMU sample after the first fix, HEALTH, CLI."""
import os
import select
import subprocess
import time

import numpy as np
import pytest

from rigsync import logwrite
from rigsync.procs import stop_process
from rigtest import replayed_poses

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ESTIMATOR = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin", "rigsync-estimator")
URL = "udpm://239.255.76.67:7750?ttl=0"
# every test on a network of its own: nothing else on this group and port reaches it (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("private_lcm_net")


def start_service(rig, extra=()):
    return subprocess.Popen([ESTIMATOR, "--rig", rig, "--lcm", URL, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def drain(lc, seconds):
    end = time.time() + seconds
    while time.time() < end:
        r, _, _ = select.select([lc.fileno()], [], [], max(0.0, end - time.time()))
        if r:
            lc.handle()


def replay_live(log_path, url, speed=4.0, settle_s=30.0):
    """Publishes IMU and FIX of a log over LCM at `speed` times real time; returns what POSE brought back:
    sent {IMU t_ns: publish time}, got {pose t_ns: (arrival time, pose)}, the HEALTH messages, and every pose's
    (t_ns, seq) in the order they came.

    The service answers in order, so once the pose of the last IMU sample is in, every pose before it is too: it
    waits for that pose (up to settle_s, only a service that lost it waits so long). A loaded machine leaves a
    backlog in the service and in this process when the last sample goes out; counting after a fixed wait called
    poses still in it missing (issue 13: 28 of 1078, 327 of 397 in test_cxx_services, none of them lost)."""
    import lcm
    import rigsync as t
    lc = lcm.LCM(url)
    got = {}
    order = []
    health = []

    def on_pose(ch, data):
        m = t.pose_t.decode(data)
        got[m.header.t_ns] = (time.monotonic_ns(), m)
        order.append((m.header.t_ns, m.header.seq))

    # the test's own queue too: LCM keeps 30 messages per subscription unless told otherwise
    lc.subscribe("POSE", on_pose).set_queue_capacity(100000)
    lc.subscribe("HEALTH", lambda ch, data: health.append(t.health_t.decode(data)))
    # wait until the service is up (its first HEALTH)
    end = time.time() + 10
    while not health and time.time() < end:
        drain(lc, 0.1)
    assert health, "no HEALTH from rigsync-estimator"
    sent = {}
    events = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(log_path, "r") if e.channel in ("IMU", "FIX")]
    t0_us = events[0][0]
    wall0 = time.monotonic()
    for ts, ch, data in events:
        due = wall0 + (ts - t0_us) * 1e-6 / speed
        while True:
            now = time.monotonic()
            if now >= due:
                break
            r, _, _ = select.select([lc.fileno()], [], [], due - now)
            if r:
                lc.handle()
        if ch == "IMU":
            sent[t.imu_t.decode(data).header.t_ns] = time.monotonic_ns()
        lc.publish(ch, data)
    last = max(sent)
    end = time.monotonic() + settle_s
    while last not in got and time.monotonic() < end:
        drain(lc, 0.05)
    drain(lc, 0.2)  # a pose after the last sample's would be a fault: give it the chance to show
    return sent, got, health, order


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    if not os.path.exists(ESTIMATOR):
        pytest.fail(f"{ESTIMATOR} not built: run make")
    from rigsync.sim import logsim
    d = tmp_path_factory.mktemp("est_live")
    log, rig = str(d / "walk.lcm"), str(d / "rig.yaml")
    logsim.simulate(log, scenario="walk", duration_s=6.0, seed=2, truth=False)
    logsim.write_rig(rig)
    return log, rig, d


def test_live_service_publishes_one_pose_per_imu_sample_after_the_first_fix(sim):
    log, rig, d = sim
    p = start_service(rig)
    try:
        sent, got, health, order = replay_live(log, URL, speed=3.0)
    finally:
        rc = stop_process(p)
    out = p.stdout.read()
    assert rc == 0, out
    assert len(sent) >= 1000
    # fixes start at 0.5 s and arrive 40-90 ms later: poses from about 0.6 s on, exactly one per IMU sample, in
    # the samples' order, numbered without a gap, however late they come (a loaded machine delays, never drops)
    imu_t = np.array(sorted(sent))
    after_start = imu_t[imu_t >= min(got)]
    missing = [t for t in after_start if t not in got]
    assert not missing, f"{len(missing)} of {len(after_start)} poses missing (first at t_ns {missing[0]})"
    assert [t for t, _ in order] == list(after_start), "poses out of order or repeated"
    assert [s for _, s in order] == list(range(len(order))), "POSE header.seq has gaps"
    # and the service says the same: every pose it made went out, no IMU message was lost on the way in
    assert f"stopping: {len(order)} poses, 0 malformed messages, 0 IMU messages lost" in out, out
    # they are the replay's of the same messages, byte for byte: load changes when the poses come, never what they are
    ref = replayed_poses(ESTIMATOR, rig, log, str(d))
    differ = sum(got[x][1].encode() != b for x, b in zip(after_start, ref))
    assert len(ref) == len(after_start) and differ == 0, f"{differ} of {len(ref)} live poses differ from the replay's"
    lat_ms = np.array([(got[t][0] - sent[t]) * 1e-6 for t in after_start])
    print(f"live latency IMU -> POSE (load {os.getloadavg()[0]:.1f}): p50 {np.percentile(lat_ms, 50):.2f} ms, "
          f"p99 {np.percentile(lat_ms, 99):.2f} ms (figures: make bench)")
    # each pose goes out as its sample is handled, not held back (a service that published on its 1 Hz loop tick
    # would be at ~500 ms); the figures belong to bench_estimator, this bound to a correct program at load 20
    assert np.percentile(lat_ms, 50) < 250.0
    last = got[max(got)][1]
    assert last.reliable and last.aiding == 1
    assert health[-1].service == "rigsync-estimator"


def test_cli_errors_name_the_file_and_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: high}}\n")
    r = subprocess.run([ESTIMATOR, "--rig", str(bad), "--replay", "/nonexistent.lcm"], capture_output=True, text=True)
    assert r.returncode == 2
    assert str(bad) in r.stderr and "site.origin.alt_m" in r.stderr
    good = tmp_path / "rig.yaml"
    good.write_text("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 1.0}}\n")
    tune = tmp_path / "tune.yaml"
    tune.write_text("zupt_full: {window: 1}\n")
    r = subprocess.run([ESTIMATOR, "--rig", str(good), "--config", str(tune), "--replay", "/x.lcm"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "zupt_full.window" in r.stderr
    r = subprocess.run([ESTIMATOR, "--rig", str(good), "--replay", "/nonexistent.lcm"], capture_output=True, text=True)
    assert r.returncode == 1 and "/nonexistent.lcm" in r.stderr
    r = subprocess.run([ESTIMATOR, "--bogus"], capture_output=True, text=True)
    assert r.returncode == 2 and "--bogus" in r.stderr


def test_replay_survives_garbage_on_its_channels(tmp_path):
    from rigsync.sim import logsim
    log = str(tmp_path / "junk.lcm")
    rig = str(tmp_path / "rig.yaml")
    logsim.write_rig(rig)
    rng = np.random.default_rng(1)
    logwrite.write_events(log, [(k * 1_000_000, ["IMU", "FIX", "INS"][k % 3],
                                 rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8).tobytes())
                                for k in range(300)], epoch_us=0)
    r = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", log, "--out", str(tmp_path / "o.lcm")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "decode errors 300" in r.stderr


def test_replay_resyncs_after_corrupt_bytes_in_the_log(tmp_path):
    from rigsync.sim import logsim
    log, rig = str(tmp_path / "w.lcm"), str(tmp_path / "rig.yaml")
    logsim.write_rig(rig)
    logsim.simulate(log, scenario="walk", duration_s=4.0, seed=9, truth=False)
    raw = bytearray(open(log, "rb").read())
    rng = np.random.default_rng(4)
    for off in rng.integers(1000, len(raw) - 1000, 20):
        raw[off:off + 16] = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
    bad = str(tmp_path / "bad.lcm")
    open(bad, "wb").write(bytes(raw[: len(raw) - 37]))   # and a truncated last record
    r = subprocess.run([ESTIMATOR, "--rig", rig, "--replay", bad, "--out", str(tmp_path / "o.lcm")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "skipped bytes 0;" not in r.stderr
    poses = logsim.read_poses(str(tmp_path / "o.lcm"), "POSE")
    assert len(poses["t_ns"]) > 600


def test_live_service_loses_no_imu_sample_of_the_burst_a_stall_releases(sim):
    """Issue 13: under load the estimator lost poses. A stalled process wakes to a burst: its LCM read thread
    drains the socket into the subscription queue faster than the filter thread empties it, and LCM's default
    queue (30 messages) dropped the rest silently. SIGSTOP, 150 IMU samples, SIGCONT is that stall, made exact."""
    import signal
    import lcm
    import rigsync as t
    log, rig, d = sim
    p = start_service(rig)
    lc = lcm.LCM(URL + "&recv_buf_size=4194304")
    got, health = set(), []

    def on_pose(ch, data):
        got.add(t.pose_t.decode(data).header.t_ns)

    lc.subscribe("POSE", on_pose).set_queue_capacity(100000)
    lc.subscribe("HEALTH", lambda ch, data: health.append(t.health_t.decode(data)))
    try:
        end = time.time() + 10
        while not health and time.time() < end:
            drain(lc, 0.1)
        assert health, "no HEALTH from rigsync-estimator"
        events = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(log, "r") if e.channel in ("IMU", "FIX")]
        # the first 2 s at 4x real time: the filter starts on the first fixes
        t0_us, wall0 = events[0][0], time.monotonic()
        k = 0
        while events[k][0] - t0_us < 2_000_000:
            ts, ch, data = events[k]
            while time.monotonic() < wall0 + (ts - t0_us) * 1e-6 / 4.0:
                drain(lc, 0.001)
            lc.publish(ch, data)
            k += 1
        drain(lc, 0.5)
        assert got, "no POSE before the stall: the filter did not start"
        burst = []
        p.send_signal(signal.SIGSTOP)
        try:
            time.sleep(0.1)
            while len(burst) < 150:
                ts, ch, data = events[k]
                k += 1
                if ch == "IMU":
                    burst.append(t.imu_t.decode(data).header.t_ns)
                    lc.publish(ch, data)
        finally:
            p.send_signal(signal.SIGCONT)
        # poses come in order. Until the burst's last one is in or none came for 1 s, then the sample after the
        # burst: once its pose is in every earlier sample was handled (a loaded machine takes its time over the
        # burst), and one lost before it is a gap in header.seq the service must count (a loss at the very end of
        # a stream leaves no gap)
        quiet, n = time.monotonic(), len(got)
        while burst[-1] not in got and time.monotonic() < quiet + 1.0:
            drain(lc, 0.05)
            if len(got) > n:
                quiet, n = time.monotonic(), len(got)
        after = next(data for _, ch, data in events[k:] if ch == "IMU")
        lc.publish("IMU", after)
        end = time.monotonic() + 10   # (no pose at all when the gap restarted the filter)
        while t.imu_t.decode(after).header.t_ns not in got and time.monotonic() < end:
            drain(lc, 0.05)
        missing = [x for x in burst if x not in got]
    finally:
        rc = stop_process(p)
    out = p.stdout.read()
    assert rc == 0, out
    lost = out.rsplit("poses, ", 1)[-1].strip()
    assert not missing, f"{len(missing)} of {len(burst)} poses of the burst missing (the service: {lost})"
    assert " poses, 0 malformed messages, 0 IMU messages lost" in out, out


def test_live_service_counts_the_outputs_it_could_not_send(sim, private_lcm_net):
    """A pose the service made and LCM failed to send is lost: it is counted (HEALTH poses_unsent, in errors; the
    stop line) and said once on stderr, and HEALTH's samples are the poses that went out. The multicast route of the
    test's private network goes away while a stalled service has a burst to handle, and comes back after."""
    import signal
    import lcm
    import rigsync as t
    if not private_lcm_net:
        pytest.skip("needs a private network namespace (root) to take its multicast route away")
    log, rig, _ = sim
    route = ["ip", "route", "{}", "224.0.0.0/4", "dev", "lo"]
    p = start_service(rig)
    lc = lcm.LCM(URL)
    got, health = [], []
    lc.subscribe("POSE", lambda ch, data: got.append(t.pose_t.decode(data).header.t_ns)).set_queue_capacity(100000)
    lc.subscribe("HEALTH", lambda ch, data: health.append(t.health_t.decode(data)))
    events = [(e.channel, e.data) for e in lcm.EventLog(log, "r") if e.channel in ("IMU", "FIX")]
    imu_t = [t.imu_t.decode(data).header.t_ns if ch == "IMU" else None for ch, data in events]
    said = b""
    try:
        end = time.monotonic() + 10
        while not health and time.monotonic() < end:
            drain(lc, 0.1)
        assert health, "no HEALTH from rigsync-estimator"
        k = 0
        while not got and k < len(events):     # up to the first pose
            lc.publish(*events[k])
            k += 1
            drain(lc, 0.002)
        assert got, "the filter did not start"
        p.send_signal(signal.SIGSTOP)
        try:
            for _ in range(100):
                lc.publish(*events[k])
                k += 1
            subprocess.run([a.format("del") for a in route], check=True)
        finally:
            p.send_signal(signal.SIGCONT)
        end = time.monotonic() + 10
        while b"sending POSE failed" not in said and time.monotonic() < end:
            if select.select([p.stdout], [], [], 0.1)[0]:
                said += os.read(p.stdout.fileno(), 65536)
        subprocess.run([a.format("add") for a in route], check=True)
        # the next sample's pose: every sample before it was handled (poses come in order)
        k_next = next(j for j in range(k, len(events)) if imu_t[j] is not None)
        for j in range(k, k_next + 1):
            lc.publish(*events[j])
        end = time.monotonic() + 10
        while imu_t[k_next] not in got and time.monotonic() < end:
            drain(lc, 0.05)
        n_health = len(health)
        end = time.monotonic() + 5
        while len(health) == n_health and time.monotonic() < end:
            drain(lc, 0.05)
    finally:
        rc = stop_process(p)
    out = (said + p.stdout.read().encode()).decode()
    assert rc == 0, out
    assert "sending POSE failed (Network is unreachable)" in out, out
    want = [x for x in imu_t[:k_next + 1] if x is not None and x >= got[0]]
    unsent = len(want) - len(got)
    assert unsent > 0 and set(got) <= set(want), (len(want), len(got))
    assert f"stopping: {len(got)} poses, 0 malformed messages, 0 IMU messages lost, {unsent} poses and " in out, out
    h = health[-1]
    extra = dict(zip(h.extra_names, h.extra_values))
    assert h.samples == len(got) and extra["poses_unsent"] == unsent, (h.samples, extra)
    assert h.errors >= unsent + extra["innovations_unsent"]
