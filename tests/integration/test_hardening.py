"""systemd-analyze security --offline=yes: each installed unit's exposure <= 2.5, keeping what each service needs."""
import os
import re
import shutil
import signal
import subprocess
import sys

import pytest

from rigsync import netns, paths
from rigtest import make_install

MAX_EXPOSURE = 2.5
SERVICES = ["camera", "dmu11", "estimator", "lcm-local", "pps", "recorder", "rovins", "tags", "trigger", "web"]


@pytest.fixture(scope="module")
def unitdir(tmp_path_factory):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze missing (package systemd)")
    dest = tmp_path_factory.mktemp("install") / "root"
    make_install(dest)
    return dest / "usr" / "lib" / "systemd" / "system"


def settings(path):
    out = {}
    for line in open(path):
        line = line.strip()
        if line and not line.startswith(("#", "[")):
            k, _, v = line.partition("=")
            out.setdefault(k, []).append(v)
    return out


def test_every_unit_scores_at_most_2_5(unitdir):
    units = sorted(f for f in os.listdir(unitdir) if f.endswith(".service"))
    assert units == sorted(f"rigsync-{s}.service" for s in SERVICES), units
    scores = {}
    for u in units:
        r = subprocess.run(["systemd-analyze", "security", "--offline=yes", "--no-pager", u], cwd=unitdir,
                           capture_output=True, text=True)
        m = re.search(r"Overall exposure level for (\S+): (\d+\.\d+)", r.stdout + r.stderr)
        assert m and m.group(1) == u, f"{u}: no overall exposure in\n{r.stdout}\n{r.stderr}"
        scores[u] = float(m.group(2))
    print("exposure:", ", ".join(f"{u} {s:.1f}" for u, s in scores.items()))
    over = {u: s for u, s in scores.items() if s > MAX_EXPOSURE}
    assert not over, f"exposure above {MAX_EXPOSURE}: {over}"


def test_hardening_leaves_each_service_what_it_needs(unitdir):
    for s in SERVICES:
        u = settings(unitdir / f"rigsync-{s}.service")
        fam = " ".join(u.get("RestrictAddressFamilies", [])).split()
        assert "PrivateNetwork" not in u, f"{s}: a private network cuts it off the bus"
        if s == "lcm-local":
            assert fam and "AF_NETLINK" in fam and u["CapabilityBoundingSet"] == ["CAP_NET_ADMIN"]
            continue
        # LCM udpm and sd_notify; no capabilities at all; a system call allow list
        assert {"AF_INET", "AF_UNIX"} <= set(fam), f"{s}: {fam}"
        assert u.get("CapabilityBoundingSet") == [""], s
        assert u.get("SystemCallFilter", [""])[0] == "@system-service", s
        assert u.get("User") == ["rigsync"], s
        allow = " ".join(u.get("DeviceAllow", []))
        if s in ("dmu11", "rovins", "trigger", "pps"):
            # hot-plugged serial adapters: the host's /dev behind a closed device policy
            assert u.get("DevicePolicy") == ["closed"] and "char-ttyUSB" in allow, s
        else:
            assert u.get("PrivateDevices") == ["yes"], s
        if s in ("dmu11", "rovins"):
            assert "/dev/cpu_dma_latency" in allow, s
        if s == "pps":
            assert "char-gpiochip" in allow and "char-pps" in allow
            # systemd sets the FIFO policy itself; RestrictRealtime= would forbid it
            assert u.get("CPUSchedulingPolicy") == ["fifo"] and "RestrictRealtime" not in u
        if s == "camera":
            assert "AF_NETLINK" in fam, "Aravis lists interfaces over netlink"
        if s == "recorder":
            assert "/var/lib/rigsync" in " ".join(u.get("ReadWritePaths", [])) and u.get("StateDirectory")


def expand(group, seen=None):
    """The system calls of a systemd filter group, its nested groups expanded (systemd-analyze syscall-filter)."""
    seen = set() if seen is None else seen
    out = subprocess.run(["systemd-analyze", "syscall-filter", "--no-pager", group], capture_output=True,
                         text=True).stdout
    calls = set()
    for line in out.splitlines()[1:]:
        w = line.strip()
        if not w or w.startswith("#"):
            continue
        if w.startswith("@"):
            if w not in seen:
                seen.add(w)
                calls |= expand(w, seen)
        else:
            calls.add(w)
    return calls


def stop_traced(p, sig):
    """Stops a process run under `strace -f` (p is strace): the signal goes to the traced process itself, strace's
    child, since a signal to strace detaches it and leaves it running; then strace is stopped."""
    from rigtest import stop
    try:
        kids = open(f"/proc/{p.pid}/task/{p.pid}/children").read().split()
    except OSError:
        kids = []
    for k in kids:
        try:
            os.kill(int(k), sig)
        except ProcessLookupError:
            pass
    stop(p, sig=sig, timeout=5)


