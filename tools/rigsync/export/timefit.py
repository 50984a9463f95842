"""Offline two-sided re-fit of the clock models (device->host lower envelope, host->GPS from PPS) over a whole log."""
from __future__ import annotations

import numpy as np

from .. import clock

SYNC_FREE, SYNC_LOCKED, SYNC_HOLDOVER = 0, 1, 2
REFIT_TYPES = ("imu_t", "ins_t", "trigger_t")   # types whose t_ns comes from the device clock through rs_clock
# rs_clock_fit_offline's settings for the device clocks: its least-squares slope over the bins near the hull line
# wants a longer baseline than the online fit's (measured on the tools tests' IMU logs, 12 seeds: rms error
# 42 ns with these against 78 ns with the online defaults of 0.5 s bins, 60 s window, 15 s recent)
FIT_WINDOW_NS = 180_000_000_000
FIT_BIN_NS = 2_000_000_000
FIT_RECENT_NS = 60_000_000_000


# ---------------------------------------------------------------------------------------------------------------
# the C time core (rs_clock, through the ctypes binding rigsync.clock) holds the only lower-envelope fit, online
# (causal) and offline (two-sided); this module feeds it and keeps the bookkeeping (segments, bins, offsets)


class OnlineClock:
    """The online causal device->host fit, exactly as the services run it (rs_clock through rigsync.clock)."""

    def __init__(self, tick_ns: int) -> None:
        self._c = clock.PassiveSync(int(tick_ns))

    def update(self, t_dev: np.ndarray, t_host_ns: np.ndarray) -> np.ndarray:
        """Host time of each device instant on the causal envelope (arrays in, int64 array out)."""
        return self._c.update_many(t_dev, t_host_ns)

    def skew_ppm(self) -> float:
        return self._c.skew_ppm

    def close(self) -> None:
        self._c = None


# ---------------------------------------------------------------------------------------------------------------
# device clock -> host, per channel, streamed in two passes


