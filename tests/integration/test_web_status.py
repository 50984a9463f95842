"""The status page (rigsync-web) in a real headless browser: it loads, its values follow the running rig, a stopped
sensor turns red within 2 s. The rig: the real rigsync-dmu11 on its simulator, lcm-logger recording into a folder,
and PPS, POSE, CAMERA and TAGS published on the bus by the test."""
import os
import re
import shutil
import subprocess
import threading
import time

import lcm
import pytest

import rigsync
from rigsync import paths
from rigsync.web.state import RigState, png_gray
from rigtest import REPO, lcm_url, python_module, start, stop, wait_path

URL = lcm_url(7796)
RED = "rgb(210, 30, 30)"
STATE_JS = """const td = document.querySelector('tr[data-service="rigsync-dmu11"] td[data-col="state"]');
if (!td) return null;
const tr = td.parentElement;
return [td.textContent, td.className, getComputedStyle(td).backgroundColor,
        tr.querySelector('td[data-col="samples"]').textContent, tr.querySelector('td[data-col="rate"]').textContent];"""


def browser():
    """A headless chromium under selenium; installs them (tools/setup/deps-browser.sh) when missing."""
    def ready():
        try:
            import selenium  # noqa: F401
        except ImportError:
            return False
        return shutil.which("chromium") and shutil.which("chromedriver")
    if not ready():
        r = subprocess.run(["bash", os.path.join(REPO, "tools", "setup", "deps-browser.sh")], capture_output=True,
                           text=True, timeout=900)
        if r.returncode != 0 or not ready():
            pytest.skip(f"no headless browser: tools/setup/deps-browser.sh failed: {r.stderr[-500:]}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1200,1000", "--no-proxy-server"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)


