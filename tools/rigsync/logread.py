"""Streaming LCM log reader with bounded memory, corruption resync and vectorised decode of rigsync types."""
import collections
import os
import struct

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

    def __init__(self, path):
        self.path = path
        self.file_bytes = 0
        self.events = 0
        self.skipped = []        # (start_offset, end_offset) of byte ranges that held no valid event
        self.truncated = None    # (offset, bytes_present, bytes_declared) of an incomplete last event

    @property
    def skipped_bytes(self):
        return sum(e - s for s, e in self.skipped)

    def summary(self):
        lines = [f"{self.path}: {self.events} events, {self.file_bytes} bytes"]
        for s, e in self.skipped:
            lines.append(f"  skipped corrupt bytes {s}..{e} ({e - s} bytes)")
        if self.truncated:
            off, have, want = self.truncated
            lines.append(f"  truncated last event at byte {off}: {have} of {want} bytes present")
        return "\n".join(lines)

    def as_dict(self):
        return {"file_bytes": self.file_bytes, "events": self.events,
                "skipped": [[int(s), int(e)] for s, e in self.skipped],
                "truncated": list(self.truncated) if self.truncated else None}


class EventBatch:
    """Events parsed out of one chunk of the file; data stays in the chunk buffer (no per-event objects)."""

    def __init__(self, buf, file_offset, offsets, event_nums, timestamps_us, chan_lens, data_lens):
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

    def channel_groups(self):
        """{channel name: index array into this batch}, vectorised (one gather of the channel bytes)."""
        if self._channels is None:
            n = len(self.offsets)
            out = {}
            if n:
                width = int(self.chan_lens.max())
                starts = self.offsets + EVENT_HEADER_BYTES
                cols = np.arange(width)
                idx = starts[:, None] + cols[None, :]
                np.minimum(idx, len(self.buf) - 1, out=idx)
                names = self.buf[idx]
                names[cols[None, :] >= self.chan_lens[:, None]] = 0
                keys = np.ascontiguousarray(names).view(f"S{width}").ravel()
                uniq, inv = np.unique(keys, return_inverse=True)
                order = np.argsort(inv, kind="stable")
                bounds = np.searchsorted(inv[order], np.arange(len(uniq) + 1))
                for k, name in enumerate(uniq):
                    out[name.decode("utf-8", "replace")] = order[bounds[k]:bounds[k + 1]]
            self._channels = out
        return self._channels

    def data(self, i):
        """Bytes of event i's payload."""
        o = int(self.data_offsets[i])
        return self.buf[o:o + int(self.data_lens[i])].tobytes()

    def rows(self, idx, nbytes):
        """(len(idx), nbytes) uint8 array: the first nbytes of each selected payload (caller checks lengths)."""
        if len(idx) == 0:
            return np.zeros((0, nbytes), np.uint8)
        win = np.lib.stride_tricks.as_strided(self.buf, shape=(len(self.buf) - nbytes + 1, nbytes),
                                              strides=(1, 1), writeable=False)
        return win[self.data_offsets[idx]]


class LogReader:
    """Streams an LCM log file chunk by chunk. Iterate batches(); afterwards self.report says what was skipped."""

    def __init__(self, path, chunk_bytes=8 << 20, progress=False, fingerprints="rigsync"):
        """fingerprints: payload fingerprints an event not followed by a sync word must carry to be kept
        ("rigsync": every rigsync type; None: keep any such event)."""
        if fingerprints == "rigsync":
            fingerprints = set(lcm_type_by_fingerprint()) if rigsync.TYPES_DIR else None
        self.fingerprints = fingerprints
        self.path = path
        self.chunk_bytes = int(chunk_bytes)
        self.progress = progress
        self.report = LogReport(path)

    def batches(self):
        size = os.path.getsize(self.path)
        self.report = rep = LogReport(self.path)
        rep.file_bytes = size
        bar = _progress(size, self.progress, os.path.basename(self.path))
        pos = 0                 # file offset of the next byte not yet consumed
        with open(self.path, "rb") as f:
            while pos < size:
                f.seek(pos)
                raw = f.read(self.chunk_bytes)
                buf = np.frombuffer(raw, np.uint8)
                at_eof = pos + len(raw) >= size
                consumed, offs, skips, trunc, need = _parse_chunk(buf, at_eof, self.fingerprints)
                for s, e in skips:
                    _add_skip(rep, pos + s, pos + e)
                if trunc is not None:
                    off, have, decl = trunc
                    rep.truncated = (pos + off, have, decl)
                if len(offs):
                    h = _gather_headers(buf, offs)
                    batch = EventBatch(buf, pos, offs, h[0], h[1], h[2], h[3])
                    rep.events += len(batch)
                    yield batch
                if consumed == 0:
                    if at_eof:
                        break
                    if need > self.chunk_bytes:
                        self.chunk_bytes = need      # one event larger than a chunk: read it whole
                        continue
                    # nothing usable in a whole chunk: drop it as corrupt, keep the last bytes for a sync word
                    consumed = max(1, len(raw) - 3)
                    _add_skip(rep, pos, pos + consumed)
                pos += consumed
                bar.update(consumed)
        bar.close()


def _add_skip(rep, s, e):
    if e <= s:
        return
    if rep.skipped and rep.skipped[-1][1] == s:
        rep.skipped[-1] = (rep.skipped[-1][0], e)
    else:
        rep.skipped.append((s, e))


