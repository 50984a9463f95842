"""Streaming LCM log reader with bounded memory, corruption resync and vectorised decode of rigsync types."""
from __future__ import annotations

import collections
import copy
import io
import mmap
import os
import pickle
import struct
import tempfile
from typing import Iterator

import numpy as np

import rigsync

LCM_SYNC_WORD = 0xEDA1DA01
EVENT_HEADER_BYTES = 28          # sync u32, event number u64, timestamp i64 (us), channel length i32, data length i32
MAX_CHANNEL_BYTES = 256          # LCM channel names are short; longer means a corrupt header
MAX_DATA_BYTES = 128 << 20       # one event larger than this is taken as a corrupt header
_SYNC_BYTES = struct.pack(">I", LCM_SYNC_WORD)
_HDR = struct.Struct(">IqqiI")

_PRIM_DTYPES = {
    "int8_t": ">i1", "int16_t": ">i2", "int32_t": ">i4", "int64_t": ">i8",
    "float": ">f4", "double": ">f8", "boolean": ">i1", "byte": ">u1",
}


class LogReport:
    """What the reader saw: events read, byte ranges skipped as corrupt, a truncated tail."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.file_bytes = 0
        self.events = 0
        self.skipped = []        # (start_offset, end_offset) of byte ranges that held no valid event
        self.truncated = None    # (offset, bytes_present, bytes_declared) of an incomplete last event

    @property
    def skipped_bytes(self) -> int:
        return sum(e - s for s, e in self.skipped)

    def summary(self) -> str:
        lines = [f"{self.path}: {self.events} events, {self.file_bytes} bytes"]
        for s, e in self.skipped:
            lines.append(f"  skipped corrupt bytes {s}..{e} ({e - s} bytes)")
        if self.truncated:
            off, have, want = self.truncated
            lines.append(f"  truncated last event at byte {off}: {have} of {want} bytes present")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"file_bytes": self.file_bytes, "events": self.events,
                "skipped": [[int(s), int(e)] for s, e in self.skipped],
                "truncated": list(self.truncated) if self.truncated else None}


class EventBatch:
    """Events parsed out of one chunk of the file; data stays in the chunk buffer (no per-event objects)."""

    def __init__(self, buf: np.ndarray, file_offset: int, offsets: np.ndarray, event_nums: np.ndarray,
                 timestamps_us: np.ndarray, chan_lens: np.ndarray, data_lens: np.ndarray) -> None:
        self.buf = buf                          # np.uint8 view of the chunk
        self.file_offset = file_offset          # file offset of buf[0]
        self.offsets = offsets                  # event start offsets within buf (int64)
        self.event_nums = event_nums
        self.timestamps_us = timestamps_us      # logger receive time, us (CLOCK_REALTIME of the logging host)
        self.chan_lens = chan_lens
        self.data_lens = data_lens
        self.data_offsets = offsets + EVENT_HEADER_BYTES + chan_lens
        self._channels = None

    def __len__(self):
        return len(self.offsets)

    def channel_groups(self) -> dict[str, np.ndarray]:
        """{channel name: index array into this batch}, vectorised: one gather of the channel bytes, a 64-bit
        key per event (the name's words, mixed), one compare per distinct channel, every member verified."""
        if self._channels is None:
            self._channels = _group_channels(self.buf, self.offsets + EVENT_HEADER_BYTES, self.chan_lens)
        return self._channels

    def data(self, i: int) -> bytes:
        """Bytes of event i's payload."""
        o = int(self.data_offsets[i])
        return self.buf[o:o + int(self.data_lens[i])].tobytes()

    def rows(self, idx: np.ndarray, nbytes: int) -> np.ndarray:
        """(len(idx), nbytes) uint8 array: the first nbytes of each selected payload (caller checks lengths)."""
        if len(idx) == 0:
            return np.zeros((0, nbytes), np.uint8)
        win = np.lib.stride_tricks.as_strided(self.buf, shape=(len(self.buf) - nbytes + 1, nbytes),
                                              strides=(1, 1), writeable=False)
        return win[self.data_offsets[idx]]


_KEY_MUL = np.uint64(0x9E3779B97F4A7C15)
_MAX_FAST_CHANNELS = 64
_LEN_MASKS = np.array([(1 << (8 * r)) - 1 for r in range(9)], np.uint64)


def _group_channels(buf, starts, lens):
    """{name: sorted indices} of the events whose channel names start at starts (lengths lens), names sorted."""
    n = len(starts)
    if n == 0:
        return {}
    width = int(lens.max())
    nw = (width + 7) // 8
    win = np.lib.stride_tricks.as_strided(buf, shape=(len(buf) - 7, 8), strides=(1, 1), writeable=False)
    words = np.empty((n, nw), np.uint64)          # exact name bytes as little-endian words, zero padded
    for j in range(nw):
        req = starts + 8 * j
        at = np.minimum(req, len(buf) - 8)         # a name ending at the buffer end: read back, shift down
        w = win[at].view("<u8").ravel()
        if at[-1] != req[-1] or np.any(at != req):
            w = w >> (np.minimum(req - at, 7) * 8).astype(np.uint64)
        words[:, j] = w & _LEN_MASKS[np.clip(lens - 8 * j, 0, 8)]
    names = words.view(np.uint8).reshape(n, nw * 8)
    key = lens.astype(np.uint64) * _KEY_MUL
    with np.errstate(over="ignore"):
        for j in range(words.shape[1]):
            key = (key ^ words[:, j]) * _KEY_MUL
    out = {}
    assigned = np.zeros(n, bool)
    first = 0
    for _ in range(_MAX_FAST_CHANNELS):
        members = np.flatnonzero(key == key[first])
        if not (np.all(words[members] == words[first]) and np.all(lens[members] == lens[first])):
            return _group_channels_sorted(names, width)   # a key collision: group by the bytes themselves
        name = names[first, :int(lens[first])].tobytes().decode("utf-8", "replace")
        if name in out:                                    # two byte strings decoding alike (bad UTF-8)
            return _group_channels_sorted(names, width)
        out[name] = members
        assigned[members] = True
        first = int(np.argmin(assigned))
        if assigned[first]:
            return {k: out[k] for k in sorted(out)}
    return _group_channels_sorted(names, width)


def _group_channels_sorted(names, width):
    """The general grouping: a sort of the fixed-width names (any number of channels)."""
    keys = np.ascontiguousarray(names[:, :width]).view(f"S{width}").ravel()
    uniq, inv = np.unique(keys, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(len(uniq) + 1))
    out = {}
    for k, name in enumerate(uniq):
        out[name.decode("utf-8", "replace")] = order[bounds[k]:bounds[k + 1]]
    return out


class LogReader:
    """Streams an LCM log file chunk by chunk. Iterate batches(); afterwards self.report says what was skipped."""

    def __init__(self, path: str, chunk_bytes: int = 8 << 20, progress: bool = False,
                 fingerprints: str | set[bytes] | None = "rigsync") -> None:
        """fingerprints: payload fingerprints an event not followed by a sync word must carry to be kept
        ("rigsync": every rigsync type; None: keep any such event)."""
        if fingerprints == "rigsync":
            fingerprints = set(lcm_type_by_fingerprint()) if rigsync.TYPES_DIR else None
        self.fingerprints = fingerprints
        self.path = path
        self.chunk_bytes = int(chunk_bytes)
        self.progress = progress
        self.report = LogReport(path)

    def batches(self, index: LogIndex | None = None) -> Iterator[EventBatch]:
        """EventBatch per chunk. index: a LogIndex; an empty one records where this pass found the events, a
        complete one recorded over the same unchanged file is replayed (no parse, no channel grouping)."""
        if index is not None and index.complete:
            if index.matches(self.path):
                yield from self._replay(index)
                return
            index = None                              # the file changed since it was recorded: parse again
        size = os.path.getsize(self.path)
        self.report = rep = LogReport(self.path)
        rep.file_bytes = size
        if index is not None:
            index.start(self.path)
        bar = _progress(size, self.progress, os.path.basename(self.path))
        pos = 0                 # file offset of the next byte not yet consumed
        with open(self.path, "rb") as f:
            src = _ChunkSource(f, size)
            while pos < size:
                buf = src.get(pos, self.chunk_bytes)
                nraw = len(buf)
                if nraw == 0:
                    break                            # the file was cut shorter while we read it
                at_eof = pos + nraw >= size
                consumed, offs, skips, trunc, need, h = _parse_chunk(buf, at_eof, self.fingerprints)
                for s, e in skips:
                    _add_skip(rep, pos + s, pos + e)
                if trunc is not None:
                    off, have, decl = trunc
                    rep.truncated = (pos + off, have, decl)
                if len(offs):
                    if h is None:
                        h = _gather_headers(buf, offs)
                    batch = EventBatch(buf, pos, offs, h[0], h[1], h[2], h[3])
                    rep.events += len(batch)
                    yield batch
                    if index is not None:
                        index.add(pos, nraw, offs, batch.channel_groups())
                    del batch
                del buf
                src.release()
                if consumed == 0:
                    if at_eof:
                        break
                    if need > self.chunk_bytes:
                        self.chunk_bytes = need      # one event larger than a chunk: read it whole
                        continue
                    # nothing usable in a whole chunk: drop it as corrupt, keep the last bytes for a sync word
                    consumed = max(1, nraw - 3)
                    _add_skip(rep, pos, pos + consumed)
                pos += consumed
                bar.update(consumed)
        bar.close()
        if index is not None:
            index.finish(rep)

    def _replay(self, index):
        self.report = LogReport(self.path)
        bar = _progress(index.report.file_bytes, self.progress, os.path.basename(self.path))
        done = 0
        with open(self.path, "rb") as f:
            src = _ChunkSource(f, index.report.file_bytes)
            for pos, nraw, offs, groups in index.records():
                buf = src.get(pos, nraw)
                h = _gather_headers(buf, offs)
                batch = EventBatch(buf, pos, offs, h[0], h[1], h[2], h[3])
                batch._channels = groups
                self.report.events += len(batch)
                yield batch
                del batch, buf
                src.release()
                end = min(pos + nraw, index.report.file_bytes)
                if end > done:
                    bar.update(end - done)
                    done = end
        bar.close()
        self.report = copy.deepcopy(index.report)


class _ChunkSource:
    """Chunks of the log as read-only uint8 arrays: a memory map of just that span (no copy of the bytes, no
    fresh pages to fault in), unmapped as soon as the batch is released so that resident memory stays one
    chunk whatever the log size; plain reads where the file cannot be mapped."""

    def __init__(self, f, size):
        self.f = f
        self.size = size
        self.map = None
        self.use_mmap = size > 0
        try:
            f.fileno()
        except (OSError, ValueError, io.UnsupportedOperation):
            self.use_mmap = False

    def get(self, pos, nbytes):
        nbytes = max(0, min(int(nbytes), self.size - pos))
        # a file cut shorter since the reader began would fault on the mapped pages past its end: read it
        if self.use_mmap and nbytes and os.fstat(self.f.fileno()).st_size >= pos + nbytes:
            start = pos - pos % mmap.ALLOCATIONGRANULARITY
            try:
                self.map = mmap.mmap(self.f.fileno(), pos + nbytes - start, offset=start, access=mmap.ACCESS_READ)
            except (OSError, ValueError):
                self.use_mmap = False            # e.g. a file system without mmap: fall back to reads
            else:
                return np.frombuffer(self.map, np.uint8, nbytes, pos - start)
        self.f.seek(pos)
        return np.frombuffer(self.f.read(nbytes), np.uint8)

    def release(self):
        """Unmaps the last chunk, unless the caller still holds arrays on it (then it goes with them)."""
        m, self.map = self.map, None
        if m is not None:
            try:
                m.close()
            except BufferError:
                pass


class LogIndex:
    """Where one pass over a log found its events (per chunk: file span, event offsets, channel groups),
    spooled to an anonymous temporary file (4 bytes per event, memory flat in the log size), so that a
    second pass over the same unchanged file reads the chunks without parsing them again."""

    def __init__(self) -> None:
        self._f = None
        self.complete = False
        self.report = None
        self._ident = None

    @staticmethod
    def _identity(path):
        st = os.stat(path)
        return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)

    def start(self, path: str) -> None:
        self.close()
        self._f = tempfile.TemporaryFile(prefix="rigsync_logindex_")
        self._ident = self._identity(path)
        self.complete = False

    def add(self, pos: int, nraw: int, offs: np.ndarray, groups: dict[str, np.ndarray]) -> None:
        names = list(groups)
        pickle.dump((int(pos), int(nraw), offs.astype(np.int32), names,
                     [groups[n].astype(np.int32) for n in names]), self._f, protocol=pickle.HIGHEST_PROTOCOL)

    def finish(self, report: LogReport) -> None:
        self.report = copy.deepcopy(report)
        self.complete = self._identity(report.path) == self._ident

    def matches(self, path: str) -> bool:
        return self.complete and self._identity(path) == self._ident

    def records(self) -> Iterator[tuple[int, int, np.ndarray, dict[str, np.ndarray]]]:
        """(file offset, bytes read, event offsets, {channel: indices}) per chunk, in file order."""
        self._f.seek(0)
        while True:
            try:
                pos, nraw, offs, names, idx = pickle.load(self._f)
            except EOFError:
                return
            yield pos, nraw, offs.astype(np.int64), {n: i.astype(np.intp) for n, i in zip(names, idx)}

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self.complete = False