def traced_calls(cmd, seconds, tmp_path, env=None):
    """The system calls a real process makes (strace -f) while it runs for `seconds`."""
    out = tmp_path / "strace.txt"
    from rigtest import start
    p = start(["strace", "-f", "-qq", "-o", str(out), *cmd], env=env, log=str(tmp_path / "traced.log"))
    import time
    time.sleep(seconds)
    stop_traced(p, signal.SIGTERM)
    names = set()
    for line in out.read_text().splitlines():
        m = re.match(r"^\d+\s+(?:<\.\.\. )?([a-z0-9_]+)[( ]", line)
        if m and m.group(1) not in ("exit", "resumed"):
            names.add(m.group(1))
    return names


def test_the_system_call_filter_allows_what_the_services_really_call(unitdir, tmp_path):
    """rigsync-dmu11 (serial, PM QoS, LCM, sd_notify) and the recorder's lcm-logger, traced while they work:
    every call they make is in the units' filter (@system-service without @privileged and @resources)."""
    if shutil.which("strace") is None:
        pytest.skip("strace missing (package strace)")
    from rigtest import lcm_url, python_module, start, stop, wait_path
    allowed = expand("@system-service") - expand("@privileged") - expand("@resources")
    assert {"read", "write", "ioctl", "sendmsg", "recvmsg"} <= allowed
    for s in ("dmu11", "recorder"):
        assert unit_filter(unitdir / f"rigsync-{s}.service") == allowed, s
    url = lcm_url(7788)
    link = str(tmp_path / "dmu11")
    sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--duration", "8"), log=str(tmp_path / "sim.log"))
    try:
        assert wait_path(link)
        sock = tmp_path / "notify.sock"
        import socket
        ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        ns.bind(str(sock))
        logdir = tmp_path / "logs"
        logdir.mkdir()
        rec_dir = tmp_path / "rec"
        rec_dir.mkdir()
        logger = start(["strace", "-f", "-qq", "-o", str(rec_dir / "strace.txt"), paths.lcm_logger(), "--quiet",
                        f"--lcm-url={url}", "--strftime", "--increment", "--split-mb=1", "--flush-interval=100",
                        str(logdir / "rig-%Y%m%d-%H%M%S.lcm")], log=str(rec_dir / "log"))
        dmu = tmp_path / "dmu"
        dmu.mkdir()
        calls = traced_calls([paths.service("rigsync-dmu11"), "--port", link, "--cpu-latency-us", "0", "--lcm", url],
                             4.0, dmu, env={"NOTIFY_SOCKET": str(sock), "WATCHDOG_USEC": "2000000",
                                            "LD_PRELOAD": paths.pty_shim()})
        stop_traced(logger, signal.SIGINT)   # lcm-logger stops on SIGINT
        ns.close()
    finally:
        stop(sim, timeout=3)
    # it did its job while traced: opened the port and the PM QoS device, read frames, published, notified
    assert {"openat", "ioctl", "read", "sendmsg"} <= calls, sorted(calls)
    assert "READY=1" in (dmu / "strace.txt").read_text() and "/dev/cpu_dma_latency" in (dmu / "strace.txt").read_text()
    # the pty shim of the tests (LD_PRELOAD) is not on the rig; execve is the tracer starting the program
    missing = calls - allowed - {"execve"}
    assert not missing, f"rigsync-dmu11 makes calls the filter forbids: {sorted(missing)}"
    rec_calls = set()
    for line in (rec_dir / "strace.txt").read_text().splitlines():
        m = re.match(r"^\d+\s+([a-z0-9_]+)\(", line)
        if m:
            rec_calls.add(m.group(1))
    assert os.listdir(logdir), "lcm-logger wrote no log"
    missing = rec_calls - allowed - {"execve"}
    assert not missing, f"lcm-logger makes calls the filter forbids: {sorted(missing)}"


def unit_filter(path):
    """The system calls a unit's SystemCallFilter= lines allow, applied in order (the first is an allow list)."""
    lines = settings(path)["SystemCallFilter"]
    assert not lines[0].startswith("~"), f"{path}: the first SystemCallFilter= must be an allow list"
    allowed = set()
    for line in lines:
        deny = line.startswith("~")
        for item in line.lstrip("~").split():
            calls = expand(item) if item.startswith("@") else {item}
            allowed = allowed - calls if deny else allowed | calls
    return allowed