def _gather_headers(buf, offs):
    idx = offs[:, None] + np.arange(4, EVENT_HEADER_BYTES)[None, :]
    h = np.ascontiguousarray(buf[idx])
    num = h[:, 0:8].copy().view(">i8").ravel().astype(np.int64)
    ts = h[:, 8:16].copy().view(">i8").ravel().astype(np.int64)
    cl = h[:, 16:20].copy().view(">i4").ravel().astype(np.int64)
    dl = h[:, 20:24].copy().view(">i4").ravel().astype(np.int64)
    return num, ts, cl, dl


def _sync_candidates(buf):
    n = len(buf)
    if n < 4:
        return np.zeros(0, np.int64)
    m = buf[:n - 3] == 0xED
    m &= buf[1:n - 2] == 0xA1
    m &= buf[2:n - 1] == 0xDA
    m &= buf[3:n] == 0x01
    return np.flatnonzero(m).astype(np.int64)


def _parse_chunk(buf, at_eof, fingerprints=None):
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
            return n, np.zeros(0, np.int64), skips, None, 0
        return 0, np.zeros(0, np.int64), skips, None, 0
    # header fields for every candidate (those too close to the end get length -1)
    full = cand[cand + EVENT_HEADER_BYTES <= n]
    cl = np.full(len(cand), -1, np.int64)
    dl = np.full(len(cand), -1, np.int64)
    if len(full):
        _, _, c, d = _gather_headers(buf, full)
        cl[:len(full)] = c
        dl[:len(full)] = d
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
        if cl[i] < 0:                     # header runs past the chunk end
            if at_eof:
                return _finish_truncated(buf, accepted, skips, c, n - c, -1)
            return _finish(accepted, skips, c, 0, EVENT_HEADER_BYTES)
        if not sane[i]:
            i += 1                        # sync word inside payload or a corrupt header: look further
            continue
        end = int(nxt[i])
        if end > n:
            if at_eof:
                # a truncated last event, unless a later candidate starts a valid chain (then it was corrupt)
                later = _first_valid_after(cand, sane, nxt, chain_ok, i, n)
                if later is None:
                    return _finish_truncated(buf, accepted, skips, c, n - c, end - c)
                i = later
                continue
            later = _first_valid_after(cand, sane, nxt, chain_ok, i, n)
            if later is not None:
                i = later                 # a valid chain starts inside its declared span: corrupt length
                continue
            return _finish(accepted, skips, c, 0, end - c)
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
    return pos, offs, skips, None, 0


def _first_valid_after(cand, sane, nxt, chain_ok, i, limit):
    """Index of the first candidate after i, before limit, that starts a chain of two or ends the buffer."""
    j = i + 1
    while j < len(cand) and cand[j] < limit:
        if sane[j] and (chain_ok[j] or j == len(cand) - 1):
            return j
        j += 1
    return None


def _finish(accepted, skips, pos, _unused, need):
    offs = np.concatenate(accepted) if accepted else np.zeros(0, np.int64)
    return pos, offs, skips, None, need


def _finish_truncated(buf, accepted, skips, c, have, declared):
    offs = np.concatenate(accepted) if accepted else np.zeros(0, np.int64)
    return len(buf), offs, skips, (c, have, declared), 0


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


def lcm_type_by_fingerprint():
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


class TypeDecoder:
    """Decodes many messages of one rigsync type at once: numpy for the fixed-layout prefix, lcm-gen for the rest."""

    def __init__(self, cls):
        self.cls = cls
        self.name = cls.__name__
        self.fingerprint = cls._get_packed_fingerprint()
        fields, self.fixed = _fixed_fields(cls)
        self.dtype = np.dtype([("_fingerprint", ">u8")] + fields)
        self.prefix_bytes = self.dtype.itemsize
        self.prefix_names = [f[0] for f in fields]
        self.tail_names = [n for n in cls.__slots__ if n not in self.prefix_names]
        self._fp_int = struct.unpack(">Q", self.fingerprint)[0]

    def decode_rows(self, batch, idx):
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

    def decode_tail(self, batch, idx, fields=None):
        """{field: list of values} for variable fields (strings, variable arrays), one lcm-gen decode each."""
        fields = self.tail_names if fields is None else fields
        out = {f: [] for f in fields}
        for i in idx:
            try:
                m = self.cls.decode(batch.data(i))
            except Exception:           # noqa: BLE001  a payload that does not decode gives empty values
                m = None
            for f in fields:
                out[f].append(getattr(m, f) if m is not None else None)
        return out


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


def flatten(arr, prefix=""):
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


class ChannelDecoder:
    """Per-channel decode of batches into column dicts; finds each channel's type from its first fingerprint."""

    def __init__(self, tail=True):
        self.by_fp = lcm_type_by_fingerprint()
        self.decoders = {}
        self.channel_type = {}
        self.undecodable = collections.Counter()   # channel -> events that matched no type / bad size
        self.tail = tail

    def type_of(self, batch, channel, idx):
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

    def decode(self, batch, channel, idx, skip_tail=()):
        """(columns dict, type class) for the events idx of channel in batch; None when the type is unknown."""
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
        cols.update(flatten(arr))
        if self.tail and dec.tail_names:
            want = [f for f in dec.tail_names if f not in skip_tail]
            if want:
                for f, vals in dec.decode_tail(batch, idx[ok], want).items():
                    cols[f] = vals
        return cols, cls


def read_log(path, channels=None, progress=False, skip_tail=("data",)):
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


def concat_columns(parts):
    out = collections.OrderedDict()
    for k in parts[0]:
        vals = [p[k] for p in parts]
        if isinstance(vals[0], np.ndarray):
            out[k] = np.concatenate(vals)
        else:
            out[k] = [v for p in vals for v in p]
    return out


def iter_messages(path, channels=None):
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
