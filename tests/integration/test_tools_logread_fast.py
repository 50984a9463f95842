"""Fast paths of the log reader and export: block tail columns, hashed channel groups, the replayed event index,
memory-mapped chunks, the pair-table lower envelope; each against the plain path it replaces."""
import math
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from rigsync import export, logread, logwrite
from rigsync.export import timefit

import conftest_tools as ct


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("logread_fast") / "rig.lcm")
    truth = ct.make_rig_log(path, duration_s=12.0, seed=4)
    return path, truth


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_logread_tail_columns_equal_lcm_gen_decode_for_every_message(rig_log):
    path, _ = rig_log
    tables, rep, dec = logread.read_log(path, skip_tail=())
    msgs = {}
    for ch, _, m in logread.iter_messages(path):
        msgs.setdefault(ch, []).append(m)
    checked = 0
    for ch, cols in tables.items():
        cls = dec.channel_type[ch]
        tail = dec.decoders[cls].tail_names
        for f in tail:
            col = cols["msg_" + f] if "msg_" + f in cols else cols[f]     # health_t.sync: not the header's
            assert len(col) == len(msgs[ch]), (ch, f)
            for i, m in enumerate(msgs[ch]):
                want = getattr(m, f)
                got = col[i]
                if isinstance(col, np.ndarray) and col.ndim == 2:
                    assert [_same(float(g), float(w)) for g, w in zip(got, want)] == [True] * len(want), (ch, f, i)
                elif isinstance(col, np.ndarray):
                    assert _same(got.item(), want), (ch, f, i, got, want)
                elif isinstance(want, (list, tuple)):
                    assert list(got) == list(want), (ch, f, i)
                else:
                    assert _same(got, want), (ch, f, i)
                checked += 1
    assert checked > 1000
    # numbers after a variable part come out as numpy columns of the per-message path's dtypes
    ins = tables["INS"]
    assert isinstance(ins["nav_mask"], np.ndarray) and ins["nav_mask"].dtype == np.int64
    assert isinstance(ins["complete"], np.ndarray) and ins["complete"].dtype == bool
    assert isinstance(ins["v_body_m_s"], np.ndarray) and ins["v_body_m_s"].shape == (len(msgs["INS"]), 3)
    assert ins["v_body_m_s"].dtype == np.float64


def _write_events(path, events):
    logwrite.write_events(path, [(k * 1000, ch, data) for k, (ch, data) in enumerate(events)])


def test_logread_channel_groups_exact_for_names_sharing_words_and_at_the_chunk_end(tmp_path):
    names = ["A", "IMU", "ABCDEFGH", "ABCDEFGHI", "CAMERA_LEFT_IMAGE", "CAMERA_LEFT_INFO", "CAMERA_LEFT_IMAGF",
             "x" * 200, "x" * 199 + "y", "é_UTF8"]
    rng = np.random.default_rng(8)
    events = []
    for _ in range(3000):
        ch = names[int(rng.integers(0, len(names)))]
        events.append((ch, rng.integers(0, 256, int(rng.integers(0, 3)), dtype=np.uint8).tobytes()))
    p = str(tmp_path / "names.lcm")
    _write_events(p, events)
    for chunk in (300, 4097, 1 << 20):        # tiny chunks put names (and zero-length payloads) at the end
        rd = logread.LogReader(p, chunk_bytes=chunk, fingerprints=None)
        got = []
        for bt in rd.batches():
            groups = bt.channel_groups()
            assert list(groups) == sorted(groups)
            lab = [None] * len(bt)
            for ch, idx in groups.items():
                assert np.all(np.diff(idx) > 0)
                for i in idx.tolist():
                    lab[i] = ch
            got += lab
        assert got == [ch for ch, _ in events], chunk
        assert rd.report.skipped == []


def test_logread_channel_groups_with_more_channels_than_the_fast_loop(tmp_path):
    names = [f"CH{k:03d}" for k in range(logread._MAX_FAST_CHANNELS + 9)]
    events = [(names[k % len(names)], b"\x01\x02") for k in range(2000)]
    p = str(tmp_path / "many.lcm")
    _write_events(p, events)
    rd = logread.LogReader(p, fingerprints=None)
    (bt,) = list(rd.batches())
    groups = bt.channel_groups()
    assert sorted(groups) == sorted(names)
    for ch, idx in groups.items():
        assert all(events[i][0] == ch for i in idx.tolist())


def _damaged(path, tmp_path):
    b = open(path, "rb").read()
    evs = ct.event_offsets(path)
    rng = np.random.default_rng(2)
    cut = evs[300][0]
    bad = b[:cut] + rng.integers(0, 256, 5000, dtype=np.uint8).tobytes() + b[cut:evs[-1][0] + 40]
    p = str(tmp_path / "damaged.lcm")
    with open(p, "wb") as f:
        f.write(bad)
    return p