def _add_skip(rep, s, e):
    if e <= s:
        return
    if rep.skipped and rep.skipped[-1][1] == s:
        rep.skipped[-1] = (rep.skipped[-1][0], e)
    else:
        rep.skipped.append((s, e))


_EVENT_HEADER_DTYPE = np.dtype([("sync", ">u4"), ("num", ">i8"), ("ts", ">i8"), ("cl", ">i4"), ("dl", ">i4")])


def _gather_headers(buf, offs):
    """Event number, timestamp, channel and data lengths at the given offsets (each header fully in buf)."""
    if len(offs) == 0:
        z = np.zeros(0, np.int64)
        return z, z, z, z
    win = np.lib.stride_tricks.as_strided(buf, shape=(len(buf) - EVENT_HEADER_BYTES + 1, EVENT_HEADER_BYTES),
                                          strides=(1, 1), writeable=False)
    h = win[offs].view(_EVENT_HEADER_DTYPE).ravel()
    return (h["num"].astype(np.int64), h["ts"].astype(np.int64), h["cl"].astype(np.int64),
            h["dl"].astype(np.int64))


_SYNC_LE_U32 = struct.unpack("<I", _SYNC_BYTES)[0]


class _Scratch:
    """A reusable boolean buffer for the sync scan (a fresh multi-MB array per chunk costs page faults)."""
    mask = np.zeros(0, bool)

    @classmethod
    def get(cls, n):
        if len(cls.mask) < n:
            cls.mask = np.empty(n, bool)
        return cls.mask[:n]


