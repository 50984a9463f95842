"""rigsync.logwrite, the one log synthesiser: its logs are byte for byte what LCM's own EventLog writes."""
import lcm
import numpy as np

import rigsync
from rigsync import logread, logwrite


def test_write_events_equals_lcm_eventlog_and_keeps_equal_times_in_order(tmp_path):
    rng = np.random.default_rng(4)
    events = [(int(t), ch, rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes())
              for t, ch in zip(rng.integers(0, 10**10, 500) // 1000 * 1000, ["IMU", "PPS", "CAMERA_LEFT"] * 200)]
    events += [(5_000_000_000, "A", b"first"), (5_000_000_000, "B", b"second")]     # equal times: kept in order
    ours = str(tmp_path / "ours.lcm")
    assert logwrite.write_events(ours, events) == len(events)
    want = sorted(events, key=lambda e: e[0])
    ref = str(tmp_path / "ref.lcm")
    w = lcm.EventLog(ref, "w", overwrite=True)
    for t, ch, data in want:
        w.write_event(t // 1000 + logwrite.LOG_EPOCH_US, ch, data)
    w.close()
    assert open(ours, "rb").read() == open(ref, "rb").read()
    got = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(ours, "r")]
    assert [g[1] for g in got if g[1] in "AB"] == ["A", "B"]


def test_write_fixed_messages_decode_with_lcm_gen_and_append_after_events(tmp_path):
    rigsync.require_types()
    p = str(tmp_path / "imu.lcm")
    logwrite.write_events(p, [(1_000, "PPS", rigsync.pps_t().encode())])
    t = 2_000_000_000 + np.arange(50) * 5_000_000
    n = logwrite.write_fixed(p, "IMU", rigsync.imu_t, {("header", "t_ns"): t, ("header", "seq"): np.arange(50),
                                                       "gyro_rad_s": np.tile([0.1, 0.2, 0.3], (50, 1))}, t, append=True)
    assert n == 50
    evs = list(lcm.EventLog(p, "r"))
    assert [e.channel for e in evs] == ["PPS"] + ["IMU"] * 50
    m = rigsync.imu_t.decode(evs[7].data)
    assert m.header.t_ns == t[6] and m.header.seq == 6 and list(m.gyro_rad_s) == [0.1, 0.2, 0.3]
    assert evs[7].timestamp == t[6] // 1000 + logwrite.LOG_EPOCH_US
    tables, report, _ = logread.read_log(p)
    assert report.skipped == [] and len(tables["IMU"]["t_ns"]) == 50


def test_write_fixed_refuses_a_type_without_fixed_layout(tmp_path):
    rigsync.require_types()
    try:
        logwrite.write_fixed(str(tmp_path / "x.lcm"), "CAMERA", rigsync.image_t, {}, np.zeros(1, np.int64))
    except ValueError as e:
        assert "image_t" in str(e) and "write_events" in str(e)
    else:
        raise AssertionError("image_t has variable-length fields: write_fixed must refuse it")