def test_logread_index_replays_the_same_batches_and_report(rig_log, tmp_path):
    path, _ = rig_log
    p = _damaged(path, tmp_path)
    idx = logread.LogIndex()
    rd = logread.LogReader(p, chunk_bytes=50_000)
    first = [(bt.file_offset, bt.offsets.copy(), bt.timestamps_us.copy(),
              {k: v.copy() for k, v in bt.channel_groups().items()}, bt.data(len(bt) - 1)) for bt in rd.batches(idx)]
    rep1 = rd.report.as_dict()
    assert idx.complete and rep1["skipped"] and rep1["truncated"]
    rd2 = logread.LogReader(p)
    again = list(rd2.batches(idx))
    assert len(again) == len(first)
    for bt, (off, offs, ts, groups, last) in zip(again, first):
        assert bt.file_offset == off and np.array_equal(bt.offsets, offs) and np.array_equal(bt.timestamps_us, ts)
        assert bt.channel_groups().keys() == groups.keys()
        assert all(np.array_equal(bt.channel_groups()[k], v) for k, v in groups.items())
        assert bt.data(len(bt) - 1) == last
    assert rd2.report.as_dict() == rep1
    # the file changes: the index no longer matches and the reader parses again
    with open(p, "ab") as f:
        f.write(b"\x00" * 7)
    rd3 = logread.LogReader(p, chunk_bytes=50_000)
    n = sum(len(bt) for bt in rd3.batches(idx))
    assert n == rep1["events"] and rd3.report.file_bytes == rep1["file_bytes"] + 7
    assert rd3.report.skipped[-1][1] == rep1["file_bytes"] + 7 or rd3.report.truncated
    idx.close()


def test_logread_index_is_not_used_when_the_first_pass_stopped_early(rig_log):
    path, _ = rig_log
    idx = logread.LogIndex()
    for bt in logread.LogReader(path, chunk_bytes=20_000).batches(idx):
        break
    assert not idx.complete
    rd = logread.LogReader(path, chunk_bytes=20_000)
    assert sum(len(bt) for bt in rd.batches(idx)) == len(ct.event_offsets(path))
    idx.close()


def _maps_of(path):
    real = os.path.realpath(path)
    with open("/proc/self/maps") as f:
        return sum(1 for line in f if line.rstrip().endswith(real))


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="needs /proc/self/maps (Linux)")
def test_logread_maps_one_chunk_at_a_time_and_unmaps_at_the_end(rig_log):
    path, _ = rig_log
    rd = logread.LogReader(path, chunk_bytes=30_000)
    most = 0
    nb = 0
    for bt in rd.batches():
        nb += 1
        most = max(most, _maps_of(path))
    assert nb > 5
    assert 1 <= most <= 2          # the batch in hand, and at most the previous one the caller still holds
    del bt
    assert _maps_of(path) == 0
    # a batch kept past its turn stays readable
    kept = next(iter(logread.LogReader(path, chunk_bytes=30_000).batches()))
    assert kept.data(0)[:8] in logread.lcm_type_by_fingerprint()


def test_export_with_the_replayed_index_equals_export_parsing_twice(rig_log, tmp_path, monkeypatch):
    path, _ = rig_log
    p = _damaged(path, tmp_path)
    a = export.export(p, str(tmp_path / "a"), ["parquet", "csv"])

    class NoIndex(logread.LogIndex):
        def finish(self, report):
            super().finish(report)
            self.complete = False

    monkeypatch.setattr(logread, "LogIndex", NoIndex)
    b = export.export(p, str(tmp_path / "b"), ["parquet", "csv"])
    for m in (a, b):
        m.pop("exported_utc")
    assert a == b and a["reader"]["skipped"]
    for ch in a["channels"]:
        ta = pq.read_table(str(tmp_path / "a" / "parquet" / (ch + ".parquet")))
        tb = pq.read_table(str(tmp_path / "b" / "parquet" / (ch + ".parquet")))
        assert ta.equals(tb), ch
        a_csv, b_csv = (open(tmp_path / d / "csv" / (ch + ".csv")).read() for d in ("a", "b"))
        assert a_csv == b_csv
    # statistics where readers filter: on the times, not on the measurements
    md = pq.ParquetFile(str(tmp_path / "a" / "parquet" / "IMU.parquet")).metadata
    cols = {md.row_group(0).column(k).path_in_schema: md.row_group(0).column(k) for k in range(md.num_columns)}
    assert cols["t_ns"].is_stats_set and not cols["gyro_x_rad_s"].is_stats_set


