"""ctypes binding of the C time core's passive sync (rs_clock, in build/lib/librs_time.so): the one implementation of
the lower envelope, online (causal) and offline (two-sided), that the services run and the tools re-fit with."""
from __future__ import annotations

import ctypes
import os
from typing import Sequence

import numpy as np

from . import paths

_lib: ctypes.CDLL | None = None


class _Config(ctypes.Structure):
    """rs_clock_config_t (logger/core/rs_clock.h), field for field; checked against the C size at load time."""
    _fields_ = [("tick_ns", ctypes.c_int64), ("bin_ns", ctypes.c_int64), ("window_ns", ctypes.c_int64),
                ("reset_below_ns", ctypes.c_int64), ("reset_above_ns", ctypes.c_int64),
                ("reset_hold_ns", ctypes.c_int64), ("max_skew_ppm", ctypes.c_double),
                ("recent_ns", ctypes.c_int64)]


class LayoutError(RuntimeError):
    """A ctypes copy of a C struct does not match the library it is loaded with (rebuild, or update the copy)."""


def library_path() -> str:
    """librs_time.so: RIGSYNC_TIME_LIB, else the build tree's."""
    return os.environ.get("RIGSYNC_TIME_LIB") or paths.lib("librs_time.so")


def check_layout(lib: ctypes.CDLL, c_name: str, struct: type[ctypes.Structure], path: str = "") -> None:
    """Raises LayoutError unless sizeof(struct) equals the C library's sizeof of `c_name` (rs_clock_sizeof)."""
    try:
        f = lib.rs_clock_sizeof
    except AttributeError:
        raise LayoutError(f"{path or lib}: no rs_clock_sizeof (a time-core library older than this binding): "
                          f"rebuild with `make`") from None
    f.restype = ctypes.c_size_t
    f.argtypes = [ctypes.c_char_p]
    c_size = f(c_name.encode())
    py_size = ctypes.sizeof(struct)
    if c_size != py_size:
        raise LayoutError(f"{path or lib}: {c_name} is {c_size} bytes in C but {py_size} bytes in the ctypes copy "
                          f"{struct.__module__}.{struct.__qualname__}: the C struct changed; update the binding's "
                          f"_fields_ (or rebuild with `make` if the C side is stale)")


def lib() -> ctypes.CDLL:
    """The loaded librs_time.so (built by `make`), its rs_clock_config_t layout checked against the C size."""
    global _lib
    if _lib is None:
        path = library_path()
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} not built: run `make`")
        L = ctypes.CDLL(path)
        check_layout(L, "rs_clock_config_t", _Config, path)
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
        L.rs_clock_fit_offline.restype = ctypes.c_int
        L.rs_clock_fit_offline.argtypes = [ctypes.POINTER(_Config), ctypes.c_void_p, ctypes.c_void_p,
                                           ctypes.c_size_t, ctypes.c_void_p]
        cfg = L.rs_clock_config_default(5_000_000)
        if cfg.tick_ns != 5_000_000 or not 0 < cfg.bin_ns <= cfg.window_ns:
            raise LayoutError(f"{path}: rs_clock_config_default(5 ms) reads back as tick_ns={cfg.tick_ns}, "
                              f"bin_ns={cfg.bin_ns}, window_ns={cfg.window_ns}: the fields of the ctypes copy are "
                              f"not in the C order")
        _lib = L
    return _lib


def config(tick_ns: int, **overrides: float) -> _Config:
    """rs_clock_config_default(tick_ns) with fields overridden by name (window_ns=..., recent_ns=...)."""
    cfg = lib().rs_clock_config_default(int(tick_ns))
    names = dict(_Config._fields_)
    for k, v in overrides.items():
        if k not in names:
            raise TypeError(f"unknown rs_clock setting {k!r} (known: {', '.join(names)})")
        setattr(cfg, k, v if names[k] is ctypes.c_double else int(v))
    return cfg


class PassiveSync:
    """Device ticks -> host ns on the lower envelope (one rs_clock)."""

    def __init__(self, tick_ns: int, window_s: float | None = None, recent_s: float | None = None) -> None:
        over = {}
        if window_s is not None:
            over["window_ns"] = int(window_s * 1e9)
        if recent_s is not None:
            over["recent_ns"] = int(recent_s * 1e9)
        self._cfg = config(tick_ns, **over)
        self._c = lib().rs_clock_new(ctypes.byref(self._cfg))
        if not self._c:
            raise MemoryError("rs_clock_new: out of memory")

    def __del__(self) -> None:
        if getattr(self, "_c", None):
            lib().rs_clock_free(self._c)
            self._c = None

    def update(self, t_dev_ticks: int, t_host_ns: int) -> int:
        return lib().rs_clock_update(self._c, int(t_dev_ticks), int(t_host_ns))

    def update_many(self, t_dev_ticks: Sequence[int] | np.ndarray, t_host_ns: Sequence[int] | np.ndarray) -> np.ndarray:
        """update() for every pair in order; the estimates as an int64 array."""
        up = lib().rs_clock_update
        c = self._c
        return np.array([up(c, d, h) for d, h in zip(np.asarray(t_dev_ticks, np.int64).tolist(),
                                                     np.asarray(t_host_ns, np.int64).tolist())], np.int64)

    def map(self, t_dev_ticks: int) -> int:
        return lib().rs_clock_map(self._c, int(t_dev_ticks))

    @property
    def skew_ppm(self) -> float:
        return lib().rs_clock_skew_ppm(self._c)

    @property
    def resets(self) -> int:
        return lib().rs_clock_resets(self._c)