def test_every_service_of_the_simulated_rig_stays_inside_its_units_filter(unitdir, tmp_path):
    """The whole rig simulated (`rigsync sim`, the camera in its namespace) under strace -f: the system calls of
    each service and of lcm-logger, from its execve on (threads included), are all allowed by its unit."""
    if shutil.which("strace") is None:
        pytest.skip("strace missing (package strace)")
    why = netns.available() if os.geteuid() == 0 else "not root"
    if why is not None:
        pytest.skip(f"the simulated rig with its camera needs a network namespace as root ({why})")
    trace = tmp_path / "trace.txt"
    env = {k: v for k, v in os.environ.items() if k != netns.INSIDE_ENV}
    r = subprocess.run(["strace", "-f", "-qq", "-o", str(trace), sys.executable, "-m", "rigsync.cli", "sim",
                        "--duration", "4", "--out", str(tmp_path / "out")], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    exe, calls = {}, {}
    with open(trace) as f:
        for line in f:
            m = re.match(r"^(\d+)\s+(?:<\.\.\. )?([a-z0-9_]+)(?:\(| resumed>)(.*)$", line)
            if not m:
                continue
            pid, name, rest = m.groups()
            if name == "execve":
                e = re.match(r'"([^"]+)"', rest)
                if e and "= -1" not in line:
                    exe[pid] = os.path.basename(e.group(1))
                continue
            if name in ("clone", "clone3", "fork", "vfork"):
                child = re.search(r"= (\d+)\s*$", line)
                if child and pid in exe:
                    exe.setdefault(child.group(1), exe[pid])  # a vfork returns after the child's own execve
            x = exe.get(pid)
            if x and (x.startswith("rigsync-") or x == "lcm-logger"):
                calls.setdefault(x, set()).add(name)
    units = {"lcm-logger": "rigsync-recorder.service"}
    want = {"rigsync-camera", "rigsync-dmu11", "rigsync-estimator", "rigsync-pps", "rigsync-rovins", "rigsync-tags",
            "lcm-logger"}
    assert want <= set(calls), f"not traced: {want - set(calls)}"
    print({x: len(c) for x, c in sorted(calls.items())})
    bad = {}
    for x, c in calls.items():
        unit = unitdir / units.get(x, f"{x}.service")
        if unit.exists():
            missing = c - unit_filter(unit)
            if missing:
                bad[x] = sorted(missing)
    assert not bad, f"system calls the units would forbid: {bad}"


def test_the_status_page_stays_inside_its_units_filter(unitdir, tmp_path):
    """rigsync web (Python) traced while it serves the page, its events, a thumbnail and state from LCM: every
    system call it makes, threads included, is allowed by rigsync-web.service."""
    if shutil.which("strace") is None:
        pytest.skip("strace missing (package strace)")
    import http.client
    import socket
    import time

    import lcm

    import rigsync
    from rigtest import lcm_url, python_module, start, stop
    url = lcm_url(7797)
    trace = tmp_path / "strace.txt"
    ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    ns.bind(str(tmp_path / "notify.sock"))
    ns.settimeout(20)
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "rig.lcm").write_bytes(b"x")
    web = start(["strace", "-f", "-qq", "-o", str(trace), *python_module(
        "rigsync.cli", "web", "--port", "0", "--lcm", url, "--log-dir", str(tmp_path / "logs"))],
        env={"NOTIFY_SOCKET": str(tmp_path / "notify.sock")}, log=str(tmp_path / "web.log"))
    try:
        assert b"READY=1" in ns.recv(100)
        port = int(re.search(r":(\d+)/ \(LCM", (tmp_path / "web.log").read_text()).group(1))
        lc = lcm.LCM(url)
        img = rigsync.image_t()
        img.header = rigsync.header_t()
        img.width, img.height, img.stride, img.pixel_format, img.trigger_seq = 64, 48, 64, "Mono8", -1
        img.data = bytes(range(256)) * 12
        img.size = len(img.data)
        h = rigsync.health_t()
        h.header = rigsync.header_t()
        h.service, h.channel, h.status, h.connected = "rigsync-x", "IMU", "ok", True
        for _ in range(5):
            lc.publish("CAMERA", img.encode())
            lc.publish("HEALTH", h.encode())
            time.sleep(0.1)
        got = {}
        for path in ("/", "/state.json", "/frame.png", "/events"):
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            c.request("GET", path)
            r = c.getresponse()
            got[path] = (r.status, r.read(400) if path == "/events" else r.read())
            c.close()
        assert all(s == 200 for s, _ in got.values()), {p: s for p, (s, _) in got.items()}
        assert b"rigsync-x" in got["/state.json"][1] and got["/frame.png"][1][:4] == b"\x89PNG"
        # SIGTERM to the traced program (strace's child): it stops cleanly, strace ends with it
        child = int(open(f"/proc/{web.pid}/task/{web.pid}/children").read().split()[0])
        os.kill(child, 15)
        assert web.wait(timeout=10) == 0
    finally:
        stop(web)
        ns.close()
    calls = set()
    for line in trace.read_text().splitlines():
        m = re.match(r"^\d+\s+(?:<\.\.\. )?([a-z0-9_]+)(?:\(| resumed>)", line)
        if m and m.group(1) not in ("exit", "resumed", "execve"):
            calls.add(m.group(1))
    assert {"accept4", "sendto", "recvfrom", "statfs"} & calls, sorted(calls)
    missing = calls - unit_filter(unitdir / "rigsync-web.service")
    assert not missing, f"rigsync web makes calls its unit forbids: {sorted(missing)}"
