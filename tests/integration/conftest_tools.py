"""Synthetic rigsync logs for the tools tests: IMU, PPS, INS, POSE, TRUTH, FIX, IMAGE, TRIGGER, HEALTH with truth."""
import math

import numpy as np

import rigsync
from rigsync.export.timefit import OnlineClock
from rigsync.logwrite import write_events
from rigsync.logwrite import write_fixed as write_fast_log  # noqa: F401 (the tests' name for it)

GPS0_NS = 1_400_000_000 * 1_000_000_000        # GPS time at host time 0 (a 2024 epoch)
HOST_RATE_ERR = 3e-6                             # host clock runs 3 ppm slow against GPS
IMU_TICK_NS = 5_000_000
IMU_SKEW = 40e-6                                 # IMU crystal 40 ppm slow against host
WIRE_NS = 400_000


def host_to_gps(h):
    return GPS0_NS + np.round(np.asarray(h, np.float64) * (1 + HOST_RATE_ERR)).astype(np.int64)


def gps_to_host(g):
    return np.round((np.asarray(g, np.int64) - GPS0_NS) / (1 + HOST_RATE_ERR)).astype(np.int64)


def _header(t_ns, t_host, t_dev, seq, sync, sigma=0.0):
    h = rigsync.header_t()
    h.t_ns, h.t_host_ns, h.t_dev, h.seq, h.sync, h.t_sigma_ns = int(t_ns), int(t_host), int(t_dev), int(seq), \
        int(sync), float(sigma)
    return h


def truth_pose(t_s):
    """Circle of radius 5 m at 0.2 rad/s, yaw along the track: (p, v, yaw)."""
    w = 0.2
    p = np.array([5 * math.cos(w * t_s), 5 * math.sin(w * t_s), 1.0])
    v = np.array([-5 * w * math.sin(w * t_s), 5 * w * math.cos(w * t_s), 0.0])
    return p, v, w * t_s + math.pi / 2