def test_export_arrow_columns_built_from_buffers_equal_pa_array():
    import pyarrow as pa
    from rigsync.export import tables
    cases = [["a", "bé", None, ""], [b"x", None, b""], [["a", "b"], [], ["c"]], [[1, 2], [3], []], [[1.5], [2.0, 3.0]],
             [[True], [False, True]], [[1, 2.5]], [("x", "y"), ("z",)], [[], []], [1, 2, None], [["a"], None]]
    built = 0
    for c in cases:
        ref = pa.array([list(x) if isinstance(x, (list, tuple)) else x for x in c])
        got = tables._py_to_arrow(c)
        if got is not None:
            built += 1
            assert got.type == ref.type and got.equals(ref), c
        t = tables._to_arrow({"v": c})
        assert t.column("v").type == ref.type and t.column("v").combine_chunks().equals(ref), c
    assert built == 9
    for v in (np.arange(5, dtype=np.int32), np.array([True, False, True] * 5), np.linspace(0, 1, 7, dtype=np.float32),
              np.arange(10)[::2], np.zeros(0), np.array([np.nan, 1.0])):
        a = tables._np_to_arrow(v)
        r = pa.array(v)
        assert a.type == r.type and a.null_count == r.null_count == 0, v
        assert np.array_equal(a.to_numpy(zero_copy_only=False), r.to_numpy(zero_copy_only=False), equal_nan=True), v


def test_export_to_parquet_does_not_import_pandas(rig_log, tmp_path):
    import subprocess
    import sys
    path, _ = rig_log
    code = ("import sys; from rigsync import export; export.export(sys.argv[1], sys.argv[2], ['parquet', 'csv']); "
            "print('pandas' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, path, str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "False"


def test_logread_headers_kept_from_the_scan_equal_a_fresh_read(rig_log, tmp_path):
    path, _ = rig_log
    p = _damaged(path, tmp_path)
    for chunk in (3000, 50_000, 1 << 22):
        for bt in logread.LogReader(p, chunk_bytes=chunk).batches():
            want = logread._gather_headers(bt.buf, bt.offsets)
            got = (bt.event_nums, bt.timestamps_us, bt.chan_lens, bt.data_lens)
            for g, w in zip(got, want):
                assert g.dtype == w.dtype and np.array_equal(g, w), chunk


def test_timefit_refit_is_the_same_whether_bin_aggregates_are_merged_often_or_once(tmp_path, monkeypatch):
    log = str(tmp_path / "rig.lcm")
    ct.make_rig_log(log, duration_s=40.0, seed=9, image_hz=0.5)
    monkeypatch.setattr(logread.LogReader.__init__, "__defaults__", (30_000, False, "rigsync"))  # many batches
    results = []
    for every in (1, 10 ** 9):
        monkeypatch.setattr(timefit.DeviceClockRefit, "MERGE_EVERY", every)
        out = str(tmp_path / f"out{every}")
        man = export.export(log, out, ["parquet"], options={})
        man.pop("exported_utc")
        imu = pq.read_table(os.path.join(out, "parquet", "IMU.parquet")).column("t_ns").to_numpy()
        results.append((man, imu))
    (m1, t1), (m2, t2) = results
    assert m1["channels"]["IMU"]["clock_refit"]["refit"] and m1["channels"]["IMU"]["t_ns_refitted"] > 0
    assert m1 == m2
    assert np.array_equal(t1, t2)


def test_parquet_row_groups_are_bounded_in_bytes_for_wide_low_rate_channels(rig_log, tmp_path, monkeypatch):
    from rigsync.export import tables
    path, truth = rig_log
    monkeypatch.setattr(tables, "PENDING_BYTES", 20_000)
    monkeypatch.setattr(logread.LogReader.__init__, "__defaults__", (20_000, False, "rigsync"))  # many batches
    out = str(tmp_path / "out")
    export.export(path, out, ["parquet"])
    f = pq.ParquetFile(os.path.join(out, "parquet", "INS.parquet"))
    assert f.metadata.num_rows == truth["counts"]["INS"]
    assert f.metadata.num_row_groups > 1
    assert f.read().num_rows == truth["counts"]["INS"]


def test_logread_file_cut_shorter_while_reading_is_read_not_mapped(rig_log, tmp_path):
    path, _ = rig_log
    p = str(tmp_path / "shrinking.lcm")
    b = open(path, "rb").read()
    with open(p, "wb") as f:
        f.write(b)
    rd = logread.LogReader(p, chunk_bytes=40_000)
    n = 0
    for k, bt in enumerate(rd.batches()):
        n += len(bt)
        if k == 2:
            os.truncate(p, len(b) // 2)          # a mapped page past the new end would raise SIGBUS
    assert 0 < n < len(ct.event_offsets(path))
    assert rd.report.file_bytes == len(b)
