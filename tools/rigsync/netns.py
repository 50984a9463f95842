"""Private network namespaces: GigE Vision discovery broadcasts on every interface, so whatever talks to a
(fake) camera runs in a namespace of its own with multicast on loopback, and no traffic leaves the machine."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

INSIDE_ENV = "RIGSYNC_NETNS_INSIDE"

_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$@\""


def inside() -> bool:
    return os.environ.get(INSIDE_ENV) == "1"


def available() -> str | None:
    """None when a private namespace can be made here, else the reason."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip (util-linux, iproute2) missing"
    r = subprocess.run(["unshare", "--net", "true"], capture_output=True)
    if r.returncode != 0:
        return "cannot create a network namespace: " + r.stderr.decode(errors="replace").strip()
    return None


def command(argv: list[str]) -> list[str]:
    """argv wrapped so that it runs in a fresh private network namespace set up for LCM multicast."""
    return ["unshare", "--net", "--", "env", f"{INSIDE_ENV}=1", "sh", "-c", _SETUP, "sh", *argv]


def reexec(argv: list[str] | None = None) -> int:
    """Re-runs this very process (sys.argv) inside a private namespace; returns its exit code."""
    if argv is None:
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        # started as `python -m pkg.mod`: argv[0] is the file, which cannot be run on its own
        argv = [sys.executable, "-m", spec.name, *sys.argv[1:]] if spec else [sys.executable, *sys.argv]
    return subprocess.call(command(argv))


def raise_socket_buffers(conf_path: str, want: int = 64 << 20) -> str:
    """Camera frames over LCM need big receive buffers (systemd/rigsync-lcm.conf); the keys are not per
    namespace, so they are the host's. As root, apply the appliance's file; returns a line saying what was done."""
    with open("/proc/sys/net/core/rmem_max") as f:
        have = int(f.read())
    if have >= want:
        return f"net.core.rmem_max is {have} (enough for camera frames)"
    if os.geteuid() != 0:
        return (f"warning: net.core.rmem_max is {have}: camera frames will be lost on LCM; "
                f"run `sysctl -p {conf_path}` as root")
    r = subprocess.run(["sysctl", "-q", "-p", conf_path], capture_output=True, text=True)
    if r.returncode != 0:
        return f"warning: sysctl -p {conf_path} failed: {r.stderr.strip()}"
    return f"applied {conf_path} (net.core.rmem_max {have} -> {want}) so that LCM carries full camera frames"
