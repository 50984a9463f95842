"""Integration: rendered frames on CAMERA (udpm loopback) -> rigsync-tags -> TAGS and FIX with the frame's time."""
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "tools"))
import lcm  # noqa: E402

import rigsync  # noqa: E402
from rigsync.procs import stop_process  # noqa: E402
from rigsync.sim import tagscene as ts  # noqa: E402

TAGS = os.path.join(os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build")), "bin", "rigsync-tags")
PORT = 7740
URL = f"udpm://239.255.76.67:{PORT}?ttl=0"
SUB_URL = URL + "&recv_buf_size=4194304"
T0_NS = 1_700_000_000_000_000_000
WAIT_S = 60.0    # deadlines for a broken service; a loaded machine is slow, and the waits end on the event


class Bus:
    """Publishes CAMERA frames and collects TAGS, FIX and HEALTH from rigsync-tags."""

    def __init__(self, url=None):
        self.lc = lcm.LCM(url or SUB_URL)
        self.tags, self.fixes, self.health = [], [], []
        self.cv = threading.Condition()
        self.lc.subscribe("TAGS", lambda c, d: self._add(self.tags, rigsync.tag_detections_t.decode(d)))
        self.lc.subscribe("FIX", lambda c, d: self._add(self.fixes, rigsync.camera_fix_t.decode(d)))
        self.lc.subscribe("HEALTH", self._on_health)
        self.stop = False
        self.th = threading.Thread(target=self._loop, daemon=True)
        self.th.start()

    def _add(self, lst, m):
        with self.cv:
            lst.append(m)
            self.cv.notify_all()

    def _on_health(self, c, d):
        m = rigsync.health_t.decode(d)
        if m.service == "rigsync-tags":
            self._add(self.health, m)

    def _loop(self):
        while not self.stop:
            self.lc.handle_timeout(50)

    def wait(self, pred, timeout):
        end = time.time() + timeout
        with self.cv:
            while not pred():
                left = end - time.time()
                if left <= 0:
                    return False
                self.cv.wait(left)
        return True

    def publish_frame(self, img, seq, t_ns, encoding="raw", stride=None, size_lie=False):
        m = rigsync.image_t()
        m.header = rigsync.header_t()
        m.header.t_ns = t_ns
        m.header.t_host_ns = time.monotonic_ns()
        m.header.t_dev = seq * 1000
        m.header.seq = seq
        m.header.sync = rigsync.header_t.SYNC_LOCKED
        m.height, m.width = img.shape
        stride = stride or m.width
        buf = np.zeros((m.height, stride), np.uint8)
        buf[:, :m.width] = img
        m.stride = stride
        m.pixel_format = "Mono8"
        m.encoding = rigsync.image_t.ENCODING_RAW
        m.frame_id = seq
        m.exposure_us = 2000.0
        m.gain_db = 0.0
        m.trigger_seq = seq
        data = buf.tobytes()
        if size_lie:
            data = data[: len(data) // 2]
        m.data = data
        m.size = len(data)
        self.lc.publish("CAMERA", m.encode())

    def publish_pose(self, t_ns, R_site_from_body, sigma_att_rad):
        m = rigsync.pose_t()
        m.header = rigsync.header_t()
        m.header.t_ns = t_ns
        m.header.t_host_ns = time.monotonic_ns()
        m.header.sync = rigsync.header_t.SYNC_LOCKED
        m.q_site_from_body = [float(x) for x in ts.rot_to_quat(R_site_from_body)]
        m.cov_att_rad2 = [float(x) for x in (np.eye(3) * sigma_att_rad ** 2).ravel()]
        m.cov_p_m2 = [float(x) for x in (np.eye(3) * 0.01).ravel()]
        m.cov_v_m2_s2 = [float(x) for x in (np.eye(3) * 0.01).ravel()]
        m.reliable = True
        self.lc.publish("POSE", m.encode())

    def extra(self, name):
        """The newest HEALTH's service-specific counter (None if it has none of that name)."""
        h = self.health[-1]
        return dict(zip(h.extra_names, h.extra_values)).get(name)

    def close(self):
        self.stop = True
        self.th.join(2)


@pytest.fixture(scope="module")
def service():
    if not os.path.exists(TAGS):
        pytest.fail(f"{TAGS} not built: run `make build`")
    cam = ts.Camera(width=1226, height=1028, fx=1200.0, fy=1200.0, cx=613.0, cy=514.0)   # 2x2-binned Manta
    scene = ts.wall_scene(2, 2, camera=cam)
    scene.camera.pixel_noise_px = 0.15
    tmp = tempfile.TemporaryDirectory(prefix="tags-svc-")
    rig = os.path.join(tmp.name, "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    bus = Bus()
    log = open(os.path.join(tmp.name, "tags.log"), "w")
    p = subprocess.Popen([TAGS, "--rig", rig, "--lcm", SUB_URL, "--threads", "2"], stdout=log, stderr=subprocess.STDOUT)
    try:
        assert bus.wait(lambda: bus.health, WAIT_S), "no HEALTH from rigsync-tags"
        yield dict(proc=p, bus=bus, scene=scene, tmp=tmp)
    finally:
        stop_process(p, timeout=10)
        bus.close()
        log.close()
        tmp.cleanup()


def walk(scene, n, rng):
    """Camera poses walking toward the wall (5 m to 2 m), looking at it, with a little sway."""
    centre = np.mean([t.p_site_m for t in scene.tags], axis=0)
    poses = []
    for i in range(n):
        d = 5.0 - 3.0 * i / max(1, n - 1)
        p = centre + np.array([0.4 * np.sin(i), -d, 0.1 * np.cos(i)])
        R = ts.look_at(p, centre + rng.normal(0, 0.03, 3))
        poses.append((R, p))
    return poses


def test_tags_service_fixes_keep_the_frame_time_and_match_the_trajectory(service):
    bus, scene = service["bus"], service["scene"]
    rng = np.random.default_rng(21)
    poses = walk(scene, 5, rng)
    for i, (R, p) in enumerate(poses):
        img = ts.render(scene.camera, R, p, scene.tags, rng, noise_sigma=6.0, blur_sigma=1.0)
        t_ns = T0_NS + i * 66_666_667
        n_tags = len(bus.tags)
        bus.publish_frame(img, seq=100 + i, t_ns=t_ns, stride=1232)
        assert bus.wait(lambda: len(bus.tags) > n_tags, WAIT_S), f"no TAGS for frame {i}"
        td = bus.tags[-1]
        assert td.header.t_ns == t_ns and td.image_seq == 100 + i
        assert td.header.sync == rigsync.header_t.SYNC_LOCKED
        assert td.family == "tag36h11" and td.detect_ms > 0
        assert sorted(d.id for d in td.detections) == [0, 1, 2, 3]
        for d in td.detections:
            assert d.has_pose and d.p_tag_in_cam_m[2] > 1.0
        assert bus.wait(lambda: any(f.header.t_ns == t_ns for f in bus.fixes), WAIT_S), f"no FIX for frame {i}"
        fx = [f for f in bus.fixes if f.header.t_ns == t_ns][0]
        p_b, R_sb = ts.body_truth(scene, R, p)
        err = np.linalg.norm(np.array(fx.p_body_m) - p_b)
        P = np.array(fx.cov_p_m2).reshape(3, 3)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        e = np.array(fx.p_body_m) - p_b
        assert err < 0.15 and e @ np.linalg.solve(P, e) < 16.27, (i, err, np.sqrt(np.diag(P)))
        assert fx.has_attitude == 1 and sorted(fx.tag_ids) == [0, 1, 2, 3] and fx.ntags == 4
        q = np.array(fx.q_site_from_body)
        assert abs(np.linalg.norm(q) - 1) < 1e-9
        dR = ts.quat_to_rot(q).T @ R_sb
        assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 1.0
        assert fx.reproj_rms_px < 1.0
    seqs = [f.header.seq for f in bus.fixes]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_tags_service_skips_frames_rather_than_queueing(service):
    bus, scene = service["bus"], service["scene"]
    rng = np.random.default_rng(22)
    R, p = walk(scene, 3, rng)[1]
    img = ts.render(scene.camera, R, p, scene.tags, rng, noise_sigma=6.0, blur_sigma=1.0)
    n0 = len(bus.tags)
    skipped0 = bus.tags[-1].skipped_frames if bus.tags else 0
    h0 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h0, WAIT_S)
    lost0 = bus.health[-1].dropped
    burst = 12
    t_first = T0_NS + 10_000_000_000
    for i in range(burst):                 # 200 Hz: far faster than detection
        bus.publish_frame(img, seq=105 + i, t_ns=t_first + i * 5_000_000)   # seq goes on from the walk
        time.sleep(0.005)
    last_t = t_first + (burst - 1) * 5_000_000
    assert bus.wait(lambda: any(t.header.t_ns == last_t for t in bus.tags[n0:]), WAIT_S), \
        "the newest frame of the burst was never processed"
    # the newest frame was processed, so every frame of the burst is processed, skipped or lost by now:
    # the next HEALTH has the settled counts
    got = bus.tags[n0:]
    skipped = got[-1].skipped_frames - skipped0
    h1 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h1, WAIT_S)
    lost = bus.health[-1].dropped - lost0          # frames the bus lost (seq gaps), not rigsync-tags
    assert len(got) < burst, "every frame processed: no load, or a queue"
    assert skipped >= 1 and len(got) + skipped + lost == burst, (len(got), skipped, lost)
    assert lost <= burst - 2       # the bus may lose frames on a loaded box; it still delivers some
    ts_got = [t.header.t_ns for t in got]
    assert ts_got == sorted(ts_got)        # in order, each with its own frame's time
    assert all((t - t_first) % 5_000_000 == 0 for t in ts_got)
    assert bus.health[-1].skipped >= skipped


def test_tags_service_rejects_a_frame_of_another_size_than_the_rigs_camera(service):
    bus, scene = service["bus"], service["scene"]
    # the same scene through a 640 x 480 camera: tags a detector would find, intrinsics that do not hold
    small = ts.Camera(width=640, height=480, fx=620.0, fy=620.0, cx=320.0, cy=240.0)
    rng = np.random.default_rng(23)
    R, p = walk(scene, 3, rng)[2]
    img = ts.render(small, R, p, scene.tags, rng, noise_sigma=4.0, blur_sigma=0.8)
    h0 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h0, WAIT_S)
    errors0, wrong0 = bus.health[-1].errors, bus.extra("wrong_size")
    assert wrong0 is not None, "HEALTH has no wrong_size counter"
    t_ns = T0_NS + 20_000_000_000
    bus.publish_frame(img, seq=6000, t_ns=t_ns)
    assert bus.wait(lambda: bus.extra("wrong_size") == wrong0 + 1, WAIT_S), "the 640x480 frame was not counted"
    assert bus.health[-1].errors == errors0 + 1
    assert "640x480" in bus.health[-1].status and "1226x1028" in bus.health[-1].status, bus.health[-1].status
    h1 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h1, WAIT_S)
    assert not any(t.header.t_ns == t_ns for t in bus.tags), "detections published from a frame of the wrong size"
    assert not any(f.header.t_ns == t_ns for f in bus.fixes), "a fix from a frame of the wrong size"
    # and the service goes on with frames of the right size
    R, p = walk(scene, 3, rng)[1]
    img = ts.render(scene.camera, R, p, scene.tags, rng, noise_sigma=6.0, blur_sigma=1.0)
    bus.publish_frame(img, seq=6001, t_ns=t_ns + 66_666_667)
    assert bus.wait(lambda: any(f.header.t_ns == t_ns + 66_666_667 for f in bus.fixes), WAIT_S)