class FakeRig:
    """Publishes what the services not run here would: PPS (LOCKED, 1 Hz), POSE (10 Hz, moving east), CAMERA
    (a 640x480 Mono8 frame with a bright square, 2 Hz) and TAGS (that square as tag 7, for the same frame)."""

    def __init__(self, url):
        self.lc = lcm.LCM(url)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def header(self, seq, sync=1):
        h = rigsync.header_t()
        h.t_ns = time.time_ns()
        h.t_host_ns = time.monotonic_ns()
        h.seq, h.sync, h.t_sigma_ns = seq, sync, 120.0
        return h

    def run(self):
        i = 0
        while not self.stop.is_set():
            if i % 10 == 0:
                p = rigsync.pps_t()
                p.header = self.header(i // 10)
                p.gps_s = 1_400_000_000 + i // 10
                p.state, p.sigma_ns, p.source = 1, 85.0, "fifo:test"
                self.lc.publish("PPS", p.encode())
            q = rigsync.pose_t()
            q.header = self.header(i)
            q.p_m = [0.1 * i, 2.0, 0.5]
            q.q_site_from_body = [1.0, 0.0, 0.0, 0.0]
            q.reliable, q.horiz_err_2sigma_m, q.aiding, q.since_fix_s = True, 0.012, 1, 0.3
            self.lc.publish("POSE", q.encode())
            if i % 5 == 0:
                seq = i // 5
                img = rigsync.image_t()
                img.header = self.header(seq)
                img.width, img.height, img.stride, img.pixel_format = 640, 480, 640, "Mono8"
                x0 = 100 + 10 * (seq % 20)
                lit = b"\x28" * x0 + b"\xff" * 160 + b"\x28" * (640 - x0 - 160)
                img.data = b"\x28" * 640 * 120 + lit * 160 + b"\x28" * 640 * 200
                img.size = len(img.data)
                img.trigger_seq = -1
                self.lc.publish("CAMERA", img.encode())
                t = rigsync.tag_detections_t()
                t.header, t.image_seq, t.family = img.header, seq, "tag36h11"
                d = rigsync.tag_detection_t()
                d.id = 7
                d.corners_px = [[x0, 280], [x0 + 160, 280], [x0 + 160, 120], [x0, 120]]
                d.center_px = [x0 + 80, 200]
                d.q_cam_from_tag = [1, 0, 0, 0]
                t.detections, t.ndetections = [d], 1
                self.lc.publish("TAGS", t.encode())
            i += 1
            self.stop.wait(0.1)


def test_status_page_follows_the_rig_and_a_stopped_sensor_turns_red_within_2s(tmp_path):
    drv = browser()
    logs = tmp_path / "logs"
    logs.mkdir()
    link = str(tmp_path / "dmu11")
    procs = []
    fake = FakeRig(URL)
    try:
        sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--duration", "60"),
                    log=str(tmp_path / "sim.log"))
        procs.append(sim)
        assert wait_path(link)
        svc = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", URL], log=str(tmp_path / "dmu11.log"),
                    preload_shim=True)
        procs.append(svc)
        procs.append(start([paths.lcm_logger(), "--quiet", f"--lcm-url={URL}", str(logs / "rig-test.lcm")],
                           log=str(tmp_path / "logger.log")))
        web_log = tmp_path / "web.log"
        web = start(python_module("rigsync.cli", "web", "--port", "0", "--lcm", URL, "--log-dir", str(logs),
                                  "--recv-buf", "4194304"), log=str(web_log))
        procs.append(web)
        fake.thread.start()
        port = None
        end = time.time() + 20
        while port is None and time.time() < end and web.poll() is None:
            m = re.search(r"http://127\.0\.0\.1:(\d+)/", web_log.read_text())
            port = m and int(m.group(1))
            time.sleep(0.1)
        assert port, web_log.read_text()

        drv.get(f"http://127.0.0.1:{port}/")
        assert drv.title == "rigsync"

        def wait(pred, timeout, what):
            end = time.time() + timeout
            while time.time() < end:
                v = pred()
                if v:
                    return v
                time.sleep(0.05)
            raise AssertionError(f"{what}: not within {timeout} s\n{drv.page_source[:3000]}")

        text = lambda i: drv.find_element("id", i).text  # noqa: E731
        cls = lambda i: drv.find_element("id", i).get_attribute("class")  # noqa: E731
        first = wait(lambda: (s := drv.execute_script(STATE_JS)) and s[0] == "OK" and float(s[4]) > 100 and s,
                     15, "rigsync-dmu11 OK at its rate")
        assert first[1] == "ok" and first[2] != RED
        wait(lambda: text("pps-state") == "LOCKED" and cls("pps-state") == "ok", 5, "PPS LOCKED")
        assert text("pps-sigma") == "85"
        wait(lambda: text("pose-reliable") == "reliable" and cls("pose-reliable") == "ok", 5, "pose reliable")
        wait(lambda: text("rec-state") == "RECORDING" and cls("rec-state") == "ok", 5, "recording")
        assert re.fullmatch(r"\d+\.\d\d GB \(\d+(\.\d)? %\)", text("disk-left")), text("disk-left")
        # the thumbnail is the frame decimated to 320 px, with the tag's outline drawn where the square is
        wait(lambda: drv.execute_script("const i = document.getElementById('frame'); return i.complete && "
                                        "i.naturalWidth === 320 && i.naturalHeight === 240"), 5, "thumbnail")
        pts = wait(lambda: drv.execute_script("const p = document.querySelector('#tags polygon[data-tag=\"7\"]');"
                                              "return p && p.getAttribute('points');"), 5, "tag 7 drawn")
        xs = [float(xy.split(",")[0]) for xy in pts.split()]
        ys = [float(xy.split(",")[1]) for xy in pts.split()]
        assert max(xs) - min(xs) == 80 and (min(ys), max(ys)) == (60, 140), pts

        # values change as the rig runs: samples count up, the pose moves, the frame changes
        pose0, frame0 = text("pose-p"), drv.find_element("id", "frame").get_attribute("src")
        s0 = int(drv.execute_script(STATE_JS)[3])
        time.sleep(1.5)
        s1 = int(drv.execute_script(STATE_JS)[3])
        assert s1 - s0 >= 100, (s0, s1)  # 200 Hz: HEALTH at 1 Hz counts at least one more second
        assert text("pose-p") != pose0
        assert drv.find_element("id", "frame").get_attribute("src") != frame0

        # the sensor stops without a last word (its service killed: no final HEALTH, nothing on IMU): its state
        # turns red within 2 s, judged by the page's server from the silence alone
        t0 = time.monotonic()
        svc.kill()
        svc.wait()
        red = wait(lambda: (s := drv.execute_script(STATE_JS)) and s[1] == "bad" and s[2] == RED and s, 5,
                   "dmu11 red after its sensor stopped")
        dt = time.monotonic() - t0
        print(f"stopped sensor red after {dt:.2f} s: {red[0]}")
        assert red[0] == "NO DATA", red
        assert dt < 2.0, f"red only after {dt:.2f} s"
        assert text("banner") == "ATTENTION" and cls("banner") == "bad"
    finally:
        fake.stop.set()
        drv.quit()
        for p in reversed(procs):
            stop(p)


