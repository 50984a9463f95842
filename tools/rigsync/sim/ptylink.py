"""A simulated serial device: a raw pseudo-terminal whose slave a stable symlink points at (as udev would)."""
from __future__ import annotations

import os
import tty


def open_pty_link(link: str) -> tuple[int, int]:
    """Creates a raw pty and points `link` at its slave (atomically); returns (master fd, non-blocking; slave fd).
    The simulator keeps the slave open so the pty outlives a service that closes and reopens it."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    tmp = link + ".tmp"
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass
    os.symlink(os.ttyname(slave), tmp)
    os.replace(tmp, link)
    return master, slave


def close_pty_link(link: str, *fds: int) -> None:
    """Removes the link and closes the pty (the cable is pulled: the service's reads fail)."""
    try:
        os.unlink(link)
    except FileNotFoundError:
        pass
    for fd in fds:
        if fd is not None:
            os.close(fd)