def quat_yaw(yaw):
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def make_rig_log(path, duration_s=30.0, seed=1, lock_after_s=3.0, pps=True, image_hz=2.0, pose_noise_m=0.05,
                 imu=True, gps_wander_ns=30.0, imu_flip=None, ins_steps=None, truth_channel=True,
                 pose_prestart_s=0.0, imu_wobble=None, imu_stall=None, busy=()):
    """Writes a log; returns a dict of truth (true GPS instants of the IMU samples, ...).
    imu_flip=[(i, bit), ...]: one bit of IMU sample i's t_dev flipped in the log (the online times as the service
    had them before the flip). imu_stall=(i, ns): the host stalls for ns at IMU sample i. imu_wobble=(ppm,
    period_s): the IMU crystal's rate swings by ppm around its mean. truth_channel: write TRUTH (pose_t;
    "truth_t": as the simulated rig does). pose_prestart_s: POSE before that holds the filter's pre-start state
    (position 0, covariance 4e18 m^2). ins_steps=[(i, ticks), ...]: the INS validity counter steps by ticks at
    telegram i; then the INS arrives with jitter and its online times come from the C online fit (which resets
    on a step). busy=[(t0_s, t1_s, ns), ...]: spells of host load that lift the IMU's and the INS's delivery floor,
    smoothly up to ns and back (the simulated rig's floors rise by tens of us for seconds at a time)."""
    rng = np.random.default_rng(seed)

    def lift(t_host):
        out = np.zeros(len(t_host), np.int64)
        for t0, t1, ns in busy:
            u = (t_host - h_start - t0 * 1e9) / ((t1 - t0) * 1e9)
            out += np.round(np.where((u > 0) & (u < 1), np.sin(np.pi * np.clip(u, 0, 1)) * ns, 0)).astype(np.int64)
        return out
    events = []          # (arrival host ns, channel, bytes)
    h_start = 5_000_000_000
    lock_host = h_start + int(lock_after_s * 1e9)
    truth = {}

    # IMU at 200 Hz on its own crystal, through the C online fit like the service
    n_imu = int(duration_s * 200) if imu else 0
    k = np.arange(n_imu, dtype=np.int64)
    true_host = h_start + np.round(k * IMU_TICK_NS * (1 + IMU_SKEW)).astype(np.int64)
    if imu_wobble is not None:          # (ppm, period s): the crystal's rate swings (temperature), sinusoidally
        ppm, period = imu_wobble
        ts = k * IMU_TICK_NS / 1e9
        true_host += np.round(ppm * 1e-6 * period / (2 * np.pi) * (1 - np.cos(2 * np.pi * ts / period)) * 1e9
                              ).astype(np.int64)
    delay = rng.exponential(150_000, n_imu).astype(np.int64)
    burst = rng.random(n_imu) < 0.03
    delay[burst] += rng.integers(2_000_000, 8_000_000, burst.sum())
    arrival = true_host + WIRE_NS + delay + lift(true_host)
    if imu_stall is not None:            # (i, ns): the host stalls at sample i; what came meanwhile arrives at once
        i0, stall = imu_stall
        arrival[i0] = arrival[i0] + stall
    arrival = np.maximum.accumulate(arrival)                       # a late sample delays the next ones
    if n_imu:
        clk = OnlineClock(IMU_TICK_NS)
        env = clk.update(k, arrival)
        clk.close()
        # rs_service_stamp_read: a frame is never stamped after its read's arrival (the model's map, at most that)
        sample_host = np.minimum(env, arrival) - WIRE_NS
        online_gps_err = np.cumsum(rng.normal(0, gps_wander_ns, n_imu)).astype(np.int64)   # online host->GPS wander, ns
        t_ns_online = np.where(sample_host >= lock_host, host_to_gps(sample_host) + online_gps_err, sample_host)
        sync = np.where(sample_host >= lock_host, 1, 0)
        truth["imu_true_ns"] = np.where(sync == 1, host_to_gps(true_host), true_host)
        truth["imu_online_ns"] = t_ns_online
        truth["imu_sync"] = sync
        t_dev_log = k.copy()
        for i_flip, bit in imu_flip or ():
            t_dev_log[i_flip] ^= 1 << bit
        for i in range(n_imu):
            m = rigsync.imu_t()
            m.header = _header(t_ns_online[i], arrival[i], t_dev_log[i], i, sync[i], 50_000)
            t_s = (true_host[i] - h_start) / 1e9
            m.gyro_rad_s = [0.001, -0.002, 0.2]
            m.accel_m_s2 = [0.0, 1.0, 9.80665]
            m.dtheta_rad = [x * 0.005 for x in m.gyro_rad_s]
            m.dvel_m_s = [x * 0.005 for x in m.accel_m_s2]
            m.temperature_c = 25.0 + 0.01 * t_s
            m.aux_voltage_v = 5.0
            m.counter = int(k[i] & 0xFFFF)
            events.append((int(arrival[i]), "IMU", m.encode()))

    # PPS edges at every GPS second after lock, kernel-stamped with 200 ns jitter
    if pps:
        g_first = (host_to_gps(h_start) // 1_000_000_000 + 1)
        g_last = host_to_gps(h_start + int(duration_s * 1e9)) // 1_000_000_000
        for s, gs in enumerate(range(int(g_first), int(g_last) + 1)):
            edge = int(gps_to_host(gs * 1_000_000_000)) + int(rng.normal(0, 200))
            m = rigsync.pps_t()
            locked = edge >= lock_host
            m.header = _header(gs * 1_000_000_000 if locked else edge, edge, gs, s, 1 if locked else 0)
            m.edge_host_ns, m.gps_s, m.leap_s = edge, gs, 18
            m.state = 1 if locked else 0
            m.source = "fifo:test"
            events.append((edge + 50_000, "PPS", m.encode()))

    # TRUTH and POSE at 100 Hz, INS at 10 Hz, FIX/IMAGE/TRIGGER at image_hz, HEALTH at 1 Hz
    def gps_at(h):
        return int(host_to_gps(h))

    ins_online = None
    if ins_steps is not None:
        r2 = np.random.default_rng(seed + 1000)
        hs = np.arange(h_start, h_start + int(duration_s * 1e9), 100_000_000, dtype=np.int64)
        dev = np.round((hs - h_start) * (1 - 25e-6) / 100_000).astype(np.int64)
        for i0, ticks in ins_steps:
            dev[i0:] += ticks
        arr = hs + 3_000_000 + r2.exponential(300_000, len(hs)).astype(np.int64) + lift(hs)
        clk = OnlineClock(100_000)
        h_on = clk.update(dev, arr) - 3_000_000
        clk.close()
        sy = (h_on >= lock_host).astype(np.int64)
        ins_online = (np.where(sy == 1, host_to_gps(h_on), h_on), arr, dev, sy)
        truth["ins_true_ns"] = np.where(sy == 1, host_to_gps(hs), hs)
        truth["ins_online_ns"] = ins_online[0]
        truth["ins_sync"] = sy
    for i, h in enumerate(range(h_start, h_start + int(duration_s * 1e9), 10_000_000)):
        t_s = (h - h_start) / 1e9
        p, v, yaw = truth_pose(t_s)
        tr = rigsync.truth_t() if truth_channel == "truth_t" else rigsync.pose_t()
        tr.header = _header(gps_at(h), h, 0, i, 1)
        tr.p_m, tr.v_m_s, tr.q_site_from_body = p.tolist(), v.tolist(), quat_yaw(yaw)
        if truth_channel:
            events.append((h + 1000, "TRUTH", tr.encode()))
        po = rigsync.pose_t()
        po.header = _header(gps_at(h), h + 2_000_000, 0, i, 1)
        po.p_m = (p + rng.normal(0, pose_noise_m, 3)).tolist()
        po.v_m_s = v.tolist()
        po.q_site_from_body = quat_yaw(yaw + rng.normal(0, 0.01))
        po.cov_p_m2 = (np.eye(3) * pose_noise_m ** 2).ravel().tolist()
        if t_s < pose_prestart_s:
            po.p_m, po.cov_p_m2 = [0.0, 0.0, 0.0], (np.eye(3) * 4e18).ravel().tolist()
        po.reliable = True
        events.append((h + 2_000_000, "POSE", po.encode()))
        if i % 10 == 0:
            ins = rigsync.ins_t()
            ins.header = _header(gps_at(h), h + 3_000_000, (h - h_start) // 100_000, i // 10, 1)
            if ins_online is not None:
                j = i // 10
                ins.header = _header(ins_online[0][j], ins_online[1][j], ins_online[2][j], j, ins_online[3][j])
            ins.p_local_enu_m = (p + rng.normal(0, 0.01, 3)).tolist()
            ins.has_local = 1
            ins.q_nav_from_body = quat_yaw(yaw)
            ins.v_enu_m_s = v.tolist()
            ins.heading_deg = (90 - math.degrees(yaw)) % 360
            ins.navigation = True
            ins.blocks = ["attitude", "position"]
            ins.nblocks = 2
            events.append((int(ins.header.t_host_ns), "INS", ins.encode()))
        if i % 100 == 0:
            hm = rigsync.health_t()
            hm.header = _header(gps_at(h), h, 0, i // 100, 1)
            hm.service, hm.channel, hm.device = "rigsync-dmu11", "IMU", "/dev/ttyIMU"
            hm.connected, hm.samples, hm.dropped = True, i * 2, 0
            hm.status = "ok"
            events.append((h + 500, "HEALTH", hm.encode()))
    if image_hz > 0:
        step = int(1e9 / image_hz)
        for j, h in enumerate(range(h_start + step, h_start + int(duration_s * 1e9), step)):
            t_s = (h - h_start) / 1e9
            p, v, yaw = truth_pose(t_s)
            tg = rigsync.trigger_t()
            tg.header = _header(gps_at(h), h + 100_000, j * 1000, j, 1)
            tg.trigger_seq, tg.rate_hz = j, image_hz
            events.append((h + 100_000, "TRIGGER", tg.encode()))
            im = rigsync.image_t()
            im.header = _header(gps_at(h), h + 30_000_000, j * 777, j, 1)
            im.width, im.height, im.stride, im.pixel_format, im.encoding = 64, 48, 64, "Mono8", 0
            img = (np.add.outer(np.arange(48), np.arange(64)) * 2 + j).astype(np.uint8)
            im.data = img.tobytes()
            im.size = len(im.data)
            im.trigger_seq = j
            events.append((h + 30_000_000, "IMAGE", im.encode()))
            fx = rigsync.camera_fix_t()
            fx.header = _header(gps_at(h), h + 60_000_000, 0, j, 1)
            fx.p_body_m = (p + rng.normal(0, 0.03, 3)).tolist()
            fx.has_attitude = 1
            fx.q_site_from_body = quat_yaw(yaw)
            fx.tag_ids = [1, 2, 3][: 1 + j % 3]
            fx.ntags = len(fx.tag_ids)
            events.append((h + 60_000_000, "FIX", fx.encode()))
    write_events(path, events)
    truth["counts"] = {}
    for _, ch, _ in events:
        truth["counts"][ch] = truth["counts"].get(ch, 0) + 1
    return truth


def event_offsets(path):
    """Byte offset and size of every event, by walking the documented format (for corruption tests)."""
    import struct
    out = []
    with open(path, "rb") as f:
        b = f.read()
    pos = 0
    while pos + 28 <= len(b):
        sync, num, ts, cl, dl = struct.unpack(">IqqiI", b[pos:pos + 28])
        assert sync == 0xEDA1DA01
        size = 28 + cl + dl
        out.append((pos, size, b[pos + 28:pos + 28 + cl].decode()))
        pos += size
    return out


def imu_columns(t_host_ns, gyro, accel, t_ns=None, sync=0, dt_s=0.005):
    """Column dict for write_fast_log of imu_t samples (t_dev = sample index)."""
    n = len(t_host_ns)
    return {("header", "t_ns"): t_host_ns if t_ns is None else t_ns, ("header", "t_host_ns"): t_host_ns,
            ("header", "t_dev"): np.arange(n), ("header", "seq"): np.arange(n), ("header", "sync"): sync,
            "gyro_rad_s": gyro, "accel_m_s2": accel, "dtheta_rad": gyro * dt_s, "dvel_m_s": accel * dt_s,
            "temperature_c": 25.0, "counter": np.arange(n) & 0xFFFF}
