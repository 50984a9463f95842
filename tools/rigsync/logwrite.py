"""Writing LCM logs in the documented event format: the one log synthesiser of the simulator, the tests and benches."""
from __future__ import annotations

import struct
from typing import Any, Iterable, Mapping

import numpy as np

from .logread import LCM_SYNC_WORD, TypeDecoder

LOG_EPOCH_US = 1_700_000_000_000_000    # event utime of t = 0 in synthesised logs (an arbitrary 2023 epoch), us
_EVENT_HEAD = struct.Struct(">IqqiI")     # sync word, event number, utime (us), channel length, data length


def write_events(path: str, events: Iterable[tuple[int, str, bytes]], epoch_us: int = LOG_EPOCH_US,
                 sort: bool = True, append: bool = False) -> int:
    """Writes (t_ns, channel, data) events as an LCM log; event utime = t_ns // 1000 + epoch_us.

    sort: in order of t_ns (stable: equal times keep their order), else as given. append: after the events already
    in `path` (event numbers start at 0 again, as for a second lcm-logger run). Returns the number written."""
    ev = list(events)
    if sort:
        ev.sort(key=lambda e: e[0])
    with open(path, "ab" if append else "wb") as f:
        for k, (t_ns, channel, data) in enumerate(ev):
            c = channel.encode()
            f.write(_EVENT_HEAD.pack(LCM_SYNC_WORD, k, int(t_ns) // 1000 + epoch_us, len(c), len(data)))
            f.write(c)
            f.write(data)
    return len(ev)


def write_fixed(path: str, channel: str, cls: type, columns: Mapping[Any, Any], arrival_ns: np.ndarray,
                append: bool = False, epoch_us: int = LOG_EPOCH_US) -> int:
    """Writes many messages of a fixed-layout LCM type at once (numpy, no per-message objects).

    columns: {field path as in the type's structured dtype, e.g. ("header", "t_ns") or "gyro_rad_s": array or
    scalar}; fields not given are zero. Returns the number of events written."""
    dec = TypeDecoder(cls)
    if not dec.fixed:
        raise ValueError(f"{cls.__name__} has no fixed layout (variable-length fields): use write_events")
    n = len(arrival_ns)
    ch = channel.encode()
    ev = np.dtype([("sync", ">u4"), ("num", ">i8"), ("ts", ">i8"), ("cl", ">i4"), ("dl", ">i4"),
                   ("ch", f"S{len(ch)}"), ("data", dec.dtype)])
    a = np.zeros(n, ev)
    a["sync"] = LCM_SYNC_WORD
    a["num"] = np.arange(n)
    a["ts"] = np.asarray(arrival_ns, np.int64) // 1000 + epoch_us
    a["cl"] = len(ch)
    a["dl"] = dec.dtype.itemsize
    a["ch"] = ch
    a["data"]["_fingerprint"] = struct.unpack(">Q", dec.fingerprint)[0]
    for key, val in columns.items():
        if isinstance(key, tuple):
            a["data"][key[0]][key[1]] = val
        else:
            a["data"][key] = val
    with open(path, "ab" if append else "wb") as f:
        a.tofile(f)
    return n