def test_status_page_is_read_only_and_survives_garbage(tmp_path):
    """Only GET: other methods are refused; any bytes on any channel are counted, never fatal."""
    st = RigState({n: getattr(rigsync, n) for n in rigsync.LCM_TYPE_NAMES}, str(tmp_path))
    h = rigsync.health_t()
    h.header = rigsync.header_t()
    h.service, h.channel, h.status, h.connected = "rigsync-x", "X", "ok", True
    good = h.encode()
    st.on_message("HEALTH", good, now=100.0)
    for cut in range(len(good)):
        st.on_message("HEALTH", good[:cut], now=100.0)
    st.on_message("HEALTH", good[:8] + b"\xff" * 64, now=100.0)
    snap = st.snapshot(now=100.5)
    assert snap["malformed"] >= len(good) - 60 and [s["state"] for s in snap["services"]] == ["OK"]
    assert st.snapshot(now=103.5)["services"][0]["state"] == "STOPPED"
    # a data channel is judged against the rate it had: 200 Hz silent for 0.6 s is NO DATA, 0.4 s is not
    for k in range(200):
        st.on_message("X", good, now=200.0 + k / 200)
    h.connected = True
    st.on_message("HEALTH", h.encode(), now=201.0)
    assert st.snapshot(now=201.0 + 0.4)["services"][0]["state"] == "OK"
    assert st.snapshot(now=201.0 + 0.6)["services"][0]["state"] == "NO DATA"
    h.connected, h.status = False, "device not connected"
    st.on_message("HEALTH", h.encode(), now=201.0)
    assert st.snapshot(now=201.2)["services"][0]["state"] == "DISCONNECTED"
    # the recorder's own word (the disk guard) wins over a folder whose newest log looks fresh
    (tmp_path / "rig-20261223-000000.lcm.00").write_bytes(b"x")
    h.service, h.status, h.connected = "rigsync-recorder", "disk guard: recording stopped, 9 MB free < 10 MB", False
    st.on_message("HEALTH", h.encode(), now=202.0)
    rec = st.snapshot(now=202.1)["recording"]
    assert rec["state"] == "STOPPED" and not rec["ok"] and "disk guard" in rec["why"], rec
    # the thumbnail encoder writes a PNG that names its size
    png = png_gray(3, 2, [b"\x00\x80\xff", b"\xff\x80\x00"])
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[16:24] == (3).to_bytes(4, "big") + (2).to_bytes(4, "big")
    web = start(python_module("rigsync.cli", "web", "--port", "0", "--lcm", "memq://", "--log-dir", str(tmp_path)),
                log=str(tmp_path / "web.log"))
    try:
        end = time.time() + 20
        port = None
        while port is None and time.time() < end:
            m = re.search(r":(\d+)/ \(LCM", (tmp_path / "web.log").read_text())
            port = m and int(m.group(1))
            time.sleep(0.1)
        assert port
        import http.client
        for method in ("POST", "PUT", "DELETE"):
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            c.request(method, "/state.json", body=b"x")
            assert c.getresponse().status == 501, method
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        c.request("GET", "/state.json")
        r = c.getresponse()
        assert r.status == 200 and b'"recording"' in r.read()
    finally:
        assert stop(web) == 0