_SYNC_HI_LE_U16 = struct.unpack("<H", _SYNC_BYTES[:2])[0]


def _sync_candidates(buf):
    """Offsets of every sync word in buf, sorted: the first two bytes as a 16-bit compare at both byte
    alignments (half the memory traffic of four 32-bit passes), then the last two bytes checked at the hits."""
    n = len(buf)
    if n < 4:
        return np.zeros(0, np.int64)
    hits = []
    for a in (0, 1):
        h = buf[a:a + ((n - a) // 2) * 2].view("<u2")
        m = np.equal(h, _SYNC_HI_LE_U16, out=_Scratch.get(len(h)))
        hits.append(np.flatnonzero(m) * 2 + a)
    p = np.concatenate(hits)
    p = p[p + 4 <= n]
    p = p[(buf[p + 2] == _SYNC_BYTES[2]) & (buf[p + 3] == _SYNC_BYTES[3])]
    p.sort(kind="stable")                 # two sorted runs: a merge
    return p.astype(np.int64, copy=False)


def _parse_chunk_scan(buf, at_eof, fingerprints=None):
    """Finds the chain of valid events in buf.

    Returns (consumed, offsets, skips, truncated, need): bytes fully handled, event offsets, corrupt byte
    ranges (relative to buf), a truncated final event (only at EOF) and the size needed to see the next
    event whole when it does not fit in the chunk.
    """
    n = len(buf)
    cand = _sync_candidates(buf)
    skips = []
    if len(cand) == 0:
        if at_eof:
            if n:
                skips.append((0, n))
            return n, np.zeros(0, np.int64), skips, None, 0, None
        return 0, np.zeros(0, np.int64), skips, None, 0, None
    # header fields for every candidate (those too close to the end get length -1)
    full = cand[cand + EVENT_HEADER_BYTES <= n]
    cl = np.full(len(cand), -1, np.int64)
    dl = np.full(len(cand), -1, np.int64)
    if len(full):
        hnum, hts, c, d = _gather_headers(buf, full)
        cl[:len(full)] = c
        dl[:len(full)] = d
        hsrc = (full, hnum, hts, c, d)
    else:
        hsrc = None
    short = cand + EVENT_HEADER_BYTES > n          # the header runs past the chunk end (not a negative length)
    sane = (cl >= 1) & (cl <= MAX_CHANNEL_BYTES) & (dl >= 0) & (dl <= MAX_DATA_BYTES)
    nxt = cand + EVENT_HEADER_BYTES + cl + dl
    # fast path: a candidate is good when it is sane and the next candidate begins where it ends
    chain_ok = np.zeros(len(cand), bool)
    chain_ok[:-1] = sane[:-1] & (nxt[:-1] == cand[1:])
    accepted = []
    i = 0
    pos = 0
    ncand = len(cand)
    bad = np.flatnonzero(~chain_ok)
    while i < ncand:
        if cand[i] != pos:
            # bytes before this candidate hold no event
            if cand[i] > pos:
                skips.append((pos, int(cand[i])))
            pos = int(cand[i])
        # take the run of chained events from i up to the next bad one
        k = np.searchsorted(bad, i)
        j = int(bad[k]) if k < len(bad) else ncand
        if j > i:
            accepted.append(cand[i:j])
            pos = int(cand[j]) if j < ncand else int(nxt[j - 1])
            i = j
            continue
        # candidate i is not chained to the next one: decide by hand
        c = int(cand[i])
        if short[i]:                      # header runs past the chunk end
            if at_eof:
                return _finish_truncated(buf, accepted, skips, c, n - c, -1, hsrc)
            return _finish(accepted, skips, c, hsrc, EVENT_HEADER_BYTES)
        if not sane[i]:
            i += 1                        # sync word inside payload or a corrupt header: look further
            continue
        end = int(nxt[i])
        if end > n:
            if at_eof:
                # a truncated last event, unless a later candidate starts a valid chain (then it was corrupt)
                later = _first_valid_after(cand, sane, nxt, chain_ok, i, n)
                if later is None:
                    return _finish_truncated(buf, accepted, skips, c, n - c, end - c, hsrc)
                i = later
                continue
            later = _first_valid_after(cand, sane, nxt, chain_ok, i, n)
            if later is not None:
                i = later                 # a valid chain starts inside its declared span: corrupt length
                continue
            return _finish(accepted, skips, c, hsrc, end - c)
        if end == n and at_eof:
            accepted.append(np.array([c], np.int64))
            pos = n
            i += 1
            continue
        # the event fits but is not followed by a sync word (garbage after it, or a corrupt length)
        inner = _first_valid_after(cand, sane, nxt, chain_ok, i, end)
        if inner is not None:
            i = inner                     # a valid event starts inside its span: this header was corrupt
            continue
        if fingerprints is not None:
            d0 = c + EVENT_HEADER_BYTES + int(cl[i])
            if dl[i] < 8 or buf[d0:d0 + 8].tobytes() not in fingerprints:
                i += 1                    # an unchained event of no known type: garbage that looks like one
                continue
        accepted.append(np.array([c], np.int64))
        pos = end
        i += 1
        # advance to the first candidate at or after end
        i = max(i, int(np.searchsorted(cand, end)))
    # after the last candidate
    if pos < n:
        if at_eof:
            skips.append((pos, n))
            pos = n
        # else: the next chunk starts at pos (a sync word may straddle the chunk end)
    offs = np.concatenate(accepted) if accepted else np.zeros(0, np.int64)
    return pos, offs, skips, None, 0, _scan_headers(offs, hsrc)


def _walk_chain(buf, max_small=256):
    """Follows events header to header from the start of buf while each is followed by a sync word: large
    payloads (images) are hopped over, never scanned. Stops after max_small small events (the vectorised
    scan is faster for those), at the first doubt, or when the next event is not whole in buf."""
    n = len(buf)
    offs = []
    pos = 0
    small = 0
    unpack = _HDR.unpack_from
    while pos + EVENT_HEADER_BYTES <= n:
        sync, _, _, cl, dl = unpack(buf, pos)
        if sync != LCM_SYNC_WORD or not (1 <= cl <= MAX_CHANNEL_BYTES) or dl > MAX_DATA_BYTES:
            break
        end = pos + EVENT_HEADER_BYTES + cl + dl
        if end + 4 > n or struct.unpack_from(">I", buf, end)[0] != LCM_SYNC_WORD:
            break
        offs.append(pos)
        pos = end
        if dl < 4096:
            small += 1
            if small >= max_small:
                break
    return offs, pos


def _parse_chunk(buf, at_eof, fingerprints=None):
    """Events of buf: a header-to-header walk first (hops over big payloads), the vectorised scan after.

    Returns (consumed, offsets, skips, truncated, need, headers): headers are (event number, timestamp,
    channel length, data length) of the events where the scan had them at hand, else None."""
    walked, pos = _walk_chain(buf)
    if pos == 0:
        return _parse_chunk_scan(buf, at_eof, fingerprints)
    consumed, offs, skips, trunc, need, hdr = _parse_chunk_scan(buf[pos:], at_eof, fingerprints)
    walked = np.array(walked, np.int64)
    if hdr is not None:
        hw = _gather_headers(buf, walked)
        hdr = tuple(np.concatenate([a, b]) for a, b in zip(hw, hdr))
    offs = np.concatenate([walked, offs + pos])
    skips = [(a + pos, b + pos) for a, b in skips]
    if trunc is not None:
        trunc = (trunc[0] + pos, trunc[1], trunc[2])
    return consumed + pos, offs, skips, trunc, need, hdr


def _first_valid_after(cand, sane, nxt, chain_ok, i, limit):
    """Index of the first candidate after i, before limit, that starts a chain of two or ends the buffer."""
    j = i + 1
    while j < len(cand) and cand[j] < limit:
        if sane[j] and (chain_ok[j] or j == len(cand) - 1):
            return j
        j += 1
    return None


def _scan_headers(offs, hsrc):
    """Header fields of the accepted events when they are the first k candidates whose headers the scan read
    (a sorted subset of the candidates that ends at the k-th is exactly the first k); else None."""
    k = len(offs)
    if hsrc is None or k == 0:
        return None
    full, hnum, hts, cl, dl = hsrc
    if k <= len(full) and offs[-1] == full[k - 1]:
        return hnum[:k], hts[:k], cl[:k], dl[:k]
    return None


def _finish(accepted, skips, pos, hsrc, need):
    offs = np.concatenate(accepted) if accepted else np.zeros(0, np.int64)
    return pos, offs, skips, None, need, _scan_headers(offs, hsrc)


def _finish_truncated(buf, accepted, skips, c, have, declared, hsrc):
    offs = np.concatenate(accepted) if accepted else np.zeros(0, np.int64)
    return len(buf), offs, skips, (c, have, declared), 0, _scan_headers(offs, hsrc)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, enabled, desc):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, unit="B", unit_scale=True, desc=desc, leave=False)


