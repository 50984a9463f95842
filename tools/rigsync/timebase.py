"""The host -> GPS time base (logger/core/rs_timebase.c) from Python, through build/lib/librs_time.so (ctypes)."""
from __future__ import annotations

import ctypes
import os
from typing import Iterable

from rigsync import clock, paths

FREE, LOCKED, HOLDOVER = 0, 1, 2
STATE_NAMES = {FREE: "FREE", LOCKED: "LOCKED", HOLDOVER: "HOLDOVER"}


class _Config(ctypes.Structure):
    """rs_timebase_config_t (logger/core/rs_timebase.h), field for field; checked against the C size at load time."""
    _fields_ = [
        ("window_edges", ctypes.c_int),
        ("window_span_ns", ctypes.c_int64),
        ("quad_span_ns", ctypes.c_int64),
        ("lock_edges", ctypes.c_int),
        ("holdover_after_ns", ctypes.c_int64),
        ("gate_min_ns", ctypes.c_int64),
        ("gate_max_ns", ctypes.c_int64),
        ("gate_sigmas", ctypes.c_double),
        ("max_rate_ppm", ctypes.c_double),
        ("slew_ppm", ctypes.c_double),
        ("step_above_ns", ctypes.c_int64),
        ("wander_ppm_per_s", ctypes.c_double),
        ("reacquire_after", ctypes.c_int),
    ]


_lib: ctypes.CDLL | None = None


def library(path: str | None = None) -> ctypes.CDLL:
    """Loads librs_time.so once (RIGSYNC_TIME_LIB overrides the build-tree path)."""
    global _lib
    if _lib is not None and path is None:
        return _lib
    p = path or os.environ.get("RIGSYNC_TIME_LIB") or paths.lib("librs_time.so")
    if not os.path.exists(p):
        raise FileNotFoundError(f"time-core library not found at {p}: run `make`")
    lib = ctypes.CDLL(p)
    clock.check_layout(lib, "rs_timebase_config_t", _Config, p)
    vp, i64, dbl = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    lib.rs_timebase_config_default.restype = _Config
    lib.rs_timebase_new_with.argtypes = [ctypes.POINTER(_Config)]
    lib.rs_timebase_new_with.restype = vp
    lib.rs_timebase_free.argtypes = [vp]
    lib.rs_timebase_add_edge.argtypes = [vp, i64, i64]
    lib.rs_timebase_add_edge.restype = ctypes.c_int
    lib.rs_timebase_map.argtypes = [vp, i64, ctypes.POINTER(i64), ctypes.POINTER(dbl)]
    lib.rs_timebase_map.restype = ctypes.c_int
    for name, rt in (("rate_error_ppm", dbl), ("last_residual_ns", dbl), ("edges_used", ctypes.c_int),
                     ("rejected_edges", i64), ("missing_edges", i64), ("last_gps_s", i64), ("locks", i64),
                     ("steps", i64)):
        f = getattr(lib, "rs_timebase_" + name)
        f.argtypes = [vp]
        f.restype = rt
    if path is None:
        _lib = lib
    return lib


def default_config() -> dict[str, float]:
    """The C defaults as a dict (keys as in rs_timebase_config_t)."""
    c = library().rs_timebase_config_default()
    return {name: getattr(c, name) for name, _ in _Config._fields_}


class Timebase:
    """One rs_timebase: add PPS edges (host CLOCK_MONOTONIC ns, GPS second or -1), map host ns to GPS ns."""

    def __init__(self, **config: float) -> None:
        self._lib = library()
        c = self._lib.rs_timebase_config_default()
        for k, v in config.items():
            if k not in dict(_Config._fields_):
                raise TypeError(f"unknown time-base setting {k!r}")
            setattr(c, k, v)
        self._tb = self._lib.rs_timebase_new_with(ctypes.byref(c))
        if not self._tb:
            raise ValueError(f"time-base settings out of range: {config}")

    def close(self) -> None:
        if self._tb:
            self._lib.rs_timebase_free(self._tb)
            self._tb = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __enter__(self) -> Timebase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_edge(self, edge_host_ns: int, gps_s: int = -1) -> bool:
        """True when the edge was accepted into the fit."""
        return bool(self._lib.rs_timebase_add_edge(self._tb, int(edge_host_ns), int(gps_s)))

    def map(self, t_host_ns: int) -> tuple[int, int, float]:
        """(state, t_ns, sigma_ns) for a host time."""
        t = ctypes.c_int64()
        s = ctypes.c_double()
        st = self._lib.rs_timebase_map(self._tb, int(t_host_ns), ctypes.byref(t), ctypes.byref(s))
        return st, t.value, s.value

    def map_many(self, t_host_ns: Iterable[int]) -> tuple[list[int], list[int], list[float]]:
        """Maps a sequence of host times; returns (states, t_ns, sigma_ns) lists."""
        sts, ts, sg = [], [], []
        for h in t_host_ns:
            a, b, c = self.map(h)
            sts.append(a)
            ts.append(b)
            sg.append(c)
        return sts, ts, sg

    rate_error_ppm = property(lambda self: self._lib.rs_timebase_rate_error_ppm(self._tb))
    last_residual_ns = property(lambda self: self._lib.rs_timebase_last_residual_ns(self._tb))
    edges_used = property(lambda self: self._lib.rs_timebase_edges_used(self._tb))
    rejected_edges = property(lambda self: self._lib.rs_timebase_rejected_edges(self._tb))
    missing_edges = property(lambda self: self._lib.rs_timebase_missing_edges(self._tb))
    last_gps_s = property(lambda self: self._lib.rs_timebase_last_gps_s(self._tb))
    locks = property(lambda self: self._lib.rs_timebase_locks(self._tb))
    steps = property(lambda self: self._lib.rs_timebase_steps(self._tb))