def causal_map(t_dev_ticks: Sequence[int] | np.ndarray, t_host_ns: Sequence[int] | np.ndarray,
               tick_ns: int) -> np.ndarray:
    """The online (causal) estimate for every pair, exactly as a service computes it (rs_service_stamp_read):
    the pairs of one read (consecutive pairs with one host time) are fed together, then each is stamped no later
    than the model that has seen the whole read maps it, unless the clock restarted since."""
    d = np.ascontiguousarray(t_dev_ticks, dtype=np.int64)
    h = np.ascontiguousarray(t_host_ns, dtype=np.int64)
    sync = PassiveSync(tick_ns)
    out = sync.update_many(d, h)
    if d.size == 0:
        return out
    starts = np.flatnonzero(np.r_[True, h[1:] != h[:-1]])
    ends = np.r_[starts[1:], d.size]
    groups = [(a, b) for a, b in zip(starts, ends) if b - a > 1]
    if not groups:
        return out
    # replay with the read boundaries: the same C core, fed pair by pair, mapped at each read's end
    sync = PassiveSync(tick_ns)
    out = np.empty_like(d)
    for a, b in zip(starts, ends):
        resets = np.empty(b - a, dtype=np.int64)
        for i in range(a, b):
            out[i] = sync.update(int(d[i]), int(h[i]))
            resets[i - a] = sync.resets
        end_resets = sync.resets
        for i in range(a, b):
            if resets[i - a] == end_resets:
                out[i] = min(out[i], sync.map(int(d[i])))
    return out


def two_sided_map(t_dev_ticks: Sequence[int] | np.ndarray, t_host_ns: Sequence[int] | np.ndarray, tick_ns: int,
                  window_s: float | None = None, **overrides: float) -> np.ndarray:
    """Offline re-fit over the whole log (rs_clock_fit_offline): each pair is mapped from the bins within half
    a window on either side, which is strictly better than the causal online fit. Device ticks must not
    decrease: split a log at device resets first. overrides: rs_clock_config_t fields (bin_ns, recent_ns...)."""
    d = np.ascontiguousarray(t_dev_ticks, dtype=np.int64)
    h = np.ascontiguousarray(t_host_ns, dtype=np.int64)
    if d.shape != h.shape or d.ndim != 1:
        raise ValueError(f"t_dev_ticks {d.shape} and t_host_ns {h.shape}: two 1-d arrays of one length wanted")
    out = np.empty_like(d)
    if window_s is not None:
        overrides["window_ns"] = int(window_s * 1e9)
    cfg = config(tick_ns, **overrides)
    rc = lib().rs_clock_fit_offline(ctypes.byref(cfg), d.ctypes.data, h.ctypes.data, d.size, out.ctypes.data)
    if rc == -2:
        raise ValueError("device time goes back in this log: split it at the device reset first")
    if rc != 0:
        raise MemoryError("rs_clock_fit_offline: out of memory")
    return out


# bins of one envelope_line window: the C fit holds at most RS_CLOCK_MAX_BINS (512) and fits every bin (cost
# ~ bins^2); 250 gave the tools tests' camera re-fit the same figures as 500, four times faster
_LINE_MAX_BINS = 250


def envelope_line(x_ns: Sequence[float] | np.ndarray, y_ns: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """(a, b) of the lower envelope y = a + b x of the points (x ascending, ns; y = host minus device time, ns),
    as rs_clock fits one window: the lower-hull edge under the centroid for the slope, refined by least squares
    over the points near that line, the offset from the lowest point under that slope (so the line lies under
    every point). It is rs_clock_fit_offline over one window that holds every point (x, y rounded to ns;
    points closer together than span / 250 share a bin: its lowest point stands for it)."""
    x = np.asarray(x_ns, np.float64)
    y = np.asarray(y_ns, np.float64)
    if x.shape != y.shape or x.ndim != 1 or len(x) == 0:
        raise ValueError(f"x {x.shape} and y {y.shape}: two non-empty 1-d arrays of one length wanted")
    if len(x) == 1:
        return float(y[0]), 0.0
    x0 = float(x[0])
    xi = np.round(x - x0).astype(np.int64)
    if np.any(np.diff(xi) < 0):
        raise ValueError("envelope_line: x must be in ascending order")
    span = int(xi[-1])
    if span == 0:
        return float(y.min()), 0.0
    yi = np.round(y).astype(np.int64)
    big = 4 * span + 4
    out = two_sided_map(xi, xi + yi, 1, bin_ns=max(1, span // _LINE_MAX_BINS + 1), window_ns=big, recent_ns=big,
                        max_skew_ppm=1e6)
    # every bin was fitted from the same window (all of it): one line; read it back at both ends
    host0 = int(xi[0] + yi[0])
    e0 = float(out[0] - host0)                   # a + b * 0 relative to the first point (x = 0, y = yi[0])
    e1 = float(out[-1] - host0) - span
    b = (e1 - e0) / span
    a = e0 + float(yi[0]) - b * x0
    return a, b
