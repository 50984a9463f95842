"""LCM stays on the box: a "LAN" namespace joined to the box by a veth pair cannot inject PPS/IMU/FIX, hears nothing."""
# Everything runs inside `unshare --net` (a fresh box namespace, and in it a second one for the LAN side), so
# the real network is never touched. The box is set up like a rig on a LAN: its only route is the default one,
# through the veth to the LAN; loopback has no multicast flag of its own (Debian's default).
#
# Phase "open" (the box as it was before systemd/rigsync-lcm-local): the LAN host's PPS edges, labelled with a
# GPS second in 2043, reach rigsync-dmu11 and lock its time base; a box probe published with ttl=1 reaches the
# LAN. This proves the set-up can see an injection and a leak.
# Phase "confined" (systemd/rigsync-lcm-local run as its unit does, with the default /etc/default/rigsync):
# none of the LAN's PPS/IMU/FIX arrive on the box, the service stays FREE on the host base, and nothing of the
# box's bus (the service's IMU and HEALTH, the ttl=1 probe) reaches the LAN, while the box's own bus works.
import datetime
import json
import os
import select
import shutil
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
CONFINE = os.path.join(REPO, "systemd", "rigsync-lcm-local")
DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"   # RS_DEFAULT_LCM, the services' default
LAN_URL = "udpm://239.255.76.67:7667?ttl=1"       # what a LAN host (or a field laptop) would use
MARK = b"LAN-INJECT"
GPS_EPOCH = datetime.datetime(1980, 1, 6)
GPS_2043_S = int((datetime.datetime(2043, 6, 1) - GPS_EPOCH).total_seconds()) + 18
PHASE_S = 9.0


