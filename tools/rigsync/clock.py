"""ctypes binding of the C time core's passive sync (rs_clock, in build/lib/librs_time.so): the same code
the services run online, for the offline re-fit."""
import ctypes
import os

import numpy as np

from . import paths

_lib = None


class _Config(ctypes.Structure):
    _fields_ = [("tick_ns", ctypes.c_int64), ("bin_ns", ctypes.c_int64), ("window_ns", ctypes.c_int64),
                ("reset_below_ns", ctypes.c_int64), ("reset_above_ns", ctypes.c_int64),
                ("reset_hold_ns", ctypes.c_int64), ("max_skew_ppm", ctypes.c_double),
                ("recent_ns", ctypes.c_int64)]


def lib():
    """The loaded librs_time.so (built by `make`)."""
    global _lib
    if _lib is None:
        path = paths.lib("librs_time.so")
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} not built: run `make`")
        L = ctypes.CDLL(path)
        L.rs_clock_config_default.restype = _Config
        L.rs_clock_config_default.argtypes = [ctypes.c_int64]
        L.rs_clock_new.restype = ctypes.c_void_p
        L.rs_clock_new.argtypes = [ctypes.POINTER(_Config)]
        L.rs_clock_free.argtypes = [ctypes.c_void_p]
        L.rs_clock_update.restype = ctypes.c_int64
        L.rs_clock_update.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
        L.rs_clock_map.restype = ctypes.c_int64
        L.rs_clock_map.argtypes = [ctypes.c_void_p, ctypes.c_int64]
        L.rs_clock_skew_ppm.restype = ctypes.c_double
        L.rs_clock_skew_ppm.argtypes = [ctypes.c_void_p]
        L.rs_clock_resets.restype = ctypes.c_int64
        L.rs_clock_resets.argtypes = [ctypes.c_void_p]
        _lib = L
    return _lib


class PassiveSync:
    """Device ticks -> host ns on the lower envelope (one rs_clock)."""

    def __init__(self, tick_ns, window_s=None, recent_s=None):
        L = lib()
        cfg = L.rs_clock_config_default(int(tick_ns))
        if window_s is not None:
            cfg.window_ns = int(window_s * 1e9)
        if recent_s is not None:
            cfg.recent_ns = int(recent_s * 1e9)
        self._cfg = cfg
        self._c = L.rs_clock_new(ctypes.byref(cfg))

    def __del__(self):
        if getattr(self, "_c", None):
            lib().rs_clock_free(self._c)
            self._c = None

    def update(self, t_dev_ticks, t_host_ns):
        return lib().rs_clock_update(self._c, int(t_dev_ticks), int(t_host_ns))

    def map(self, t_dev_ticks):
        return lib().rs_clock_map(self._c, int(t_dev_ticks))

    @property
    def skew_ppm(self):
        return lib().rs_clock_skew_ppm(self._c)

    @property
    def resets(self):
        return lib().rs_clock_resets(self._c)


def causal_map(t_dev_ticks, t_host_ns, tick_ns):
    """The online (causal) estimate for every pair, exactly as a service computes it."""
    c = PassiveSync(tick_ns)
    return np.array([c.update(d, h) for d, h in zip(t_dev_ticks, t_host_ns)], dtype=np.int64)


def two_sided_map(t_dev_ticks, t_host_ns, tick_ns, window_s=None):
    """Offline re-fit over the whole log (rs_clock_fit_offline): each pair is mapped from the bins within half
    a window on either side, which is strictly better than the causal online fit. Device ticks must not
    decrease: split a log at device resets first."""
    L = lib()
    if not hasattr(L, "_offline_ready"):
        L.rs_clock_fit_offline.restype = ctypes.c_int
        L.rs_clock_fit_offline.argtypes = [ctypes.POINTER(_Config), ctypes.c_void_p, ctypes.c_void_p,
                                           ctypes.c_size_t, ctypes.c_void_p]
        L._offline_ready = True
    d = np.ascontiguousarray(t_dev_ticks, dtype=np.int64)
    h = np.ascontiguousarray(t_host_ns, dtype=np.int64)
    if d.shape != h.shape:
        raise ValueError("t_dev_ticks and t_host_ns differ in length")
    out = np.empty_like(d)
    cfg = L.rs_clock_config_default(int(tick_ns))
    if window_s is not None:
        cfg.window_ns = int(window_s * 1e9)
    rc = L.rs_clock_fit_offline(ctypes.byref(cfg), d.ctypes.data, h.ctypes.data, d.size, out.ctypes.data)
    if rc == -2:
        raise ValueError("device time goes back in this log: split it at the device reset first")
    if rc != 0:
        raise MemoryError("rs_clock_fit_offline: out of memory")
    return out