# ---------------------------------------------------------------------------------------------------------------
# vectorised decode


def lcm_type_by_fingerprint() -> dict[bytes, type]:
    """{8-byte fingerprint: generated class} for every rigsync type."""
    rigsync.require_types()
    return {cls._get_packed_fingerprint(): cls for cls in (getattr(rigsync, n) for n in rigsync.LCM_TYPE_NAMES)}


def _type_class(typename):
    pkg, _, name = typename.rpartition(".")
    return getattr(rigsync, name)


def _fixed_fields(cls):
    """Numpy dtype fields of cls's fixed-layout prefix, and whether the whole type is fixed."""
    fields = []
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if dims is not None and any(not isinstance(d, int) for d in dims):
            return fields, False
        shape = tuple(dims) if dims else ()
        if tname in _PRIM_DTYPES:
            dt = np.dtype(_PRIM_DTYPES[tname])
        elif tname == "string":
            return fields, False
        else:
            sub, full = _fixed_fields(_type_class(tname))
            if not full:
                return fields, False
            dt = np.dtype(sub)
        fields.append((name, dt, shape) if shape else (name, dt))
    return fields, True


_NUMBER_TYPES = {int, float, bool}


def _tail_column(a, tname, count):
    """A tail field decoded for a whole block as the numpy column the per-message path would give (numbers as
    int64 / float64 / bool, equal-length number arrays 2-D), or None where that path keeps Python lists."""
    if tname == "boolean":
        return a[:, 0].astype(bool) if count is None else None
    if count is not None and count == 0:
        return None
    a = a.astype(np.int64 if a.dtype.kind in "iu" else np.float64)
    return a[:, 0] if count is None else a


