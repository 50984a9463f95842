"""The appliance side: sd_notify readiness and watchdog, make install into a DESTDIR (verify: test_install.py)."""
import os
import shutil
import socket
import subprocess
import time

import pytest

from rigsync import paths
from rigtest import lcm_url, make_install, python_module, start, stop, wait_path

URL = lcm_url(7701)


def test_service_reports_ready_and_watchdog_to_systemd(tmp_path):
    sock_path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(sock_path)
    s.settimeout(0.2)
    link = str(tmp_path / "dmu11")
    sim = start(python_module("rigsync.sim.dmu11", "--link", link, "--duration", "4"), log=str(tmp_path / "sim.log"))
    try:
        assert wait_path(link)
        svc = start([paths.service("rigsync-dmu11"), "--port", link, "--lcm", URL],
                    env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "2000000"},
                    log=str(tmp_path / "svc.log"), preload_shim=True)
        got = []
        end = time.time() + 4
        while time.time() < end and not (any(b"WATCHDOG=1" in g for g in got) and any(b"READY=1" in g for g in got)):
            try:
                got.append(s.recv(4096))
            except socket.timeout:
                pass
        assert any(b"READY=1" in g for g in got), got
        assert any(b"WATCHDOG=1" in g for g in got), got
        assert stop(svc) == 0
        try:
            while True:
                got.append(s.recv(4096))
        except socket.timeout:
            pass
        assert any(b"STOPPING=1" in g for g in got)
    finally:
        stop(sim)
        s.close()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_make_install_puts_services_units_and_lcm_logger_in_destdir(tmp_path):
    dest = tmp_path / "root"
    make_install(dest, "/opt/rigsync")
    root = dest / "opt" / "rigsync"
    exe = root / "bin" / "rigsync-dmu11"
    assert exe.exists()
    assert (root / "lib" / "systemd" / "system" / "rigsync-dmu11.service").exists()
    assert (root / "lib" / "rigsync" / "lcm-logger").exists()
    assert (dest / "etc" / "udev" / "rules.d" / "99-rigsync.rules").exists()
    # the installed binary finds the liblcm copied beside it, without the venv
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    v = subprocess.run([str(exe), "--version"], capture_output=True, text=True, env=env)
    assert v.returncode == 0 and "rigsync-dmu11" in v.stdout, v.stderr
    out = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
    lcm_line = next(l for l in out.splitlines() if "liblcm.so" in l)
    resolved = os.path.realpath(lcm_line.split("=>")[1].split("(")[0].strip())
    assert resolved == os.path.realpath(root / "lib" / "liblcm.so.1"), out