class DeviceClockRefit:
    """Two-sided re-fit of one channel's device->host map, with bounded memory (per-bin aggregates only).

    pass 1: add(t_dev, t_host_ns, t_ns_online, sync) per batch; then finish(pps); pass 2: apply(...).
    Model: t_host_refit = host0 + E(x) + o(x), x = (t_dev - dev0) * tick_ns; E is the lower envelope of the
    (x, t_host - host0 - x) pairs fitted over a window centred on each instant (both directions in time), and
    o the offset between the online t_ns (taken to host time) and the envelope: its median over the segment
    keeps the constant delays the service subtracts (wire time, latency) and drops the causal fit's wander.
    (LOCKED samples of a log without PPS keep the online host->GPS map: there the online envelope, replayed
    exactly through rs_clock, is swapped for the two-sided one.) LOCKED samples then go through the re-fitted
    host->GPS map when PPS is in the log.
    """

    MERGE_EVERY = 64                # batches of per-bin aggregates held before they are folded together

    def __init__(self, channel: str, bin_ns: int = 500_000_000, window_ns: int = FIT_WINDOW_NS,
                 offset_window_ns: int = 20_000_000_000, jump_ns: int = 1_000_000_000,
                 fit_bin_ns: int = FIT_BIN_NS, recent_ns: int = FIT_RECENT_NS) -> None:
        self.channel = channel
        self.bin_ns = bin_ns
        self.window_ns = window_ns
        self.fit_bin_ns = fit_bin_ns
        self.recent_ns = recent_ns
        self.offset_window_ns = offset_window_ns
        self.jump_ns = jump_ns
        self.tick_ns = None
        self._pending = []          # pass-1 batches held until the tick is known
        self._pending_n = 0
        self.segments = []          # (dev0, host0) per segment
        self._last = None           # (dev, host, seg) of the previous sample (segmenting state)
        # per-bin aggregates as numpy arrays (a few tens of bytes per bin, not Python objects), merged by key
        self._min_parts = []        # (key = seg << 40 | bin, y_min, x_at_min) per batch, merged now and then
        self._off_parts = []        # (key2 = key << 2 | sync, n, sum_x, r0, sum_dr) per batch
        self.samples = 0
        self.ready = False
        self.stats = {}
        self._seg_state_pass2 = None
        self.delay_ns = None
        self._replicas = {}         # segment -> online rs_clock replica (pass 2, LOCKED without PPS only)

    # -- segmentation (identical in both passes)
    def _segment(self, dev, host, state):
        """Segment index for every sample; state is [(dev, host, seg)] of the previous sample or None."""
        seg = np.empty(len(dev), np.int64)
        if len(dev) == 0:
            return seg, state
        prev_dev = np.concatenate([[state[0] if state else dev[0]], dev[:-1]])
        prev_host = np.concatenate([[state[1] if state else host[0]], host[:-1]])
        ddev = dev - prev_dev
        dhost = host - prev_host
        brk = (ddev < 0) | (np.abs(dhost - ddev * self.tick_ns) > self.jump_ns)
        if state is None:
            brk[0] = True
        else:
            brk[0] = brk[0]
        base = state[2] if state else -1
        seg[:] = base + np.cumsum(brk)
        return seg, (int(dev[-1]), int(host[-1]), int(seg[-1]))

    def add(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray, sync: np.ndarray) -> None:
        t_dev = np.asarray(t_dev, np.int64)
        if getattr(self, "_gave_up", False):
            return
        if self.tick_ns is None:
            self._pending.append((t_dev, np.asarray(t_host_ns, np.int64), np.asarray(t_ns_online, np.int64),
                                  np.asarray(sync, np.int8)))
            self._pending_n += len(t_dev)
            d = np.concatenate([p[0] for p in self._pending])
            h = np.concatenate([p[1] for p in self._pending])
            if self._pending_n >= 20 and h[-1] - h[0] >= 5_000_000_000 and d[-1] > d[0]:
                # nominal tick from the lower envelope of the first seconds (arrival jitter only lifts points)
                tick0 = (h[-1] - h[0]) / (d[-1] - d[0])
                m = np.concatenate([[True], np.diff(d) > 0])
                x = (d[m] - d[0]) * tick0
                a, b = clock.envelope_line(x, (h[m] - h[0]) - x)
                self.tick_ns = float(tick0 * (1 + b))
                self._learn_delay(d, h, np.concatenate([p[2] for p in self._pending]),
                                  np.concatenate([p[3] for p in self._pending]))
                pend, self._pending = self._pending, []
                for p in pend:
                    self._add(*p)
            elif self._pending_n > 200_000 or h[-1] - h[0] > 120_000_000_000:
                self._gave_up = True          # the device clock does not advance (e.g. t_dev unused): no model
                self._pending = []
            return
        self._add(t_dev, np.asarray(t_host_ns, np.int64), np.asarray(t_ns_online, np.int64),
                  np.asarray(sync, np.int8))

    def _learn_delay(self, d, h, tns, sync):
        """The service's constant delay (wire time + latency) from its FREE start, replaying rs_clock exactly."""
        self.delay_ns = None
        nominal = float(f"{self.tick_ns:.2g}")          # the driver's nominal tick (5 ms, 100 us, ...)
        free = np.flatnonzero(sync != SYNC_FREE)
        n = int(free[0]) if len(free) else len(d)
        if n < 10 or np.any(np.diff(d[:n]) < 0):
            return
        clk = OnlineClock(int(round(nominal)))
        env = clk.update(d[:n], h[:n])
        clk.close()
        k = env - tns[:n]
        self.delay_ns = int(np.median(k))
        self.delay_spread_ns = int(k.max() - k.min())

    def _add(self, dev, host, tns, sync):
        self.samples += len(dev)
        seg, self._last = self._segment(dev, host, self._last)
        for s in np.unique(seg):
            s = int(s)
            if s >= len(self.segments):
                first = int(np.flatnonzero(seg == s)[0])
                self.segments.append((int(dev[first]), int(host[first])))
        dev0 = np.array([self.segments[s][0] for s in range(len(self.segments))], np.int64)[seg]
        host0 = np.array([self.segments[s][1] for s in range(len(self.segments))], np.int64)[seg]
        x = (dev - dev0).astype(np.float64) * self.tick_ns
        xi = np.round(x).astype(np.int64)
        y = (host - host0 - xi).astype(np.float64)
        b = np.floor(x / self.bin_ns).astype(np.int64)
        # per-bin minimum of y
        key = seg * (1 << 40) + b
        # one stable sort (the samples come in time order: nearly sorted already), then per-bin reductions
        order = np.argsort(key, kind="stable")
        ks, ys, xs = key[order], y[order], x[order]
        starts = np.flatnonzero(np.concatenate([[True], ks[1:] != ks[:-1]]))
        ymin = np.minimum.reduceat(ys, starts)
        grp = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(ks))))
        hit = np.flatnonzero(ys == ymin[grp])                      # earliest sample at the bin minimum
        hit = hit[np.concatenate([[True], grp[hit][1:] != grp[hit][:-1]])]
        self._min_parts.append((ks[starts], ymin, xs[hit]))
        # per-bin, per-sync sums of the online offset r = t_ns_online - host0 - x (int64 base per key)
        r = tns - host0 - xi
        key2 = key * 4 + sync.astype(np.int64)
        o2 = np.argsort(key2, kind="stable")
        k2s = key2[o2]
        st2 = np.flatnonzero(np.concatenate([[True], k2s[1:] != k2s[:-1]]))
        uk = k2s[st2]
        cnt = np.diff(np.append(st2, len(k2s)))
        sx = np.add.reduceat(x[o2], st2)
        rs = r[o2]
        r0 = rs[st2]                                               # first sample of each key in time order
        sdr = np.add.reduceat((rs - np.repeat(r0, cnt)).astype(np.float64), st2)
        self._off_parts.append((uk, cnt.astype(np.int64), sx, r0.astype(np.int64), sdr))
        if len(self._min_parts) >= self.MERGE_EVERY:
            self._merge_parts()

    def _merge_parts(self):
        """Folds the per-batch aggregates into one set per key: the earliest lowest point of each bin; counts,
        sums and the first r0 of each (bin, sync), later sums re-based on that r0."""
        if len(self._min_parts) > 1:
            k, y, x = (np.concatenate(c) for c in zip(*self._min_parts))
            o = np.argsort(k, kind="stable")
            k, y, x = k[o], y[o], x[o]
            st = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
            ymin = np.minimum.reduceat(y, st)
            grp = np.repeat(np.arange(len(st)), np.diff(np.append(st, len(k))))
            hit = np.flatnonzero(y == ymin[grp])
            hit = hit[np.concatenate([[True], grp[hit][1:] != grp[hit][:-1]])]
            self._min_parts = [(k[st], ymin, x[hit])]
        if len(self._off_parts) > 1:
            k, n, sx, r0, sdr = (np.concatenate(c) for c in zip(*self._off_parts))
            o = np.argsort(k, kind="stable")
            k, n, sx, r0, sdr = k[o], n[o], sx[o], r0[o], sdr[o]
            st = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
            cnt = np.diff(np.append(st, len(k)))
            r0f = np.repeat(r0[st], cnt)
            self._off_parts = [(k[st], np.add.reduceat(n, st), np.add.reduceat(sx, st), r0[st],
                                np.add.reduceat(sdr + (r0 - r0f).astype(np.float64) * n, st))]

    def finish(self, pps: PpsRefit | None = None) -> None:
        """Fits E and o from the pass-1 aggregates; pps is a fitted PpsRefit or None."""
        if self.tick_ns is None:
            self.stats = {"refit": False, "reason": "too few samples to learn the device tick"}
            return
        self.env = {}
        skews = []
        self._merge_parts()
        mk, my, mx = self._min_parts[0] if self._min_parts else (np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
        mseg = mk >> 40
        for s in range(len(self.segments)):
            m = mseg == s
            if not m.any():
                continue
            o = np.lexsort((my[m], mx[m]))                 # by x, then y
            px = mx[m][o]
            py = my[m][o]
            # the bin minima through rs_clock_fit_offline: E at each minimum from the minima within half a window
            # on either side, exactly as the C offline fit maps a whole log (its bins of fit_bin_ns hold the
            # lowest of our bins: the same minima it would find in the raw samples)
            xi = np.round(px).astype(np.int64)
            env = clock.two_sided_map(xi, xi + np.round(py).astype(np.int64), 1, window_ns=self.window_ns,
                                      bin_ns=self.fit_bin_ns, recent_ns=self.recent_ns)
            ey = (env - xi).astype(np.float64)
            self.env[s] = (px, ey)
            k = np.searchsorted(px, px + 10e9)          # skew: the envelope's slope over about 10 s
            ok = k < len(px)
            if ok.any():
                skews.extend(((ey[k[ok]] - ey[ok]) / (px[k[ok]] - px[ok])).tolist())
        # offsets per (seg, sync): o = h_online - host0 - x - E(x) at each bin, then a centred running median
        self.off = {}
        if self._off_parts:
            ok2, on, osx, or0, osdr = self._off_parts[0]
        else:
            ok2 = on = or0 = np.zeros(0, np.int64)
            osx = osdr = np.zeros(0)
        oseg, obin, osy = ok2 >> 42, (ok2 >> 2) & ((1 << 40) - 1), ok2 & 3
        for s, sy in sorted(set(zip(oseg.tolist(), osy.tolist()))):
            if s not in self.env:
                continue
            m = np.flatnonzero((oseg == s) & (osy == sy))
            m = m[np.argsort(obin[m], kind="stable")]
            xm = osx[m] / on[m]
            r0 = or0[m]
            dr = osdr[m] / on[m]
            host0 = self.segments[s][1]
            if sy != SYNC_FREE:
                if pps is None or not pps.ok:
                    ref = int(np.median(r0))          # stays on the online GPS base: offset relative to ref
                    o = (r0 - ref).astype(np.float64) + dr - np.interp(xm, *self.env[s])
                    self.off[(s, sy)] = (xm, _running_median(xm, o, self.offset_window_ns), ref, False)
                    continue
                # online GPS time of the bin mean -> host through the re-fitted PPS map
                tns = host0 + np.round(xm).astype(np.int64) + r0 + np.round(dr).astype(np.int64)
                h = pps.to_host(tns)
                o = (h - host0 - np.round(xm).astype(np.int64)).astype(np.float64) - np.interp(xm, *self.env[s])
                self.off[(s, sy)] = (xm, np.full(len(xm), np.median(o)), 0, True)
            else:
                o = r0.astype(np.float64) + dr - np.interp(xm, *self.env[s])
                self.off[(s, sy)] = (xm, np.full(len(xm), np.median(o)), 0, True)
        # the offset is the channel's constant delay (wire time, latency): where FREE samples exist their
        # offset is clean (no host->GPS map in it), so it serves the LOCKED ones of every segment too
        self.offset_source = "online LOCKED samples through the PPS re-fit"
        if getattr(self, "delay_ns", None) is not None:
            o_free = -float(self.delay_ns)
            self.offset_source = "FREE start replayed through rs_clock (delay %d ns, spread %d ns)" % (
                self.delay_ns, self.delay_spread_ns)
            for key, (xm, om, ref, on_host) in list(self.off.items()):
                if on_host:
                    self.off[key] = (xm, np.full(len(xm), o_free), ref, on_host)
        self.pps = pps
        self.ready = True
        self._min_parts = []
        self._off_parts = []
        self.stats = {"refit": True, "tick_ns": self.tick_ns, "segments": len(self.segments),
                      "samples": self.samples,
                      "skew_ppm_median": float(np.median(skews) * 1e6) if skews else 0.0,
                      "window_s": self.window_ns / 1e9, "bin_s": self.bin_ns / 1e9,
                      "fit": f"rs_clock_fit_offline (bins {self.fit_bin_ns / 1e9:g} s, "
                             f"recent {self.recent_ns / 1e9:g} s)",
                      "offset_from": getattr(self, "offset_source", None),
                      "host_to_gps": "pps two-sided re-fit" if pps is not None and pps.ok else "online (no PPS in log)"}

    def apply(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray,
              sync: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t_ns re-fitted, mask of samples that were re-fitted) for one batch, in pass-2 order."""
        dev = np.asarray(t_dev, np.int64)
        host = np.asarray(t_host_ns, np.int64)
        tns = np.asarray(t_ns_online, np.int64)
        sync = np.asarray(sync, np.int8)
        out = tns.copy()
        done = np.zeros(len(dev), bool)
        if not self.ready or len(dev) == 0:
            return out, done
        seg, self._seg_state_pass2 = self._segment(dev, host, self._seg_state_pass2)
        for s in np.unique(seg).tolist():
            if s not in self.env or s >= len(self.segments):
                continue
            dev0, host0 = self.segments[s]
            m = seg == s
            x = (dev[m] - dev0).astype(np.float64) * self.tick_ns
            xi = np.round(x).astype(np.int64)
            e = np.interp(x, *self.env[s])
            sy = sync[m]
            res = out[m]
            dn = done[m]
            e_online = None
            if any((s, v) in self.off and not self.off[(s, v)][3] for v in np.unique(sy).tolist()):
                # LOCKED without PPS in the log: keep the online host->GPS map, replace only the online
                # device->host envelope (replayed exactly through rs_clock) by the two-sided one
                clk = self._replicas.get(s)
                if clk is None:
                    clk = self._replicas[s] = OnlineClock(int(round(float(f"{self.tick_ns:.2g}"))))
                e_online = clk.update(dev[m], host[m])
            for v in np.unique(sy).tolist():
                key = (s, v)
                if key not in self.off:
                    continue
                xm, om, ref, on_host = self.off[key]
                mm = sy == v
                o = np.interp(x[mm], xm, om)
                h = host0 + xi[mm] + np.round(e[mm] + o).astype(np.int64)
                if v == SYNC_FREE:
                    res[mm] = h
                    dn[mm] = True
                elif on_host:
                    g, inside = self.pps.to_gps(h)
                    res[mm] = np.where(inside, g, res[mm])
                    dn[mm] = inside
                else:
                    h_env = host0 + xi[mm] + np.round(e[mm]).astype(np.int64)
                    res[mm] = tns[m][mm] + (h_env - e_online[mm])
                    dn[mm] = True
            out[m] = res
            done[m] = dn
        return out, done


def _running_median(x, y, window):
    """Centred running median of y over |x - x_k| <= window / 2 (x sorted)."""
    if len(x) == 0:
        return y
    lo = np.searchsorted(x, x - window / 2, "left")
    hi = np.searchsorted(x, x + window / 2, "right")
    return np.array([np.median(y[a:b]) for a, b in zip(lo, hi)])


# ---------------------------------------------------------------------------------------------------------------
# host -> GPS from the PPS channel


class PpsRefit:
    """Two-sided fit of GPS time against host time from labelled PPS edges (robust local lines)."""

    def __init__(self, window_ns: int = 30_000_000_000, holdover_ns: int = 60_000_000_000) -> None:
        self.window_ns = window_ns
        self.holdover_ns = holdover_ns
        self._h = []
        self._g = []
        self.ok = False
        self.stats = {}

    def add(self, edge_host_ns: np.ndarray, gps_s: np.ndarray) -> None:
        edge_host_ns = np.asarray(edge_host_ns, np.int64)
        gps_s = np.asarray(gps_s, np.int64)
        m = gps_s >= 0
        self._h.append(edge_host_ns[m])
        self._g.append(gps_s[m])

    def finish(self) -> PpsRefit:
        h = np.concatenate(self._h) if self._h else np.zeros(0, np.int64)
        g = np.concatenate(self._g) * 1_000_000_000 if self._g else np.zeros(0, np.int64)
        order = np.argsort(h, kind="stable")
        h, g = h[order], g[order]
        if len(h) < 3:
            self.stats = {"edges": int(len(h)), "ok": False}
            return self
        self.h0, self.g0 = int(h[0]), int(g[0])
        hx = (h - self.h0).astype(np.float64)
        gy = (g - self.g0 - (h - self.h0)).astype(np.float64)    # GPS minus host drift, ns (small numbers)
        lo = np.searchsorted(hx, hx - self.window_ns / 2, "left")
        hi = np.searchsorted(hx, hx + self.window_ns / 2, "right")
        keep = np.ones(len(hx), bool)
        for _ in range(2):              # local least-squares lines, then again without the outliers
            fit = _window_lines(hx, gy, keep, lo, hi)
            resid = gy - fit
            r = resid[keep]
            mad = float(np.median(np.abs(r - np.median(r)))) * 1.4826 if len(r) else 0.0
            keep = np.abs(resid) <= max(5 * mad, 2000.0)
        self.hx, self.fit = hx[keep], fit[keep]
        self.ok = len(self.hx) >= 3
        if self.ok:
            n = min(len(self.hx), 20)
            self.slope_lo = np.polyfit(self.hx[:n], self.fit[:n], 1)[0]
            self.slope_hi = np.polyfit(self.hx[-n:], self.fit[-n:], 1)[0]
        self.stats = {"ok": self.ok, "edges": int(len(hx)), "rejected": int((~keep).sum()),
                      "residual_rms_ns": float(np.sqrt(np.mean(resid[keep] ** 2))) if keep.any() else None,
                      "window_s": self.window_ns / 1e9, "holdover_s": self.holdover_ns / 1e9}
        return self

    def _drift(self, hx):
        d = np.interp(hx, self.hx, self.fit)
        lo, hi = hx < self.hx[0], hx > self.hx[-1]
        d[lo] = self.fit[0] + self.slope_lo * (hx[lo] - self.hx[0])
        d[hi] = self.fit[-1] + self.slope_hi * (hx[hi] - self.hx[-1])
        return d

    def to_gps(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(GPS ns, inside coverage) for host ns."""
        h = np.asarray(h, np.int64)
        hx = (h - self.h0).astype(np.float64)
        g = self.g0 + (h - self.h0) + np.round(self._drift(hx)).astype(np.int64)
        inside = (hx >= self.hx[0] - self.holdover_ns) & (hx <= self.hx[-1] + self.holdover_ns)
        return g, inside

    def to_host(self, g: np.ndarray) -> np.ndarray:
        """host ns for GPS ns (inverse map, two fixed-point steps)."""
        g = np.asarray(g, np.int64)
        h = self.h0 + (g - self.g0)
        for _ in range(3):
            hx = (h - self.h0).astype(np.float64)
            h = self.h0 + (g - self.g0) - np.round(self._drift(hx)).astype(np.int64)
        return h


def _window_lines(x, y, w, lo, hi):
    """Value at x[k] of the least-squares line over the points lo[k]:hi[k] with weight w (0/1): cumulative sums."""
    w = w.astype(np.float64)
    xc = x - x.mean()

    def cs(v):
        return np.concatenate([[0.0], np.cumsum(v)])
    S = [cs(w), cs(w * xc), cs(w * y), cs(w * xc * xc), cs(w * xc * y)]
    n, sx, sy, sxx, sxy = (c[hi] - c[lo] for c in S)
    den = n * sxx - sx * sx
    ok = (n >= 2) & (np.abs(den) > 1e-9 * np.maximum(n * sxx, 1e-300))
    b = np.where(ok, (n * sxy - sx * sy) / np.where(ok, den, 1.0), 0.0)
    a = np.where(n > 0, (sy - b * sx) / np.maximum(n, 1), y)
    return a + b * xc


def _robust_line(x, y):
    if len(x) < 2:
        return (float(y[0]) if len(y) else 0.0), 0.0
    b, a = np.polyfit(x, y, 1)
    r = y - (a + b * x)
    s = max(float(np.median(np.abs(r))) * 1.4826 * 4, 1000.0)
    m = np.abs(r) <= s
    if m.sum() >= 2 and not m.all():
        b, a = np.polyfit(x[m], y[m], 1)
    return a, b
