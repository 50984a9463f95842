"""Fuzz targets of the Python tools (hypothesis): the log reader and the offline re-fit, on arbitrary input.

    python tests/fuzz/fuzz_py_tools.py SECONDS [logread] [refit]

Each target runs batches of examples until its share of SECONDS is spent, then prints its counts the way the
libFuzzer targets do (stat::number_of_executed_units); any exception or broken invariant is a crash: the failing
example is printed (hypothesis shrinks it first) and the exit status is 1. The seeds are real logs written with
rigsync.logwrite (every type the tools decode), mutated: bytes flipped, inserted, cut.
logread: every byte of the file is in exactly one event or reported (skipped, truncated), at any chunk size; a
file read in one chunk gives the same events at any chunk size; every channel's columns decode or the events count
as undecodable.
refit: the device-clock, PPS and camera re-fits take any sample arrays (gaps, steps, duplicates, wild values):
they finish, and what they apply is an int64 array of the input's length.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools"))

import rigsync  # noqa: E402
from rigsync import logread, logwrite  # noqa: E402
from rigsync.export import camfit, timefit  # noqa: E402

COUNTS = {"logread": 0, "refit": 0}


def _header(t_ns, seq, sync=0):
    h = rigsync.header_t()
    h.t_ns, h.t_host_ns, h.t_dev, h.seq, h.sync = t_ns, t_ns + 1000, seq * 7, seq, sync
    return h


def seed_log() -> bytes:
    """A small log of every kind of event the tools read: fixed layouts, strings, arrays, an image."""
    ev = []
    for k in range(6):
        t = 1_000_000_000 + k * 5_000_000
        m = rigsync.imu_t()
        m.header = _header(t, k)
        m.gyro_rad_s, m.accel_m_s2 = [0.1, 0.2, 0.3], [0.0, 0.0, 9.8]
        ev.append((t, "IMU", m.encode()))
    for k in range(2):
        t = 1_000_000_000 + k * 100_000_000
        im = rigsync.image_t()
        im.header = _header(t, k)
        im.width, im.height, im.stride, im.pixel_format, im.encoding = 4, 2, 4, "Mono8", 0
        im.data = bytes(range(8))
        im.size, im.trigger_seq = 8, -1
        ev.append((t + 1, "CAMERA", im.encode()))
        h = rigsync.health_t()
        h.header = _header(t, k)
        h.service, h.channel, h.device, h.status = "rigsync-camera", "CAMERA", "cam0", "ok"
        h.extra_names, h.extra_values = ["missing_frames"], [0]
        h.nextra = 1
        ev.append((t + 2, "HEALTH", h.encode()))
        p = rigsync.pps_t()
        p.header = _header(t, k, 1)
        p.edge_host_ns, p.gps_s, p.source = t, 1_400_000_000 + k, "fifo:x"
        ev.append((t + 3, "PPS", p.encode()))
    ev.append((1_300_000_000, "JUNK", b"\x00\x01not a type"))
    d = tempfile.mkdtemp(prefix="rigsync-fuzz-")
    path = os.path.join(d, "seed.lcm")
    logwrite.write_events(path, ev)
    with open(path, "rb") as f:
        data = f.read()
    os.unlink(path)
    os.rmdir(d)
    return data


SEED = None
WORK = tempfile.mkdtemp(prefix="rigsync-fuzz-")


def _mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for kind, pos, val in edits:
        if not b and kind != 1:
            continue
        at = pos % (len(b) + 1)
        if kind == 0 and at < len(b):
            b[at] ^= 1 << (val % 8)                    # a flipped bit
        elif kind == 1:
            b[at:at] = bytes([val % 256]) * (1 + val % 7)   # inserted bytes
        elif kind == 2:
            del b[at:at + 1 + val % 40]                # a cut
        elif kind == 3 and at + 4 <= len(b):
            b[at:at + 4] = (val * 2654435761 % 2 ** 32).to_bytes(4, "big")   # a wild length field
    return bytes(b)


def _read(path: str, chunk: int):
    rd = logread.LogReader(path, chunk_bytes=chunk)
    dec = logread.ChannelDecoder()
    events = []
    for batch in rd.batches():
        for i in range(len(batch)):
            events.append((int(batch.file_offset + batch.offsets[i]), int(batch.chan_lens[i]),
                           int(batch.data_lens[i])))
        for ch, idx in batch.channel_groups().items():
            cls = dec.type_of(batch, ch, idx)
            if cls is None:
                continue
            cols, _ = dec.decode(batch, ch, idx)
            if cols is not None:
                for v in cols.values():
                    assert len(v) <= len(idx), ch
            dec.decoders[cls].decode_tail(batch, idx)
    return events, rd.report


@st.composite
def mutated_logs(draw):
    edits = draw(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 1 << 20), st.integers(0, 1 << 16)),
                          max_size=8))
    raw = draw(st.binary(max_size=64)) if draw(st.integers(0, 9)) == 0 else b""
    return _mutate(SEED + raw if raw and draw(st.booleans()) else (raw or SEED), edits)


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(data=mutated_logs(), chunk=st.sampled_from([64, 97, 300, 4096, 65536, 8 << 20]))
def target_logread(data, chunk):
    COUNTS["logread"] += 1
    path = os.path.join(WORK, "f.lcm")
    with open(path, "wb") as f:
        f.write(data)
    events, rep = _read(path, chunk)
    if chunk >= len(data):
        # the file in one chunk, whatever the chunk's size: the same events (a smaller chunk may choose
        # differently between two overlapping candidates at its boundary: not checked)
        whole, rep_whole = _read(path, 8 << 20)
        assert events == whole and rep.events == rep_whole.events, "the events depend on the chunk size"
    # every byte in one event, or reported
    covered = sum(28 + cl + dl for _, cl, dl in events)
    trunc = rep.truncated[1] if rep.truncated else 0
    assert covered + rep.skipped_bytes + trunc == len(data), (covered, rep.skipped_bytes, trunc, len(data))
    ends = [o + 28 + cl + dl for o, cl, dl in events]
    assert all(e <= o for e, (o, _, _) in zip(ends, events[1:])), "events overlap"
    assert rep.events == len(events)


_I64 = st.integers(-(1 << 62), 1 << 62)


@st.composite
def clock_samples(draw):
    n = draw(st.integers(0, 60))
    tick = draw(st.sampled_from([1, 1000, 5_000_000]))
    step = draw(st.lists(st.integers(-3, 50), min_size=n, max_size=n))
    dev = np.cumsum(np.array(step, np.int64)) * tick + draw(st.integers(0, 1 << 40))
    delay = np.array(draw(st.lists(st.integers(0, 20_000_000), min_size=n, max_size=n)), np.int64)
    host = dev + delay + draw(st.integers(0, 1 << 40))
    wild = draw(st.lists(st.tuples(st.integers(0, max(n - 1, 0)), _I64), max_size=3))
    for i, v in wild:
        if n:
            (dev if v % 2 else host)[i] = v
    sync = np.array(draw(st.lists(st.integers(0, 2), min_size=n, max_size=n)), np.int8)
    online = np.where(sync == 0, host, host + 18_000_000_000)
    return dev, host, online, sync


@settings(max_examples=25, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(s=clock_samples(), edges=st.lists(st.tuples(st.integers(0, 1 << 40), st.integers(-1, 1 << 31)), max_size=30),
       parts=st.integers(1, 3))
def target_refit(s, edges, parts):
    COUNTS["refit"] += 1
    dev, host, online, sync = s
    pps = timefit.PpsRefit()
    if edges:
        e = np.array(edges, np.int64)
        pps.add(np.sort(e[:, 0]), e[:, 1])
    pps = pps.finish()
    r = timefit.DeviceClockRefit("X")
    for a in np.array_split(np.arange(len(dev)), parts):
        r.add(dev[a], host[a], online[a], sync[a])
    r.finish(pps if pps is not None and pps.ok else None)
    if r.ready:
        best, done = r.apply(dev, host, online, sync)
        assert len(best) == len(dev) == len(done) and np.asarray(best).dtype == np.int64
    cam = camfit.CameraFrameRefit("CAM")
    n = len(dev)
    cam.add(dev, host, online, sync, np.full(n, 100.0), np.full(n, -1, np.int64))
    cam.finish(pps if pps is not None and pps.ok else None, camfit.CameraHealth())
    if cam.ready:
        best, done = cam.apply(dev, host, online, sync)
        assert len(best) == n and np.asarray(best).dtype == np.int64


TARGETS = {"logread": target_logread, "refit": target_refit}


def main(argv: list[str]) -> int:
    global SEED
    seconds = float(argv[1]) if len(argv) > 1 else 10.0
    names = argv[2:] or list(TARGETS)
    SEED = seed_log()
    warnings.simplefilter("ignore")
    status = 0
    for name in names:
        t_end = time.monotonic() + seconds / len(names)
        t0 = time.monotonic()
        try:
            while time.monotonic() < t_end:
                TARGETS[name]()
        except Exception as e:          # hypothesis has printed the shrunk example
            print(f"fuzz_py_{name}: CRASH after {COUNTS[name]} examples: {type(e).__name__}: {e}")
            status = 1
        print(f"fuzz_py_{name}: stat::number_of_executed_units: {COUNTS[name]} in {time.monotonic() - t0:.0f} s")
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv))
