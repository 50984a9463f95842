"""Log reader: vectorised decode equals lcm-gen's, resync over corrupt regions, truncated tails, chunk borders."""
import math
import struct

import numpy as np
import pytest

from rigsync import logread

import conftest_tools as ct


@pytest.fixture(scope="module")
def rig_log(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("logread") / "rig.lcm")
    truth = ct.make_rig_log(path, duration_s=12.0, seed=3)
    return path, truth


def _equal(a, b):
    if isinstance(a, float) or isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


def test_logread_vectorised_decode_matches_lcm_gen_decode(rig_log):
    path, truth = rig_log
    tables, rep, dec = logread.read_log(path, skip_tail=())
    assert rep.skipped == [] and rep.truncated is None
    assert {ch: len(t["t_ns"]) for ch, t in tables.items()} == truth["counts"]
    msgs = {}
    for ch, _, m in logread.iter_messages(path):
        msgs.setdefault(ch, []).append(m)
    # every column of every channel against the generated decode
    imu = tables["IMU"]
    for i in (0, 1, 777, len(msgs["IMU"]) - 1):
        m = msgs["IMU"][i]
        assert imu["t_ns"][i] == m.header.t_ns and imu["t_dev"][i] == m.header.t_dev
        assert imu["seq"][i] == m.header.seq and imu["sync"][i] == m.header.sync
        assert [imu[f"gyro_{c}_rad_s"][i] for c in "xyz"] == list(m.gyro_rad_s)
        assert [imu[f"accel_{c}_m_s2"][i] for c in "xyz"] == list(m.accel_m_s2)
        assert np.float32(imu["temperature_c"][i]) == np.float32(m.temperature_c)
        assert imu["counter"][i] == m.counter
    pose = tables["POSE"]
    for i in (0, 500):
        m = msgs["POSE"][i]
        assert [pose[f"q_site_from_body_{c}"][i] for c in "wxyz"] == list(m.q_site_from_body)
        assert [pose[f"cov_p_m2_{r}{c}"][i] for r in range(3) for c in range(3)] == list(m.cov_p_m2)
        assert bool(pose["reliable"][i]) == bool(m.reliable)
    ins = tables["INS"]
    m = msgs["INS"][7]
    assert ins["blocks"][7] == m.blocks and ins["p_local_enu_x_m"][7] == m.p_local_enu_m[0]
    fix = tables["FIX"]
    assert [tuple(x) for x in fix["tag_ids"]] == [tuple(m.tag_ids) for m in msgs["FIX"]]
    img = tables["IMAGE"]
    assert img["data"][3] == msgs["IMAGE"][3].data and img["pixel_format"][3] == "Mono8"
    assert tables["HEALTH"]["service"][0] == "rigsync-dmu11"


def _bytes(path):
    with open(path, "rb") as f:
        return f.read()


def _write(path, b):
    with open(path, "wb") as f:
        f.write(b)


def test_logread_resyncs_after_inserted_garbage_and_names_the_skipped_bytes(rig_log, tmp_path):
    path, truth = rig_log
    b = _bytes(path)
    evs = ct.event_offsets(path)
    cut1 = evs[100][0]
    cut2 = evs[5000][0]
    rng = np.random.default_rng(0)
    g1 = rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    # garbage holding a sync word followed by a sane-looking but wrong header
    g2 = b"\x00" * 10 + struct.pack(">IqqiI", logread.LCM_SYNC_WORD, 1, 2, 3, 50) + b"IMU" + b"\x11" * 77
    bad = b[:cut1] + g1 + b[cut1:cut2] + g2 + b[cut2:]
    p = str(tmp_path / "garbage.lcm")
    _write(p, bad)
    tables, rep, _ = logread.read_log(p)
    assert {ch: len(t["t_ns"]) for ch, t in tables.items()} == truth["counts"]
    assert rep.skipped == [(cut1, cut1 + len(g1)), (cut2 + len(g1), cut2 + len(g1) + len(g2))]
    assert rep.truncated is None


def test_logread_drops_an_overwritten_event_and_keeps_its_neighbours(rig_log, tmp_path):
    path, truth = rig_log
    b = bytearray(_bytes(path))
    evs = ct.event_offsets(path)
    off, size, ch = evs[2000]
    b[off + 2:off + 26] = b"\xff" * 24             # sync word and header destroyed
    p = str(tmp_path / "overwritten.lcm")
    _write(p, bytes(b))
    tables, rep, _ = logread.read_log(p)
    want = dict(truth["counts"])
    want[ch] -= 1
    assert {c: len(t["t_ns"]) for c, t in tables.items()} == want
    assert rep.skipped == [(off, off + size)]


