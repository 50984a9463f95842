"""The Python side of the time core: ctypes layouts checked against the C library, the C envelope from Python."""
import ctypes

import numpy as np
import pytest

from rigsync import clock, timebase


def test_clock_binding_loads_with_layouts_equal_to_the_c_sizes():
    L = clock.lib()
    L.rs_clock_sizeof.restype = ctypes.c_size_t
    L.rs_clock_sizeof.argtypes = [ctypes.c_char_p]
    assert L.rs_clock_sizeof(b"rs_clock_config_t") == ctypes.sizeof(clock._Config)
    assert L.rs_clock_sizeof(b"rs_timebase_config_t") == ctypes.sizeof(timebase._Config)
    assert L.rs_clock_sizeof(b"rs_unwrap_t") > 0
    assert L.rs_clock_sizeof(b"no_such_t") == 0


def test_a_ctypes_struct_that_differs_from_c_is_refused_with_its_name():
    class Short(ctypes.Structure):
        _fields_ = [("tick_ns", ctypes.c_int64), ("bin_ns", ctypes.c_int64)]
    with pytest.raises(clock.LayoutError, match=r"rs_clock_config_t is 64 bytes in C but 16 bytes"):
        clock.check_layout(clock.lib(), "rs_clock_config_t", Short)
    with pytest.raises(clock.LayoutError, match="no_such_t is 0 bytes in C"):
        clock.check_layout(clock.lib(), "no_such_t", Short)


def test_unknown_clock_setting_is_named():
    with pytest.raises(TypeError, match="windw_ns"):
        clock.config(5_000_000, windw_ns=1)


def test_envelope_line_lies_under_every_point_and_rests_on_one():
    rng = np.random.default_rng(1)
    for trial in range(300):
        n = int(rng.integers(2, 3000))
        if trial % 3 == 0:
            x = np.sort(rng.uniform(0, 1e11, n))
        elif trial % 3 == 1:
            x = np.sort(rng.choice(4000, n, replace=n > 4000).astype(float) * 1e7)
        else:
            x = np.sort(rng.integers(0, 20, n).astype(float) * 1e8)              # repeated x
        y = np.round(rng.exponential(1e5, n)) + 3e-6 * x + 1e6
        if np.ptp(x) == 0:
            continue
        a, b = clock.envelope_line(x, y)
        r = y - (a + b * x)
        # under every point and resting on one: to the ns the C fit rounds to, and to the line's rise across one
        # bin (the C fit keeps the lowest point of each bin of device time: span / 250 here)
        slack = 3.0 + abs(b) * np.ptp(x) / 250
        assert r.min() >= -slack, (trial, r.min(), slack)
        assert r.min() <= slack, (trial, r.min(), slack)


def test_envelope_line_finds_the_floor_of_exponential_delays():
    rng = np.random.default_rng(2)
    x = np.sort(rng.uniform(0, 120e9, 24000))
    y = 400_000 + 40e-6 * x + rng.exponential(150_000, len(x))
    a, b = clock.envelope_line(x, y)
    # a line through the middle of the delays would sit 150 us higher; the floor is found to a fraction of a us
    assert abs(b - 40e-6) < 1e-8, b
    assert abs(a - 400_000) < 1000, a
    assert abs((a + b * 60e9) - (400_000 + 40e-6 * 60e9)) < 500


def test_envelope_line_refuses_unsorted_points():
    with pytest.raises(ValueError, match="ascending"):
        clock.envelope_line([0.0, 2e9, 1e9], [0.0, 1.0, 2.0])


def test_two_sided_map_beats_the_causal_map_on_the_same_pairs():
    rng = np.random.default_rng(3)
    n = 200 * 120
    k = np.arange(n)
    true_host = 10_000_000_000 + np.round(k * 5e6 * (1 + 35e-6)).astype(np.int64)
    arrival = true_host + rng.exponential(200_000, n).astype(np.int64)
    online = clock.causal_map(k, arrival, 5_000_000)
    offline = clock.two_sided_map(k, arrival, 5_000_000)
    e_on = (online - true_host)[2000:]
    e_off = (offline - true_host)[2000:]
    rms_on, rms_off = (float(np.sqrt(np.mean(e.astype(float) ** 2))) for e in (e_on, e_off))
    assert rms_off < rms_on and rms_off < 500, (rms_on, rms_off)
    with pytest.raises(ValueError, match="goes back"):
        clock.two_sided_map(k[::-1], arrival, 5_000_000)
