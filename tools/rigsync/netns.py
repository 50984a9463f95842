"""Private network namespaces: GigE Vision discovery broadcasts on every interface, so whatever talks to a
(fake) camera runs in a namespace of its own with multicast on loopback, and no traffic leaves the machine."""
from __future__ import annotations

from collections.abc import Iterator

import contextlib
import os
import shlex
import shutil
import signal
import subprocess
import sys

INSIDE_ENV = "RIGSYNC_NETNS_INSIDE"

# what a fresh namespace needs for LCM multicast on loopback: lo up, multicast on, the multicast route to lo
_MULTICAST_ON_LO = (["ip", "link", "set", "lo", "up"], ["ip", "link", "set", "lo", "multicast", "on"],
                    ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"])
_SETUP = " && ".join(shlex.join(c) for c in _MULTICAST_ON_LO) + ' && exec "$@"'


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


_CLONE_NEWNET = 0x40000000


@contextlib.contextmanager
def private_thread() -> Iterator[bool]:
    """For the block, the calling thread (and every socket it opens and process it starts meanwhile) is in a fresh
    private network namespace with multicast on loopback; it goes back to its own namespace afterwards, while what
    was opened or started inside stays there. Live LCM tests use it so that nothing else on the machine on the same
    group and port (another run of the same test, a service left over from a bench) reaches or hears them. Yields
    False, changing nothing, where no namespace can be made (not root): the block runs on the host's network."""
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    home = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        if libc.unshare(_CLONE_NEWNET) != 0:
            yield False
            return
        try:
            for cmd in _MULTICAST_ON_LO:
                subprocess.run(cmd, check=True, capture_output=True)
            yield True
        finally:
            if libc.setns(home, _CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), "setns back to the thread's own network namespace failed")
    finally:
        os.close(home)


def command(argv: list[str]) -> list[str]:
    """argv wrapped so that it runs in a fresh private network namespace set up for LCM multicast."""
    return ["unshare", "--net", "--", "env", f"{INSIDE_ENV}=1", "sh", "-c", _SETUP, "sh", *argv]


def reexec(argv: list[str] | None = None, extra: tuple[str, ...] = ()) -> int:
    """Re-runs this very process (sys.argv, then `extra` arguments) inside a private namespace; returns its exit
    code."""
    if argv is None:
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        # started as `python -m pkg.mod`: argv[0] is the file, which cannot be run on its own
        argv = [sys.executable, "-m", spec.name, *sys.argv[1:]] if spec else [sys.executable, *sys.argv]
    return subprocess.call(command([*argv, *extra]))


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


def _sysctl_conf(conf_path: str) -> dict[str, int]:
    """The `key = integer` lines of a sysctl.d file."""
    out = {}
    with open(conf_path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith(("#", ";")):
                continue
            key, sep, value = line.partition("=")
            if not sep or not value.strip().isdigit():
                raise ValueError(f"{conf_path}:{n}: expected `key = integer`, got {line!r}")
            out[key.strip()] = int(value)
    return out


@contextlib.contextmanager
def socket_buffers(conf_path: str, sysctl_dir: str = "/proc/sys") -> Iterator[str]:
    """For the duration of the block, raises the kernel settings of conf_path (systemd/rigsync-lcm.conf: camera
    frames over LCM) that are lower than it asks (never lowers one; root only), and on the way out, SIGTERM
    included, puts back exactly the values it changed. Yields a line saying what was done."""
    changed: dict[str, int] = {}
    notes = []
    old_term = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    try:
        signal.signal(signal.SIGTERM, on_term)
        for key, want in _sysctl_conf(conf_path).items():
            path = os.path.join(sysctl_dir, *key.split("."))
            if not os.path.exists(path):
                continue  # a key this network namespace does not show (netdev_max_backlog inside unshare --net)
            with open(path) as f:
                have = int(f.read().split()[0])
            if have >= want:
                continue
            if os.geteuid() != 0:
                notes.append(f"warning: {key} is {have} (< {want}): camera frames may be lost on LCM")
                continue
            with open(path, "w") as f:
                f.write(str(want))
            changed[path] = have
            notes.append(f"{key} {have} -> {want} for this run")
        yield "; ".join(notes) if notes else "socket buffers already large enough for camera frames"
    finally:
        for path, have in changed.items():
            with open(path, "w") as f:
                f.write(str(have))
        signal.signal(signal.SIGTERM, old_term)
        if changed:
            print(f"restored {', '.join(os.path.relpath(p, sysctl_dir).replace(os.sep, '.') for p in changed)}",
                  flush=True)


def give_to_invoker(path: str) -> str | None:
    """Run as root through sudo: the folder and all it holds now belong to the user who ran sudo. Returns the
    user id given, None when there was nobody else to give it to."""
    uid, gid = os.environ.get("SUDO_UID"), os.environ.get("SUDO_GID")
    if os.geteuid() != 0 or not uid or not uid.isdigit():
        return None
    g = int(gid) if gid and gid.isdigit() else -1
    for root, dirs, files in os.walk(path):
        os.chown(root, int(uid), g)
        for name in files:
            os.chown(os.path.join(root, name), int(uid), g, follow_symlinks=False)
    return uid
