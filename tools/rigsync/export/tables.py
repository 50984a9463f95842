"""Parquet and CSV export: one table per channel, SI columns with units in their names, t_ns first."""
from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    from . import ExportContext

ROWS_PER_GROUP = 1 << 16
PENDING_BYTES = 16 << 20          # per channel: rows waiting for their row group
STAT_COLUMNS = ("t_ns", "t_ns_online", "t_host_ns", "t_dev", "seq", "log_t_us")


def _safe(channel):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in channel)


_ARROW_NUMBER = {np.dtype(t): f() for t, f in (
    (np.int8, pa.int8), (np.int16, pa.int16), (np.int32, pa.int32), (np.int64, pa.int64), (np.uint8, pa.uint8),
    (np.uint16, pa.uint16), (np.uint32, pa.uint32), (np.uint64, pa.uint64), (np.float32, pa.float32),
    (np.float64, pa.float64))}


def _np_to_arrow(v):
    """A 1-D numpy column as an Arrow array without pa.array (whose first call imports pandas, half a second
    of every export): the numbers' buffer is shared, booleans are packed to bits."""
    v = np.ascontiguousarray(v)
    if v.dtype == np.bool_:
        bits = np.packbits(v, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), len(v), [None, pa.py_buffer(bits)])
    t = _ARROW_NUMBER.get(v.dtype)
    if t is None:
        return pa.array(v)
    return pa.Array.from_buffers(t, len(v), [None, pa.py_buffer(v)])


def _validity(vals):
    valid = np.fromiter((x is not None for x in vals), bool, len(vals))
    if valid.all():
        return None, 0
    return pa.py_buffer(np.packbits(valid, bitorder="little")), int(len(vals) - valid.sum())


def _strings_to_arrow(vals, binary):
    """str (or bytes) values, None for missing, as an Arrow string (binary) array."""
    enc = [b"" if x is None else (x if binary else x.encode("utf-8")) for x in vals]
    offsets = np.zeros(len(enc) + 1, np.int64)
    np.cumsum(np.fromiter(map(len, enc), np.int64, len(enc)), out=offsets[1:])
    if offsets[-1] >= 2 ** 31:
        return None
    valid, nulls = _validity(vals)
    return pa.Array.from_buffers(pa.binary() if binary else pa.string(), len(enc),
                                 [valid, pa.py_buffer(offsets.astype(np.int32)), pa.py_buffer(b"".join(enc))],
                                 null_count=nulls)


def _py_to_arrow(vals):
    """Python values (strings, bytes, lists of strings or numbers; None where missing) as the Arrow array
    pa.array would give, built from buffers; None for anything else (the caller falls back to pa.array)."""
    types = set(map(type, vals)) - {type(None)}
    if not types or len(types) > 1:
        return None
    (t,) = types
    if t is str or t is bytes:
        return _strings_to_arrow(vals, t is bytes)
    if t is list or t is tuple:
        if any(x is None for x in vals):
            return None
        flat = [y for x in vals for y in x]
        inner = set(map(type, flat))
        if not flat:
            child = pa.nulls(0)                 # every list empty: pa.array's list<null>
        elif inner == {str}:
            child = _strings_to_arrow(flat, False)
        elif inner and inner <= {int, float}:
            a = np.array(flat)
            child = _np_to_arrow(a) if a.dtype in (np.int64, np.float64) else None
        elif inner == {bool}:
            child = _np_to_arrow(np.array(flat, bool))
        else:
            return None                     # mixed or nested values: pa.array decides
        if child is None:
            return None
        offsets = np.zeros(len(vals) + 1, np.int32)
        np.cumsum(np.fromiter(map(len, vals), np.int64, len(vals)), out=offsets[1:])
        return pa.ListArray.from_arrays(_np_to_arrow(offsets), child)
    return None


def _plain(x):
    """Nested LCM structs (tag detections in tag_detections_t, ...) as plain dicts and lists, which Arrow
    stores as structs and lists and JSON writes as objects."""
    if hasattr(x, "__slots__") and hasattr(x, "_get_packed_fingerprint"):
        return {k: _plain(getattr(x, k)) for k in x.__slots__}
    if isinstance(x, (list, tuple)):
        return [_plain(y) for y in x]
    return x


def _to_arrow(cols):
    arrays, names = [], []
    for k, v in cols.items():
        if isinstance(v, np.ndarray) and v.ndim == 2:
            arrays.append(pa.FixedSizeListArray.from_arrays(_np_to_arrow(v.ravel()), v.shape[1]))
        elif isinstance(v, np.ndarray):
            arrays.append(_np_to_arrow(v))
        else:
            a = _py_to_arrow(v) if len(v) else None
            if a is None:
                a = pa.array([_plain(list(x)) if isinstance(x, (list, tuple)) else _plain(x) for x in v])
            arrays.append(a)
        names.append(k)
    return pa.Table.from_arrays(arrays, names=names)


def _cols_bytes(cols):
    """Memory held by a column dict (numpy buffers, and a rough 64 bytes per Python value)."""
    return sum(v.nbytes if isinstance(v, np.ndarray) else 64 * len(v) for v in cols.values())