class TypeDecoder:
    """Decodes many messages of one rigsync type at once: numpy for the fixed-layout prefix, lcm-gen for the rest."""

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.name = cls.__name__
        self.fingerprint = cls._get_packed_fingerprint()
        fields, self.fixed = _fixed_fields(cls)
        self.dtype = np.dtype([("_fingerprint", ">u8")] + fields)
        self.prefix_bytes = self.dtype.itemsize
        self.prefix_names = [f[0] for f in fields]
        self.tail_names = [n for n in cls.__slots__ if n not in self.prefix_names]
        self._fp_int = struct.unpack(">Q", self.fingerprint)[0]
        self.runs = leaf_runs(self.dtype)
        self.only_runs = {}

    def decode_rows(self, batch: EventBatch, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Structured array for the selected events, and the mask of events that decoded (fingerprint, size)."""
        lens = batch.data_lens[idx]
        ok = (lens == self.prefix_bytes) if self.fixed else (lens >= self.prefix_bytes)
        good = idx[ok]
        arr = batch.rows(good, self.prefix_bytes).view(self.dtype).ravel()
        fp_ok = arr["_fingerprint"] == self._fp_int
        if not fp_ok.all():
            arr = arr[fp_ok]
            ok[np.flatnonzero(ok)[~fp_ok]] = False
        return arr, ok

    def decode_tail(self, batch: EventBatch, idx: np.ndarray, fields: list[str] | None = None) -> dict[str, list]:
        """{field: list of values} for variable fields (strings, variable arrays), parsed from the end of the
        fixed prefix with struct; types with nested variable parts fall back to one lcm-gen decode each."""
        fields = self.tail_names if fields is None else fields
        plan = self._tail_plan()
        if plan and len(idx) > 8:
            out = self._decode_tail_grouped(batch, np.asarray(idx), fields, plan)
        else:
            out = self._decode_tail_each(batch, idx, fields, plan)
        for f, vals in out.items():         # plain numbers become numpy columns, equal-length number lists 2-D
            if isinstance(vals, np.ndarray) or not vals:
                continue
            types = set(map(type, vals))
            if types <= _NUMBER_TYPES:
                out[f] = np.array(vals)
            elif types == {list} and len(set(map(len, vals))) == 1 and vals[0] \
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals[0]):
                try:
                    a = np.array(vals)
                except ValueError:
                    continue
                if a.dtype.kind in "if" and a.ndim == 2:
                    out[f] = a
        return out

    def _decode_tail_grouped(self, batch, idx, fields, plan):
        """Messages of one length whose variable parts repeat the first one's layout are decoded as a block."""
        out = {f: [None] * len(idx) for f in fields}
        lens = batch.data_lens[idx]
        ulens = np.unique(lens)
        whole = len(ulens) == 1                 # one layout group may cover every message: columns direct
        for ln in ulens:
            pos = np.flatnonzero(lens == ln)
            gi = idx[pos]
            first = batch.data(gi[0])
            lay = _tail_layout(plan, first, self.prefix_bytes, self._prefix_ints(first))
            if lay is None:
                rest = pos
            else:
                fields_lay, checks = lay
                for o, code in self._dim_fields.values():
                    checks.append((o, first[o:o + np.dtype(code).itemsize]))
                # bytes needed: up to the end of the last requested field or layout check (not the image data
                # when only the metadata is asked for)
                need = max([o + len(w) for o, w in checks] + [0])
                for name, kind, count, off, size, tname in fields_lay:
                    if name in out:
                        need = max(need, max(o + n for o, n in off) if kind == "s" and off else
                                   (off + size if kind != "s" else 0))
                rows = batch.rows(gi, max(int(need), 1))
                ok = np.ones(len(gi), bool)
                for off, want in checks:
                    ok &= np.all(rows[:, off:off + len(want)] == np.frombuffer(want, np.uint8), axis=1)
                sel = np.flatnonzero(ok)
                r = rows[sel]
                direct = whole and len(sel) == len(idx)
                for name, kind, count, off, size, tname in fields_lay:
                    if name not in out:
                        continue
                    if direct and kind != "s" and tname != "byte":
                        a = np.ascontiguousarray(r[:, off:off + size]).view(kind)
                        col = _tail_column(a.astype(a.dtype.newbyteorder("=")), tname, count)
                        if col is not None:
                            out[name] = col
                            continue
                    if kind == "s":
                        strs = [np.ascontiguousarray(r[:, o:o + n]).view(f"S{max(n, 1)}").ravel() if n else
                                np.full(len(r), b"", "S1") for o, n in off]
                        dec = [[x.decode("utf-8", "replace") for x in a.tolist()] for a in strs]
                        vals = dec[0] if count is None else [list(t) for t in zip(*dec)] if dec else \
                            [[] for _ in range(len(r))]
                    elif tname == "byte":
                        vals = [bytes(x) for x in r[:, off:off + size]]
                    else:
                        a = np.ascontiguousarray(r[:, off:off + size]).view(kind)
                        a = a.astype(a.dtype.newbyteorder("="))
                        if tname == "boolean":
                            a = a.astype(bool)
                        vals = a[:, 0].tolist() if count is None else a.tolist()
                    if direct:
                        out[name] = list(vals)
                        continue
                    dst = out[name]
                    for k, v in zip(pos[sel].tolist(), vals):
                        dst[k] = v
                rest = pos[~ok]
            if len(rest):
                each = self._decode_tail_each(batch, idx[rest], fields, plan)
                for f in fields:
                    dst = out[f]
                    for k, v in zip(rest.tolist(), each[f]):
                        dst[k] = v
        return out

    def _decode_tail_each(self, batch, idx, fields, plan):
        out = {f: [] for f in fields}
        for i in idx:
            data = batch.data(i)
            vals = _decode_tail_fast(plan, data, self.prefix_bytes, self._prefix_ints(data)) if plan else None
            if vals is None:
                try:
                    m = self.cls.decode(data)
                    vals = {f: getattr(m, f) for f in fields}
                except Exception:       # noqa: BLE001  a payload that does not decode gives empty values
                    vals = {}
            for f in fields:
                out[f].append(vals.get(f))
        return out

    def _tail_plan(self):
        if not hasattr(self, "_plan"):
            plan = []
            names = list(self.cls.__slots__)
            for name, tname, dims in zip(self.cls.__slots__, self.cls.__typenames__, self.cls.__dimensions__):
                if name in self.prefix_names:
                    continue
                if dims is not None and len(dims) != 1:
                    plan = None
                    break
                if tname == "string":
                    kind = "s"
                elif tname in _PRIM_DTYPES:
                    kind = _PRIM_DTYPES[tname]
                else:
                    plan = None          # nested type in the tail
                    break
                plan.append((name, kind, None if dims is None else dims[0], tname))
            self._plan = plan
            # fixed prefix integer fields that tail dimensions refer to, with their offsets
            self._dim_fields = {}
            for d in (p[2] for p in (plan or []) if isinstance(p[2], str)):
                if d in self.prefix_names:
                    off = self.dtype.fields[d][1]
                    self._dim_fields[d] = (off, self.dtype.fields[d][0].str)
            del names
        return self._plan

    def _prefix_ints(self, data):
        vals = {}
        for d, (off, code) in self._dim_fields.items():
            vals[d] = int(np.frombuffer(data, code, 1, off)[0])
        return vals


def _tail_layout(plan, data, off, known):
    """Offsets of the tail fields as laid out in one message, and the (offset, bytes) that pin that layout
    (string lengths and prefix dimension fields), or None."""
    vals = dict(known)
    lay, checks = [], []
    try:
        for name, kind, dim, tname in plan:
            count = None if dim is None else (dim if isinstance(dim, int) else int(vals[dim]))
            if count is not None and count < 0:
                return None
            if kind == "s":
                spans = []
                for _ in range(1 if count is None else count):
                    (ln,) = struct.unpack_from(">I", data, off)
                    if ln < 1 or off + 4 + ln > len(data):
                        return None
                    checks.append((off, data[off:off + 4]))
                    spans.append((off + 4, ln - 1))
                    off += 4 + ln
                lay.append((name, "s", count, spans, 0, tname))
                vals[name] = None
            else:
                k = 1 if count is None else count
                size = np.dtype(kind).itemsize * k
                if off + size > len(data):
                    return None
                if any(p[2] == name for p in plan):      # a dimension of a later field: pin its value
                    checks.append((off, data[off:off + size]))
                    vals[name] = struct.unpack_from(">" + _STRUCT_CODES[kind], data, off)[0]
                lay.append((name, kind, count, off, size, tname))
                off += size
    except (KeyError, struct.error):
        return None
    return lay, checks


_STRUCT_CODES = {">i1": "b", ">i2": "h", ">i4": "i", ">i8": "q", ">f4": "f", ">f8": "d", ">u1": "B"}


def _decode_tail_fast(plan, data, off, known):
    """Tail fields from offset off: primitives, 1-D arrays and strings; None when the bytes do not fit."""
    vals = dict(known)
    try:
        for name, kind, dim, tname in plan:
            if dim is None:
                count = None
            else:
                count = dim if isinstance(dim, int) else int(vals[dim])
                if count < 0:
                    return None
            if kind == "s":
                def one():
                    nonlocal off
                    (ln,) = struct.unpack_from(">I", data, off)
                    s = data[off + 4:off + 4 + ln - 1].decode("utf-8", "replace")
                    if ln < 1 or off + 4 + ln > len(data):
                        raise ValueError("string overruns")
                    off += 4 + ln
                    return s
                vals[name] = one() if count is None else [one() for _ in range(count)]
            else:
                code = _STRUCT_CODES[kind]
                k = 1 if count is None else count
                size = struct.calcsize(">" + code) * k
                if off + size > len(data):
                    return None
                if tname == "byte":
                    vals[name] = bytes(data[off:off + size])
                    off += size
                    continue
                v = struct.unpack_from(f">{k}{code}", data, off)
                off += size
                if tname == "boolean":
                    v = tuple(bool(x) for x in v)
                vals[name] = v[0] if count is None else list(v)
    except (ValueError, KeyError, struct.error):
        return None
    return vals


_VEC3_UNITS = ("rad_s", "m_s2", "m_s", "rad", "m", "deg")


def _vector_names(name, n):
    if n == 4 and name.startswith("q_"):
        return [f"{name}_{c}" for c in "wxyz"]
    if n == 9 and name.startswith("cov_"):
        return [f"{name}_{r}{c}" for r in range(3) for c in range(3)]
    if n == 3:
        for u in _VEC3_UNITS:
            if name.endswith("_" + u):
                base = name[: -len(u) - 1]
                return [f"{base}_{c}_{u}" for c in "xyz"]
        return [f"{name}_{c}" for c in "xyz"]
    return [f"{name}_{k}" for k in range(n)]


def flatten(arr: np.ndarray, prefix: str = "") -> dict[str, np.ndarray]:
    """Ordered {column: native numpy array} from a structured array; header fields keep their own names."""
    cols = collections.OrderedDict()
    for name in arr.dtype.names:
        if name == "_fingerprint":
            continue
        a = arr[name]
        if a.dtype.names:
            sub = flatten(a, "" if name == "header" else prefix + name + "_")
            cols.update(sub)
            continue
        native = a.astype(a.dtype.newbyteorder("="))
        if native.ndim == 1:
            cols[prefix + name] = native
        else:
            flat = native.reshape(len(native), -1)
            for k, cname in enumerate(_vector_names(prefix + name, flat.shape[1])):
                cols[cname] = flat[:, k].copy()
    return cols


def leaf_runs(dtype: np.dtype, keep: set[str] | None = None) -> list[tuple[int, np.dtype, list[str]]]:
    """Column layout of a packed structured dtype: runs of same-typed contiguous leaves.

    Returns [(offset, base dtype, [column names])]; a run is decoded with one slice, one byte swap.
    keep: top-level fields to include (default all).
    """
    leaves = []

    def walk(dt, base, prefix):
        for name in dt.names:
            if name == "_fingerprint" or (base == 0 and keep is not None and name not in keep):
                continue
            fdt, off = dt.fields[name][:2]
            if fdt.names:
                walk(fdt, base + off, "" if name == "header" else prefix + name + "_")
                continue
            if fdt.subdtype is not None:
                bdt, shape = fdt.subdtype
                cnt = int(np.prod(shape))
                names = _vector_names(prefix + name, cnt)
            else:
                bdt, cnt, names = fdt, 1, [prefix + name]
            for k in range(cnt):
                leaves.append((base + off + k * bdt.itemsize, bdt, names[k]))

    walk(dtype, 0, "")
    runs = []
    for off, bdt, name in leaves:
        if runs and runs[-1][1] == bdt and runs[-1][0] + len(runs[-1][2]) * bdt.itemsize == off:
            runs[-1][2].append(name)
        else:
            runs.append((off, bdt, [name]))
    return runs


def flatten_rows(rows: np.ndarray, runs: list[tuple[int, np.dtype, list[str]]]) -> dict[str, np.ndarray]:
    """Ordered {column: native array} from (n, size) uint8 rows: each run read once, swapped into a (k, n)
    native block whose rows are the columns."""
    cols = collections.OrderedDict()
    n, size = rows.shape
    rows = np.ascontiguousarray(rows)
    for off, bdt, names in runs:
        k = len(names)
        out = np.empty((k, n), bdt.newbyteorder("="))
        if n:                                   # no rows (none decoded): empty columns, no view of no buffer
            out[...] = np.ndarray(buffer=rows, offset=off, shape=(k, n), strides=(bdt.itemsize, size), dtype=bdt)
        for j, name in enumerate(names):
            cols[name] = out[j]
    return cols


class ChannelDecoder:
    """Per-channel decode of batches into column dicts; finds each channel's type from its first fingerprint."""

    def __init__(self, tail: bool = True) -> None:
        self.by_fp = lcm_type_by_fingerprint()
        self.decoders = {}
        self.channel_type = {}
        self.undecodable = collections.Counter()   # channel -> events that matched no type / bad size
        self.tail = tail

    def type_of(self, batch: EventBatch, channel: str, idx: np.ndarray) -> type | None:
        if channel not in self.channel_type:
            cls = None
            for i in idx[:16]:
                o = int(batch.data_offsets[i])
                fp = batch.buf[o:o + 8].tobytes()
                cls = self.by_fp.get(fp)
                if cls is not None:
                    break
            self.channel_type[channel] = cls
            if cls is not None and cls not in self.decoders:
                self.decoders[cls] = TypeDecoder(cls)
        return self.channel_type[channel]

    def decode(self, batch: EventBatch, channel: str, idx: np.ndarray, skip_tail: tuple[str, ...] = (),
               only: list[str] | None = None) -> tuple[dict[str, np.ndarray] | None, type | None]:
        """(columns dict, type class) for the events idx of channel in batch; None when the type is unknown.
        only: top-level fields to decode (e.g. ["header"]); default every field."""
        cls = self.type_of(batch, channel, idx)
        if cls is None:
            self.undecodable[channel] += len(idx)
            return None, None
        dec = self.decoders[cls]
        arr, ok = dec.decode_rows(batch, idx)
        if not ok.all():
            self.undecodable[channel] += int((~ok).sum())
        cols = collections.OrderedDict()
        cols["log_t_us"] = batch.timestamps_us[idx[ok]]
        if only is not None:
            key = tuple(only)
            runs = dec.only_runs.get(key)
            if runs is None:
                runs = dec.only_runs[key] = leaf_runs(dec.dtype, set(only))
            cols.update(flatten_rows(arr.view(np.uint8).reshape(len(arr), arr.dtype.itemsize), runs))
            return cols, cls
        cols.update(flatten_rows(arr.view(np.uint8).reshape(len(arr), arr.dtype.itemsize), dec.runs))
        if self.tail and dec.tail_names:
            want = [f for f in dec.tail_names if f not in skip_tail]
            if want:
                for f, vals in dec.decode_tail(batch, idx[ok], want).items():
                    # a field named like a header column (health_t.sync: the service's state) must not hide the
                    # header's: it gets the prefix msg_
                    cols["msg_" + f if f in cols else f] = vals
        return cols, cls


def read_log(path: str, channels: list[str] | None = None, progress: bool = False,
             skip_tail: tuple[str, ...] = ("data",)
             ) -> tuple[dict[str, dict[str, np.ndarray]], LogReport, ChannelDecoder]:
    """Whole log into memory as {channel: {column: array}} (for tests and small logs), plus the LogReport."""
    rd = LogReader(path, progress=progress)
    dec = ChannelDecoder()
    parts = collections.defaultdict(list)
    for batch in rd.batches():
        for ch, idx in batch.channel_groups().items():
            if channels is not None and ch not in channels:
                continue
            cols, _ = dec.decode(batch, ch, idx, skip_tail=skip_tail)
            if cols is not None and len(cols["log_t_us"]):
                parts[ch].append(cols)
    out = {ch: concat_columns(p) for ch, p in parts.items()}
    return out, rd.report, dec


def concat_columns(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    out = collections.OrderedDict()
    for k in parts[0]:
        vals = [p[k] for p in parts]
        if all(isinstance(v, np.ndarray) for v in vals) and len({v.shape[1:] for v in vals}) == 1:
            out[k] = np.concatenate(vals)
        else:
            # a variable-length field comes as a 2-D array from a batch whose rows all have one length, as a
            # list of rows from another: rows (lists) then
            out[k] = [x for v in vals for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    return out


def iter_messages(path: str, channels: list[str] | None = None) -> Iterator[tuple[str, int, object]]:
    """(channel, log_t_us, message object) for every decodable event, lcm-gen decode (for low-rate channels)."""
    rd = LogReader(path)
    by_fp = lcm_type_by_fingerprint()
    for batch in rd.batches():
        groups = batch.channel_groups()
        names = {}
        for ch, idx in groups.items():
            for i in idx:
                names[int(i)] = ch
        for i in range(len(batch)):
            ch = names[i]
            if channels is not None and ch not in channels:
                continue
            data = batch.data(i)
            cls = by_fp.get(data[:8])
            if cls is None:
                continue
            try:
                msg = cls.decode(data)
            except Exception:               # noqa: BLE001
                continue
            yield ch, int(batch.timestamps_us[i]), msg