def test_tags_service_counts_bad_frames_and_stops_cleanly(service):
    bus, proc = service["bus"], service["proc"]
    h0 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h0, WAIT_S)
    errors0 = bus.health[-1].errors
    bus.publish_frame(np.zeros((64, 64), np.uint8), seq=5000, t_ns=T0_NS + 99, size_lie=True)
    assert bus.wait(lambda: bus.health[-1].errors != errors0, WAIT_S), "the bad frame was not counted"
    h1 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h1, WAIT_S)    # and counted once
    assert bus.health[-1].errors == errors0 + 1
    assert "stride" in bus.health[-1].status or "data" in bus.health[-1].status
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    assert proc.wait(10) == 0


LONE_URL = f"udpm://239.255.76.67:{PORT + 1}?ttl=0&recv_buf_size=4194304"


@pytest.fixture(scope="module")
def lone_service():
    """rigsync-tags with a map of one tag (0.16 m), on its own port."""
    if not os.path.exists(TAGS):
        pytest.fail(f"{TAGS} not built: run `make build`")
    cam = ts.Camera(width=1226, height=1028, fx=1200.0, fy=1200.0, cx=613.0, cy=514.0)
    scene = ts.wall_scene(1, 1, camera=cam)
    scene.camera.pixel_noise_px = 0.15
    tmp = tempfile.TemporaryDirectory(prefix="tags-lone-")
    rig = os.path.join(tmp.name, "rig.yaml")
    with open(rig, "w") as f:
        f.write(ts.rig_yaml(scene))
    bus = Bus(LONE_URL)
    log = open(os.path.join(tmp.name, "tags.log"), "w")
    p = subprocess.Popen([TAGS, "--rig", rig, "--lcm", LONE_URL, "--threads", "2"], stdout=log,
                         stderr=subprocess.STDOUT)
    try:
        assert bus.wait(lambda: bus.health, WAIT_S), "no HEALTH from rigsync-tags"
        yield dict(proc=p, bus=bus, scene=scene)
    finally:
        stop_process(p, timeout=10)
        bus.close()
        log.close()
        tmp.cleanup()


