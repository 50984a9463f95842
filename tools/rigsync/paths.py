"""Where rigsync's built pieces are: service binaries, the real lcm-logger, jars, the time-core library."""
from __future__ import annotations

import os
import shutil
import sysconfig

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUILD = os.environ.get("RIGSYNC_BUILD", os.path.join(REPO, "build"))


def site_packages() -> str:
    return sysconfig.get_paths()["purelib"]


def service(name: str) -> str:
    """Path of a rigsync service binary (build tree first, then PATH)."""
    p = os.path.join(BUILD, "bin", name)
    if os.path.exists(p):
        return p
    found = shutil.which(name)
    if found:
        return found
    raise FileNotFoundError(f"{name} not built: run `make` (looked in {BUILD}/bin and PATH)")


def lcm_logger() -> str:
    """The real lcm-logger binary (the venv's bin/lcm-logger wrapper does not pass signals on)."""
    p = os.path.join(site_packages(), "bin", "lcm-logger")
    if os.path.exists(p):
        return p
    raise FileNotFoundError(f"lcm-logger not found in {p}: is lcm==1.5.3 installed in the venv?")


def lcm_jar() -> str:
    return os.path.join(site_packages(), "share", "java", "lcm.jar")


def types_jar() -> str:
    return os.path.join(BUILD, "share", "java", "rigsync_lcmtypes.jar")


def lib(name: str) -> str:
    return os.path.join(BUILD, "lib", name)


def pty_shim() -> str:
    return os.path.join(BUILD, "tests", "librs_pty_shim.so")
