"""Measures a pseudo-terminal's delivery floor (write on the master to read on the slave): the constant part of
the simulated serial transport, which no passive sync can see. The rig passes it to the services as
--latency-us, standing in for the one-off latency calibration a real serial adapter gets."""
from __future__ import annotations

import os
import select
import struct
import time
import tty


def pty_floor_ns(n: int = 1000, period_s: float = 0.001) -> int:
    """Lowest write->read latency over n probes, ns (a forked reader, so the two sides do not share a GIL).
    A thousand probes over a second: the lowest of fewer wanders by several us with the load."""
    master, slave = os.openpty()
    tty.setraw(slave)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the reader
        try:
            os.close(master)
            os.close(r)
            got, buf = [], b""
            while len(got) < n:
                ready, _, _ = select.select([slave], [], [], 2.0)
                if not ready:
                    break
                buf += os.read(slave, 4096)
                t = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                while len(buf) >= 8:
                    got.append((struct.unpack("<q", buf[:8])[0], t))
                    buf = buf[8:]
            os.write(w, b"".join(struct.pack("<qq", i, t) for i, t in got))
        finally:
            os._exit(0)
    os.close(slave)
    os.close(w)
    sent = {}
    for i in range(n):
        time.sleep(period_s)
        sent[i] = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        os.write(master, struct.pack("<q", i))
    data = b""
    while True:
        chunk = os.read(r, 1 << 16)
        if not chunk:
            break
        data += chunk
    os.waitpid(pid, 0)
    os.close(r)
    os.close(master)
    lat = [t - sent[i] for i, t in struct.iter_unpack("<qq", data) if i in sent]
    if not lat:
        raise RuntimeError("pty probe: nothing came back")
    return min(lat)


CPU_LATENCY_PATH = "/dev/cpu_dma_latency"


def hold_cpu_latency(max_us: int = 0, path: str = CPU_LATENCY_PATH) -> int | None:
    """Holds a PM QoS CPU wake-up latency request (as the services' --cpu-latency-us does) for as long as the
    returned descriptor stays open, so that a probe sees the transport the services will see. None when this
    process may not (not root, no PM QoS)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        os.write(fd, struct.pack("<i", int(max_us)))
    except OSError:
        os.close(fd)
        return None
    return fd