def _att_err_deg(q, R_true):
    dR = ts.quat_to_rot(q).T @ R_true
    return float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))


def test_tags_service_predicted_attitude_chooses_a_small_lone_tags_pose(lone_service):
    """A lone tag of 20-45 px fits two poses (the planar flip): without a prediction the fix's covariance covers
    both (metres, tens of degrees); with the fused POSE's attitude at the frame's instant the nearer one is
    chosen and its own covariance stated, and that covariance still covers the error."""
    bus, scene = lone_service["bus"], lone_service["scene"]
    rng = np.random.default_rng(24)
    sigma_pred = np.radians(1.0)
    t_ns = T0_NS + 100_000_000_000
    resolved0 = bus.extra("fixes_resolved_by_pose") or 0
    rows = []
    for k, (d, a) in enumerate([(4.5, 20), (4.5, 40), (6.0, 20), (6.0, 40), (8.0, 30)]):
        R, p = ts.view_of_wall(scene, d, a, rng)
        img = ts.render(scene.camera, R, p, scene.tags, rng, noise_sigma=4.0, blur_sigma=0.8)
        p_b, R_sb = ts.body_truth(scene, R, p)
        # first with no POSE near the frame's instant (the last one is 10 s away), then right after a POSE
        got = []
        for with_pose in (False, True):
            t_ns += 10_000_000_000
            if with_pose:
                R_pred = R_sb @ ts.quat_to_rot([np.cos(0.004), np.sin(0.004), 0.0, 0.0])   # 0.46 deg off
                bus.publish_pose(t_ns - 2_000_000, R_pred, sigma_pred)
                time.sleep(0.2)
            bus.publish_frame(img, seq=7000 + 2 * k + with_pose, t_ns=t_ns)
            assert bus.wait(lambda: any(f.header.t_ns == t_ns for f in bus.fixes), WAIT_S), (d, a, with_pose)
            fx = [f for f in bus.fixes if f.header.t_ns == t_ns][0]
            e = np.array(fx.p_body_m) - p_b
            P = np.array(fx.cov_p_m2).reshape(3, 3)
            A = np.array(fx.cov_att_rad2).reshape(3, 3)
            got.append(dict(err_m=float(np.linalg.norm(e)), nees=float(e @ np.linalg.solve(P, e)),
                            sig_p_m=float(np.sqrt(np.diag(P)).max()),
                            sig_att_deg=float(np.degrees(np.sqrt(np.diag(A)).max())),
                            att_err_deg=_att_err_deg(fx.q_site_from_body, R_sb)))
        rows.append((d, a, got))
    print("\n   d    a | no POSE: err_m sig_p_m sig_att_deg | POSE: err_m sig_p_m sig_att_deg att_err_deg nees")
    for d, a, (no, yes) in rows:
        print(f"{d:4.1f} {a:4d} | {no['err_m']:7.3f} {no['sig_p_m']:7.3f} {no['sig_att_deg']:7.1f} | "
              f"{yes['err_m']:7.3f} {yes['sig_p_m']:7.3f} {yes['sig_att_deg']:7.2f} {yes['att_err_deg']:7.2f} "
              f"{yes['nees']:6.2f}")
    for d, a, (no, yes) in rows:
        assert no["sig_att_deg"] > 10, (d, a, no)             # without a prediction: both poses covered
        assert yes["att_err_deg"] < 2.0, (d, a, yes)          # the predicted branch, not the flip
        assert yes["sig_att_deg"] < 0.3 * no["sig_att_deg"] and yes["sig_p_m"] < 0.3 * no["sig_p_m"], (d, a, yes)
        assert yes["sig_att_deg"] < 5.0 and yes["sig_p_m"] < 0.5, (d, a, yes)
        assert yes["nees"] < 16.27, (d, a, yes)                # the chosen branch's covariance covers its error
    h1 = len(bus.health)
    assert bus.wait(lambda: len(bus.health) > h1, WAIT_S)
    assert bus.extra("fixes_resolved_by_pose") == resolved0 + len(rows)