def test_logread_corrupt_length_field_does_not_swallow_following_events(rig_log, tmp_path):
    path, truth = rig_log
    b = bytearray(_bytes(path))
    evs = ct.event_offsets(path)
    off, size, ch = evs[3000]
    b[off + 24:off + 28] = struct.pack(">I", 5_000_000)   # data length now claims 5 MB
    p = str(tmp_path / "badlen.lcm")
    _write(p, bytes(b))
    for chunk in (1 << 20, 1 << 23):
        rd = logread.LogReader(p, chunk_bytes=chunk)
        n = sum(len(bt) for bt in rd.batches())
        assert n == len(evs) - 1
        assert rd.report.skipped == [(off, off + size)]


def test_logread_reports_truncated_last_event_and_keeps_the_rest(rig_log, tmp_path):
    path, truth = rig_log
    b = _bytes(path)
    evs = ct.event_offsets(path)
    off, size, ch = evs[-1]
    p = str(tmp_path / "truncated.lcm")
    _write(p, b[:off + size // 2])
    tables, rep, _ = logread.read_log(p)
    want = dict(truth["counts"])
    want[ch] -= 1
    assert {c: len(t["t_ns"]) for c, t in tables.items()} == want
    assert rep.truncated == (off, size // 2, size)
    assert rep.skipped == []
    # a cut inside the header of the last event
    _write(p, b[:off + 10])
    rd = logread.LogReader(p)
    assert sum(len(bt) for bt in rd.batches()) == len(evs) - 1
    assert rd.report.truncated[0] == off


def test_logread_small_chunks_give_the_same_events_as_one_big_chunk(rig_log):
    path, _ = rig_log
    ref = [(bt.file_offset + bt.offsets) for bt in logread.LogReader(path, chunk_bytes=64 << 20).batches()]
    ref = np.concatenate(ref)
    for chunk in (1000, 4096, 65537):
        rd = logread.LogReader(path, chunk_bytes=chunk)       # images (3 kB) are larger than some chunks
        got = np.concatenate([bt.file_offset + bt.offsets for bt in rd.batches()])
        assert np.array_equal(got, ref), chunk
        assert rd.report.skipped == []


def test_logread_survives_arbitrary_bytes(tmp_path):
    rng = np.random.default_rng(5)
    p = str(tmp_path / "noise.lcm")
    for k in range(20):
        n = int(rng.integers(0, 5000))
        b = bytearray(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        for _ in range(int(rng.integers(0, 5))):       # sprinkle sync words
            if n > 4:
                i = int(rng.integers(0, n - 4))
                b[i:i + 4] = struct.pack(">I", logread.LCM_SYNC_WORD)
        _write(p, bytes(b))
        tables, rep, _ = logread.read_log(p)
        assert rep.file_bytes == n


def test_logread_recovers_every_untouched_event_after_random_damage(rig_log, tmp_path):
    path, _ = rig_log
    b = _bytes(path)
    evs = ct.event_offsets(path)
    rng = np.random.default_rng(12)
    p = str(tmp_path / "damaged.lcm")
    for trial in range(6):
        # damage 25 random events: overwrite a random span inside, or insert garbage before them
        hit = set(rng.choice(len(evs) - 1, 25, replace=False).tolist())
        out = bytearray()
        kept = []                   # (new offset, channel) of the events left untouched
        for k, (off, size, ch) in enumerate(evs):
            ev = bytearray(b[off:off + size])
            touched = False
            if k in hit:
                if rng.random() < 0.5:
                    out += rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes()
                else:
                    s = int(rng.integers(0, size))
                    e = min(size, s + int(rng.integers(1, 64)))
                    ev[s:e] = rng.integers(0, 256, e - s, dtype=np.uint8).tobytes()
                    touched = ev != b[off:off + size]
            if not touched:
                kept.append(len(out))
            out += ev
        _write(p, bytes(out))
        rd = logread.LogReader(p, chunk_bytes=int(rng.integers(2000, 70000)))
        got = set()
        for bt in rd.batches():
            got.update((bt.file_offset + bt.offsets).tolist())
        missing = [o for o in kept if o not in got]
        assert not missing, (trial, missing[:5], rd.report.skipped[:5])


def test_concat_columns_joins_a_variable_length_field_that_one_batch_gave_as_2d():
    """HEALTH extra_values: a 2-D array from a batch whose rows have one length, a list of rows from another."""
    import numpy as np
    parts = [{"a": np.arange(2), "v": np.array([[1, 2], [3, 4]])}, {"a": np.arange(2, 4), "v": [[5], [6, 7, 8]]},
             {"a": np.arange(4, 5), "v": np.array([[9, 10, 11]])}]
    out = logread.concat_columns(parts)
    assert out["a"].tolist() == [0, 1, 2, 3, 4]
    assert out["v"] == [[1, 2], [3, 4], [5], [6, 7, 8], [9, 10, 11]]
