"""The Python wrapper of the time base (rigsync.timebase over librs_time.so) reproduces the C test vector."""
import os

import pytest

from rigsync import paths, timebase

VECTOR = os.path.join(paths.REPO, "tests", "unit", "test_rs_timebase_vector.txt")


def read_vector():
    rows = []
    with open(VECTOR) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            rows.append(line.split())
    return rows


def test_timebase_wrapper_reproduces_the_c_test_vector():
    rows = read_vector()
    assert sum(r[0] == "E" for r in rows) > 80 and sum(r[0] == "M" for r in rows) == 300
    states = set()
    with timebase.Timebase() as tb:
        for r in rows:
            if r[0] == "E":
                assert tb.add_edge(int(r[1]), int(r[2])) == bool(int(r[3])), r
            else:
                st, t, sigma = tb.map(int(r[1]))
                assert (st, t) == (int(r[3]), int(r[2])), r
                assert sigma == pytest.approx(float(r[4]), abs=0.01)
                states.add(st)
    # the vector covers every state: FREE before the lock, LOCKED, HOLDOVER in its gap
    assert states == {timebase.FREE, timebase.LOCKED, timebase.HOLDOVER}


def test_timebase_wrapper_settings_and_errors():
    cfg = timebase.default_config()
    assert cfg["lock_edges"] == 6 and cfg["window_edges"] == 120
    with pytest.raises(ValueError):
        timebase.Timebase(window_edges=1)
    with pytest.raises(TypeError):
        timebase.Timebase(no_such_setting=1)
    tb = timebase.Timebase(lock_edges=3)
    for k in range(3):
        tb.add_edge(10_000_000_000 + k * 1_000_000_000, 1_400_000_000 + k)
    st, t, _ = tb.map(12_500_000_000)
    assert st == timebase.LOCKED and t == (1_400_000_002 * 1_000_000_000 + 500_000_000)
    assert tb.locks == 1 and tb.last_gps_s == 1_400_000_002
