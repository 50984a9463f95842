"""A campaign dataset: many logs' exports as one hive-partitioned Parquet table per channel.

Layout: DIR/campaign=NAME/run=NAME/channel=NAME/part-0.parquet (the per-run parquet export of that channel, the
partition values only in the path). One schema per channel across the dataset: the first run that brings a
channel fixes it (DIR/_schemas/CHANNEL.arrow); a run whose channel has another schema is refused with the
columns that differ. DuckDB, Spark, Dask or pyarrow read the files as they are (hive partitioning);
`rigsync query DIR SQL` opens one view per channel."""
from __future__ import annotations

import os
import re
import shutil
import tempfile

SCHEMAS = "_schemas"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def _check_name(what: str, v: str) -> str:
    if not _NAME.match(v or ""):
        raise ValueError(f"{what} {v!r}: use letters, digits, '_', '-' and '.' only (it names a folder "
                         f"{what}=VALUE of the dataset)")
    return v


def run_name(log: str) -> str:
    """The default run name: the log's file name without its extension, made folder-safe."""
    stem = os.path.splitext(os.path.basename(log))[0]
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", stem) or "run"


def channel_dir(channel: str) -> str:
    from .export.tables import _safe
    return _safe(channel)


def _schema_path(root: str, channel: str) -> str:
    return os.path.join(root, SCHEMAS, channel_dir(channel) + ".arrow")


def _read_schema(path: str):
    import pyarrow as pa
    with open(path, "rb") as f:
        return pa.ipc.read_schema(pa.py_buffer(f.read()))


def _schema_diff(a, b) -> str:
    fa = {f.name: str(f.type) for f in a}
    fb = {f.name: str(f.type) for f in b}
    parts = []
    for n in sorted(set(fa) | set(fb)):
        if fa.get(n) != fb.get(n):
            parts.append(f"{n}: dataset {fa.get(n, 'absent')}, this log {fb.get(n, 'absent')}")
    return "; ".join(parts[:8]) or "column order differs"


def append(log: str, root: str, campaign: str, run: str | None = None, overwrite: bool = False,
           refit: bool = True, progress: bool = False, channels: set[str] | None = None) -> dict:
    """Exports `log` (parquet, re-fitted) into the dataset at root as campaign/run; returns
    {"campaign", "run", "channels": {channel: rows}, "path"}. All or nothing: the run's folder appears whole
    or not at all; nothing of the dataset changes when a schema conflicts."""
    import pyarrow.parquet as pq

    from . import export as ex
    run = _check_name("run", run or run_name(log))
    _check_name("campaign", campaign)
    if os.path.exists(root) and not os.path.isdir(root):
        raise ValueError(f"dataset {root}: exists and is not a folder")
    os.makedirs(os.path.join(root, SCHEMAS), exist_ok=True)
    dest = os.path.join(root, f"campaign={campaign}", f"run={run}")
    if os.path.exists(dest) and not overwrite:
        raise ValueError(f"dataset {root}: campaign {campaign} already has run {run} ({dest}); "
                         "give another --run or --overwrite")
    tmp = tempfile.mkdtemp(prefix=".staging-", dir=root)
    try:
        ex.export(log, os.path.join(tmp, "export"), ["parquet"], refit=refit, progress=progress, channels=channels)
        src = os.path.join(tmp, "export", "parquet")
        staged = os.path.join(tmp, "run")
        new_schemas = {}
        rows = {}
        for fn in sorted(os.listdir(src)):
            if not fn.endswith(".parquet"):
                continue
            t = pq.read_table(os.path.join(src, fn))
            meta = t.schema.metadata or {}
            ch = meta.get(b"rigsync.channel", fn[:-8].encode()).decode()
            plain = t.schema.remove_metadata()
            sp = _schema_path(root, ch)
            if os.path.exists(sp):
                have = _read_schema(sp)
                if not have.equals(plain):
                    raise ValueError(f"dataset {root}: channel {ch} of {log} has another schema than the "
                                     f"dataset's ({_schema_diff(have, plain)}); export it into another dataset")
            else:
                new_schemas[ch] = plain
            d = os.path.join(staged, f"channel={channel_dir(ch)}")
            os.makedirs(d)
            shutil.move(os.path.join(src, fn), os.path.join(d, "part-0.parquet"))
            rows[ch] = t.num_rows
        if not rows:
            raise ValueError(f"{log}: no channel to export")
        for ch, s in new_schemas.items():
            with open(_schema_path(root, ch) + ".tmp", "wb") as f:
                f.write(s.serialize().to_pybytes())
            os.replace(_schema_path(root, ch) + ".tmp", _schema_path(root, ch))
        os.makedirs(os.path.dirname(dest), exist_ok=True)
        if os.path.exists(dest):
            old = os.path.join(tmp, "old")
            os.rename(dest, old)
        os.rename(staged, dest)
        return {"campaign": campaign, "run": run, "channels": rows, "path": dest}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def channels(root: str) -> dict[str, str]:
    """{channel folder name: glob of its files} of the dataset at root."""
    if not os.path.isdir(root):
        raise ValueError(f"dataset {root}: no such folder")
    out = {}
    for fn in sorted(os.listdir(os.path.join(root, SCHEMAS)) if os.path.isdir(os.path.join(root, SCHEMAS)) else []):
        if fn.endswith(".arrow"):
            ch = fn[:-6]
            out[ch] = os.path.join(root, "campaign=*", "run=*", f"channel={ch}", "*.parquet")
    if not out:
        raise ValueError(f"dataset {root}: no channels (not a rigsync dataset, or empty: fill it with "
                         "`rigsync export LOG --dataset DIR`)")
    return out


def connect(root: str) -> "duckdb.DuckDBPyConnection":  # noqa: F821
    """A DuckDB connection with one view per channel (named as the channel, e.g. IMU, POSE) over every run of
    the dataset, the hive columns campaign, run (and channel) included."""
    try:
        import duckdb
    except ImportError as e:
        raise RuntimeError("rigsync query needs duckdb (pip install -r tools/requirements.txt)") from e
    con = duckdb.connect()
    for ch, glob in channels(root).items():
        g = glob.replace("'", "''")
        con.execute(f"CREATE VIEW \"{ch}\" AS SELECT * FROM read_parquet('{g}', hive_partitioning = true, "
                    "hive_types_autocast = false)")
    return con


def query(root: str, sql: str) -> "pandas.DataFrame":  # noqa: F821
    """Runs sql over the dataset; returns a pandas DataFrame."""
    con = connect(root)
    try:
        return con.execute(sql).df()
    finally:
        con.close()