def sh(*cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")
    return r.stdout


# ---- the LAN side: one process in the LAN namespace injects and listens --------------------------------------

def lan_side(seconds):
    import lcm

    import rigsync
    lc = lcm.LCM(LAN_URL)
    seen = {}

    def on_any(channel, data):
        if data.startswith(MARK):
            return
        if channel == "PPS":
            try:
                if rigsync.pps_t.decode(data).source == "lan-attacker":
                    return
            except Exception:  # noqa: BLE001 (anything not ours counts as leaked)
                pass
        seen[channel] = seen.get(channel, 0) + 1

    lc.subscribe(".*", on_any)
    t0 = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1_000_000_000 * 1_000_000_000 + 1_000_000_000
    k = 0
    sent = 0
    end = time.monotonic() + seconds
    next_fast = time.monotonic()
    while time.monotonic() < end:
        now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        if now >= t0 + k * 1_000_000_000 + 5_000_000:
            m = rigsync.pps_t()
            m.header.t_ns = (GPS_2043_S + k) * 1_000_000_000
            m.header.t_host_ns = m.edge_host_ns = t0 + k * 1_000_000_000
            m.header.t_dev = m.gps_s = GPS_2043_S + k
            m.leap_s = 18
            m.state = 1
            m.edges_used = k
            m.source = "lan-attacker"
            lc.publish("PPS", m.encode())
            sent += 1
            k += 1
        if time.monotonic() >= next_fast:
            lc.publish("IMU", MARK + b" imu")
            lc.publish("FIX", MARK + b" fix")
            sent += 2
            next_fast += 0.05
        r, _, _ = select.select([lc.fileno()], [], [], 0.005)
        if r:
            lc.handle()
    print(json.dumps({"sent": sent, "seen": seen}))


# ---- the box side --------------------------------------------------------------------------------------------

class RawCollector:
    def __init__(self, url):
        import lcm
        self.lc = lcm.LCM(url)
        self.msgs = []
        self.lock = threading.Lock()
        self._stop = False
        self.lc.subscribe(".*", self._on)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on(self, channel, data):
        with self.lock:
            self.msgs.append((channel, data))

    def _run(self):
        while not self._stop:
            r, _, _ = select.select([self.lc.fileno()], [], [], 0.05)
            if r:
                self.lc.handle()

    def close(self):
        self._stop = True
        self.thread.join(timeout=2)
        with self.lock:
            return list(self.msgs)


def run_phase(tmp, lan_pid):
    """dmu11 simulator + rigsync-dmu11 on the default URL, a box probe (ttl=1) and a box listener, while the
    LAN side injects; returns what each side saw."""
    import lcm

    import rigsync
    from rigsync import paths
    from rigtest import python_module, start, stop, wait_path
    os.makedirs(tmp, exist_ok=True)
    link = os.path.join(tmp, "dmu11")
    col = RawCollector(DEFAULT_URL)
    probe = lcm.LCM(LAN_URL)
    procs = []
    try:
        sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--duration", str(PHASE_S + 4)),
                    log=os.path.join(tmp, "sim.log"))
        procs.append(sim)
        assert wait_path(link), "simulator did not create its pty link"
        svc = start([paths.service("rigsync-dmu11"), "--port", link], log=os.path.join(tmp, "service.log"),
                    preload_shim=True)
        procs.append(svc)
        lan = subprocess.Popen(["nsenter", f"--net=/proc/{lan_pid}/ns/net", "--", sys.executable, __file__,
                                "--lan", str(PHASE_S)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + PHASE_S
        while time.monotonic() < end:
            probe.publish("BOXPROBE", b"box bus")
            time.sleep(0.05)
        out, err = lan.communicate(timeout=30)
        assert lan.returncode == 0, f"LAN side failed: {err}"
        assert svc.poll() is None, "service died: " + open(os.path.join(tmp, "service.log")).read()
    finally:
        for p in procs:
            stop(p, timeout=3)
        msgs = col.close()
    lan_report = json.loads(out.strip().splitlines()[-1])
    injected = [(c, d) for c, d in msgs if d.startswith(MARK)]
    lan_pps = []
    imu = []
    for c, d in msgs:
        if c == "PPS":
            m = rigsync.pps_t.decode(d)
            if m.source == "lan-attacker":
                lan_pps.append(m)
        elif c == "IMU" and not d.startswith(MARK):
            imu.append(rigsync.imu_t.decode(d))
    return {"injected": len(injected), "lan_pps": len(lan_pps), "imu": imu,
            "probe_on_box": sum(1 for c, _ in msgs if c == "BOXPROBE"),
            "lan_sent": lan_report["sent"], "lan_seen": lan_report["seen"]}


def box_side(tmp):
    """Runs in a fresh network namespace: builds the LAN namespace and the veth, runs both phases."""
    sh("ip", "link", "set", "lo", "up")
    holder = subprocess.Popen(["unshare", "--net", "--", "sleep", "600"])
    try:
        time.sleep(0.2)
        pid = str(holder.pid)
        sh("ip", "link", "add", "lan0", "type", "veth", "peer", "name", "eth0", "netns", pid)
        sh("ip", "addr", "add", "10.77.0.1/24", "dev", "lan0")
        sh("ip", "link", "set", "lan0", "up")
        sh("ip", "route", "add", "default", "via", "10.77.0.2", "dev", "lan0")
        lan = ["nsenter", f"--net=/proc/{pid}/ns/net", "--"]
        sh(*lan, "ip", "link", "set", "lo", "up")
        sh(*lan, "ip", "addr", "add", "10.77.0.2/24", "dev", "eth0")
        sh(*lan, "ip", "link", "set", "eth0", "up")
        sh(*lan, "ip", "route", "add", "default", "via", "10.77.0.1", "dev", "eth0")
        report = {"open": phase_in_child(os.path.join(tmp, "open"), pid)}
        r = subprocess.run([CONFINE, "start"], capture_output=True, text=True,
                           env={"PATH": os.environ["PATH"]})
        report["confine"] = {"rc": r.returncode, "out": r.stdout + r.stderr,
                             "routes": sh("ip", "route", "show", "table", "all")}
        if r.returncode == 0:
            report["confined"] = phase_in_child(os.path.join(tmp, "confined"), pid)
    finally:
        holder.kill()
        holder.wait()
    print(json.dumps(report))


def phase_in_child(tmp, lan_pid):
    """One phase in a process of its own: its LCM sockets (and their group memberships) end with it."""
    r = subprocess.run([sys.executable, __file__, "--phase", tmp, lan_pid], capture_output=True, text=True,
                       timeout=60)
    if r.returncode != 0:
        raise RuntimeError(f"phase {tmp} failed:\n{r.stdout}\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def phase_main(tmp, lan_pid):
    rep = run_phase(tmp, lan_pid)
    imu = rep.pop("imu")
    rep["imu_n"] = len(imu)
    rep["imu_locked_2043"] = sum(1 for m in imu if m.header.sync == 1
                                 and m.header.t_ns > (GPS_2043_S - 86400) * 1_000_000_000)
    rep["imu_free_host"] = sum(1 for m in imu if m.header.sync == 0
                               and abs(m.header.t_ns - m.header.t_host_ns) < 1_000_000_000)
    print(json.dumps(rep))


# ---- the test ------------------------------------------------------------------------------------------------

def test_lan_cannot_inject_into_or_listen_to_the_box_bus(tmp_path):
    import pytest
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} missing (util-linux / iproute2)")
    if subprocess.run(["unshare", "--net", "true"], capture_output=True).returncode != 0:
        pytest.skip("cannot create network namespaces here (needs root or user namespaces)")
    if not os.path.exists(CONFINE):
        pytest.fail(f"{CONFINE} is missing: nothing confines the LCM bus to the box")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([os.path.join(REPO, "tools"), os.path.dirname(HERE),
                                         env.get("PYTHONPATH", "")])
    r = subprocess.run(["unshare", "--net", "--", sys.executable, __file__, "--box", str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, f"box side failed:\n{r.stdout}\n{r.stderr}"
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    print(json.dumps(rep, indent=1))
    op = rep["open"]
    # the set-up can see both directions: unconfined, the LAN's edges lock the service to 2043 and the probe leaks
    assert op["lan_pps"] >= 5 and op["injected"] > 0, f"open phase: injection not seen, the test proves nothing: {op}"
    assert op["imu_locked_2043"] > 0, f"open phase: the service did not lock to the LAN's edges: {op}"
    assert op["lan_seen"].get("BOXPROBE", 0) > 0, f"open phase: the LAN listener heard nothing: {op}"
    assert rep["confine"]["rc"] == 0, f"rigsync-lcm-local failed: {rep['confine']}"
    cf = rep["confined"]
    assert cf["lan_sent"] > 100, cf
    assert cf["injected"] == 0 and cf["lan_pps"] == 0, f"the LAN injected into the confined bus: {cf}"
    assert cf["imu_locked_2043"] == 0 and cf["imu_n"] > 1000 and cf["imu_free_host"] == cf["imu_n"], \
        f"the service's time base moved or it stopped publishing: {cf}"
    assert cf["probe_on_box"] > 100, f"the box's own bus does not work when confined: {cf}"
    assert cf["lan_seen"] == {}, f"the box's bus leaked to the LAN: {cf['lan_seen']}"


if __name__ == "__main__":
    if sys.argv[1] == "--lan":
        lan_side(float(sys.argv[2]))
    elif sys.argv[1] == "--box":
        box_side(sys.argv[2])
    elif sys.argv[1] == "--phase":
        phase_main(sys.argv[2], sys.argv[3])