class ParquetWriter:
    """out/parquet/<channel>.parquet, written in row groups as the log streams past."""

    def __init__(self, out: str, ctx: ExportContext) -> None:
        self.out = out
        self.ctx = ctx
        os.makedirs(out, exist_ok=True)
        self.writers = {}
        self.pending = {}
        self.pending_rows = {}
        self.pending_bytes = {}

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        self.pending.setdefault(channel, []).append((type_name, cols))
        self.pending_rows[channel] = self.pending_rows.get(channel, 0) + len(cols["t_ns"])
        self.pending_bytes[channel] = self.pending_bytes.get(channel, 0) + _cols_bytes(cols)
        # a row group every ROWS_PER_GROUP rows, sooner for wide rows: what waits stays bounded in bytes too
        if self.pending_rows[channel] >= ROWS_PER_GROUP or self.pending_bytes[channel] >= PENDING_BYTES:
            self._flush(channel)

    def _flush(self, channel):
        parts = self.pending.pop(channel, [])
        self.pending_rows[channel] = 0
        self.pending_bytes[channel] = 0
        if not parts:
            return
        table = pa.concat_tables([_to_arrow(c) for _, c in parts], promote_options="permissive")
        w = self.writers.get(channel)
        if w is None:
            meta = {b"rigsync.channel": channel.encode(), b"rigsync.type": parts[0][0].encode(),
                    b"rigsync.times": self.ctx_note().encode()}
            schema = table.schema.with_metadata(meta)
            # dictionary pages only where values repeat (flags, states, strings), not for measurements
            dict_cols = [f.name for f in schema if not pa.types.is_floating(f.type)
                         and f.name not in ("t_ns", "t_ns_online", "t_host_ns", "t_dev", "seq", "log_t_us")]
            # min/max statistics where readers filter on them (the times, the sequence); on every measurement
            # column they would cost a quarter of the write time and serve no query
            stat_cols = [f.name for f in schema if f.name in STAT_COLUMNS]
            w = pq.ParquetWriter(os.path.join(self.out, _safe(channel) + ".parquet"), schema,
                                 compression="snappy", use_dictionary=dict_cols, write_statistics=stat_cols)
            self.writers[channel] = w
        w.write_table(table.cast(w.schema))

    def ctx_note(self) -> str:
        from . import TIME_NOTE
        return TIME_NOTE

    def close(self, manifest: dict) -> None:
        for ch in list(self.pending):
            self._flush(ch)
        for w in self.writers.values():
            w.close()
        with open(os.path.join(self.out, "channels.json"), "w") as f:
            json.dump({ch: _safe(ch) + ".parquet" for ch in self.writers}, f, indent=2)


def _csv_text(v):
    """A variable-length or nested cell as text: lists ';'-joined, nested structs as one JSON value."""
    if v is None:
        return None
    if isinstance(v, (list, tuple)) and any(hasattr(x, "_get_packed_fingerprint") for x in v):
        return json.dumps(_plain(list(v)), separators=(",", ":"))
    if isinstance(v, (list, tuple, np.ndarray)):
        return ";".join(str(x) for x in v)
    return str(v)


def _csv_strings(vals):
    """Text cells as an Arrow string array (without pa.array: its first call imports pandas)."""
    a = _strings_to_arrow(vals, False)
    return a if a is not None else pa.array(vals, pa.large_string())


class CsvWriter:
    """out/csv/<channel>.csv with a header row, written by pyarrow's CSV writer (its quoting and its shortest
    round-trip numbers); vector fields and variable-length fields as ';'-joined cells, nested structs as JSON."""

    def __init__(self, out: str, ctx: ExportContext) -> None:
        self.out = out
        os.makedirs(out, exist_ok=True)
        self.files = {}             # channel -> (file, pyarrow CSVWriter, schema)

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        import pyarrow.csv as pcsv
        arrays = {}
        for k, v in cols.items():
            if isinstance(v, np.ndarray) and v.ndim == 2:
                arrays[k] = _csv_strings([";".join(map(repr, r)) for r in v.tolist()])
            elif isinstance(v, np.ndarray):
                # float32 as the float64 it widens to: read back as float64, it is the same number
                arrays[k] = _np_to_arrow(v.astype(np.int8) if v.dtype.kind == "b" else
                                         v.astype(np.float64) if v.dtype == np.float32 else v)
            else:
                arrays[k] = _csv_strings([_csv_text(x) for x in v])
        table = pa.table(arrays)
        ent = self.files.get(channel)
        if ent is None:
            f = open(os.path.join(self.out, _safe(channel) + ".csv"), "wb")
            w = pcsv.CSVWriter(f, table.schema, write_options=pcsv.WriteOptions(quoting_style="needed"))
            ent = self.files[channel] = (f, w, table.schema)
        ent[1].write_table(table.cast(ent[2]))

    def close(self, manifest: dict) -> None:
        for f, w, _ in self.files.values():
            w.close()
            f.close()
