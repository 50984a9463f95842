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
        self.gap_ns = 2_000_000_000
        self.tick_ns = None
        self._pending = []          # pass-1 batches held until the tick is known
        self._pending_n = 0
        self.segments = []          # (dev0, host0) per segment
        self.seg_n = np.zeros(0, np.int64)      # samples per segment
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
        self.accepted = set()       # segments whose re-fit passed the check against the online residuals
        self.outliers_below = 0     # pass 2: samples below their envelope (online times kept)

    # -- segmentation (identical in both passes)
    # A new segment starts where the online service would have reset (rs_clock's rules: a pair more than
    # STEP_BELOW_NS below the recent floor of the device->host residual, the device clock going back) or where the
    # pairs stop for a gap; a pair far above the floor (a stalled host, a counter stepping back) starts one too.
    # A segment of fewer than OUTLIER_MAX samples that the next pair leaves for the segment before it was an
    # outlier (a flipped bit in one t_dev, a garbled telegram): those samples keep their online times and the
    # segment before goes on as if they were not there: an outlier is not a new line.
    STEP_BELOW_NS = 5_000_000           # rs_clock's reset_below_ns default
    STEP_ABOVE_NS = 1_000_000_000       # rs_clock's reset_above_ns default
    FLOOR_SAMPLES = 16                  # the floor: lowest residual of the segment's last pairs (this many at least,
    FLOOR_WINDOW_NS = 3_000_000_000     # and all of the last 3 s)
    OUTLIER_MAX = 3

    def _segment(self, dev, host, state):
        """Segment index for every sample; state carries the segmenting across batches (None at the start)."""
        n = len(dev)
        seg = np.empty(n, np.int64)
        if n == 0:
            return seg, state
        if state is None:
            state = {"ref": (int(dev[0]), int(host[0])), "cur": -1, "next": 0, "info": {}, "prev": None,
                     "use": 0}
        st = {"ref": state["ref"], "cur": state["cur"], "next": state["next"], "prev": state["prev"],
              "use": state["use"],
              "info": {k: dict(v) for k, v in state["info"].items()}}
        d0, h0 = st["ref"]
        y = (host - h0).astype(np.float64) - (dev - d0).astype(np.float64) * self.tick_ns
        pd_, py, ph = st["prev"] if st["prev"] is not None else (int(dev[0]), float(y[0]), int(host[0]))
        ddev = dev - np.concatenate([[pd_], dev[:-1]])
        dy = y - np.concatenate([[py], y[:-1]])
        dh = host - np.concatenate([[ph], host[:-1]])
        gap = self.gap_ns
        cand = (ddev < 0) | (dy < -self.STEP_BELOW_NS) | (dy > self.STEP_ABOVE_NS) | (dh > gap)
        if st["cur"] < 0:
            cand[0] = True
        info = st["info"]
        K = self.FLOOR_SAMPLES

        def flush(a, b, s):
            if b <= a:
                return
            seg[a:b] = s
            inf = info[s]
            ty = np.concatenate([inf["tail"], y[a:b]])
            th = np.concatenate([inf["tail_h"], host[a:b]])
            # the floor's pairs: those of the last FLOOR_WINDOW_NS (a host stall lifts shorter runs of pairs
            # whole: their floor would be the stall's), at least K and at most 4096
            keep = max(K, int(np.count_nonzero(th >= th[-1] - self.FLOOR_WINDOW_NS)))
            inf["tail"], inf["tail_h"] = ty[-min(keep, 4096):], th[-min(keep, 4096):]
            inf["dev"], inf["host"] = int(dev[b - 1]), int(host[b - 1])
            inf["n"] += b - a

        def fits(inf, i):
            if inf["n"] == 0 or dev[i] < inf["dev"] or host[i] - inf["host"] > gap:
                return False
            floor = float(inf["tail"].min())
            return floor - self.STEP_BELOW_NS <= y[i] <= floor + self.STEP_ABOVE_NS

        cur, pos = st["cur"], 0
        for i in np.flatnonzero(cand).tolist():
            flush(pos, i, cur)
            pos = i
            if cur >= 0 and fits(info[cur], i):
                continue
            back = None
            if cur >= 0 and info[cur]["n"] < self.OUTLIER_MAX:
                for s in sorted(info, key=lambda k: -info[k]["last_use"]):
                    if s != cur and fits(info[s], i):
                        back = s
                        break
            if back is None:
                back = st["next"]
                st["next"] += 1
                info[back] = {"tail": np.zeros(0), "tail_h": np.zeros(0, np.int64), "dev": 0, "host": 0, "n": 0,
                              "last_use": 0}
            cur = back
            st["use"] += 1
            info[cur]["last_use"] = st["use"]
            if len(info) > 4:                      # the current and the few before it are all a pair returns to
                for s in sorted(info, key=lambda k: info[k]["last_use"])[:len(info) - 4]:
                    del info[s]
        flush(pos, n, cur)
        st["cur"] = cur
        st["prev"] = (int(dev[-1]), float(y[-1]), int(host[-1]))
        return seg, st

    def add(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray, sync: np.ndarray) -> None:
        t_dev = np.asarray(t_dev, np.int64)
        if getattr(self, "_gave_up", False) or len(t_dev) == 0:
            return                                  # a batch without a decodable sample of the channel
        if self.tick_ns is None:
            self._pending.append((t_dev, np.asarray(t_host_ns, np.int64), np.asarray(t_ns_online, np.int64),
                                  np.asarray(sync, np.int8)))
            self._pending_n += len(t_dev)
            d = np.concatenate([p[0] for p in self._pending])
            h = np.concatenate([p[1] for p in self._pending])
            if self._pending_n >= 20 and h[-1] - h[0] >= 5_000_000_000 and d[-1] > d[0]:
                # nominal tick from the usual increment (robust to a step or an outlier in these seconds), then
                # the lower envelope of the longest segment it gives (arrival jitter only lifts points)
                dd, dh = np.diff(d), np.diff(h)
                ok = dd > 0
                if not ok.any():
                    self._gave_up = True
                    self._pending = []
                    return
                inc, cnt = np.unique(dd[ok], return_counts=True)
                usual = inc[np.argmax(cnt)]
                self.gap_ns = max(2_000_000_000, 20 * int(np.median(dh[ok & (dd == usual)])))
                self.tick_ns = float(np.median(dh[ok & (dd == usual)])) / float(usual)
                seg, _ = self._segment(d, h, None)
                big = np.bincount(seg).argmax()
                m = np.flatnonzero(seg == big)
                dm = d[m]                           # pairs whose t_dev passes every one before (ascending x)
                m = m[np.concatenate([[True], dm[1:] > np.maximum.accumulate(dm)[:-1]])]
                # (host times that run backwards over the segment, wild values, give no tick)
                if len(m) >= 10 and d[m[-1]] > d[m[0]] and h[m[-1]] > h[m[0]]:
                    tick0 = (h[m[-1]] - h[m[0]]) / (d[m[-1]] - d[m[0]])
                    x = (d[m] - d[m[0]]) * tick0
                    y = (h[m] - h[m[0]]) - x
                    # the lowest pair of each bin, without those far below their neighbours (a t_dev too large)
                    kb = np.floor(x / self.bin_ns).astype(np.int64)
                    st = np.flatnonzero(np.concatenate([[True], kb[1:] != kb[:-1]]))
                    grp = np.repeat(np.arange(len(st)), np.diff(np.append(st, len(kb))))
                    ymin = np.minimum.reduceat(y, st)
                    hit = np.flatnonzero(y == ymin[grp])
                    hit = hit[np.concatenate([[True], grp[hit][1:] != grp[hit][:-1]])]
                    px, py = x[hit], y[hit]
                    keep = _not_low_outliers(px, py)
                    a, b = clock.envelope_line(px[keep], py[keep])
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
        bc = np.bincount(seg)
        if len(bc) > len(self.seg_n):
            self.seg_n = np.concatenate([self.seg_n, np.zeros(len(bc) - len(self.seg_n), np.int64)])
        self.seg_n[:len(bc)] += bc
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
        # the online times' own residual floor per (bin, sync): host arrival minus the online time, lowest
        qmin, tq = _min_with(st2, (y - r)[o2], tns[o2])
        self._off_parts.append((uk, cnt.astype(np.int64), sx, r0.astype(np.int64), sdr, qmin, tq))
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
            k, n, sx, r0, sdr, q, tq = (np.concatenate(c) for c in zip(*self._off_parts))
            o = np.argsort(k, kind="stable")
            k, n, sx, r0, sdr, q, tq = k[o], n[o], sx[o], r0[o], sdr[o], q[o], tq[o]
            st = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
            cnt = np.diff(np.append(st, len(k)))
            r0f = np.repeat(r0[st], cnt)
            self._off_parts = [(k[st], np.add.reduceat(n, st), np.add.reduceat(sx, st), r0[st],
                                np.add.reduceat(sdr + (r0 - r0f).astype(np.float64) * n, st),
                                *_min_with(st, q, tq))]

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
        self.sample_tol = {}
        self.dropped_bins = {}
        self.fit_window = {}
        self._bin_counts = {}
        if self._off_parts:
            k2, n2 = self._off_parts[0][0], self._off_parts[0][1]
            for key, cnt in zip((k2 >> 2).tolist(), n2.tolist()):
                self._bin_counts[key] = self._bin_counts.get(key, 0) + cnt
        for s in range(len(self.segments)):
            m = mseg == s
            if not m.any() or self.seg_n[s] < self.OUTLIER_MAX:
                continue                                   # an outlier's segment: its samples keep online times
            o = np.lexsort((my[m], mx[m]))                 # by x, then y
            px = mx[m][o]
            py = my[m][o]
            keep = _not_low_outliers(px, py)
            self.dropped_bins[s] = (mk[m][o][~keep] & ((1 << 40) - 1))
            bb = (mk[m][o] & ((1 << 40) - 1))[keep]
            px, py = px[keep], py[keep]
            if len(px) < 2:
                continue
            # the bin minima through rs_clock_fit_offline: E at each minimum from the minima within half a window
            # on either side, exactly as the C offline fit maps a whole log (its bins of fit_bin_ns hold the
            # lowest of our bins: the same minima it would find in the raw samples). The longest window first;
            # a shorter one where the device clock's rate swings faster than it follows (its residual floor
            # wanders less by more than the arrival scatter allows)
            xi = np.round(px).astype(np.int64)
            best = None
            for win, fbin, rec in self._windows():
                env = clock.two_sided_map(xi, xi + np.round(py).astype(np.int64), 1, window_ns=win, bin_ns=fbin,
                                          recent_ns=rec)
                ey = (env - xi).astype(np.float64)
                w = self._floor_wander(bb, py - ey, s)
                if best is None or (w is not None and best[1] is not None and best[1] > self.FOLLOW_MIN_NS and
                                    w < best[1] * self.WINDOW_GAIN - self.CHECK_MARGIN_NS):
                    best = (ey, w, win)
            if best[2] == self._windows()[0][0] and px[-1] - px[0] <= best[2] / 2:
                # the longest window holds the whole segment on either side of every instant: one line, the lower
                # hull's edge under the centroid, under every bin (rs_clock's least-squares refinement over the
                # bins within 50 us of it tilts the line where the delivery floor rises with the load: 0.3 ppm,
                # 13 us across the simulated rig's minute, and lifts it off the lowest arrivals)
                a, b = _hull_line(px, py)
                best = (a + b * px, best[1], best[2])
            ey = best[0]
            self.fit_window[s] = best[2]
            self.env[s] = (px, ey)
            # a sample this far below the envelope cannot be (arrivals are never early): its t_dev is wrong
            r = py - ey
            self.sample_tol[s] = max(20_000.0, 10 * 1.4826 * float(np.median(np.abs(r - np.median(r)))))
            k = np.searchsorted(px, px + 10e9)          # skew: the envelope's slope over about 10 s
            ok = k < len(px)
            if ok.any():
                skews.extend(((ey[k[ok]] - ey[ok]) / (px[k[ok]] - px[ok])).tolist())
        # offsets per (seg, sync): o = h_online - host0 - x - E(x) at each bin, then a centred running median
        self.off = {}
        if self._off_parts:
            ok2, on, osx, or0, osdr, oq, otq = self._off_parts[0]
        else:
            ok2 = on = or0 = np.zeros(0, np.int64)
            osx = osdr = oq = np.zeros(0)
            otq = np.zeros(0, np.int64)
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
        # the offset is the channel's constant delay D (wire time + the --latency-us the service takes off): the
        # service stamps a sample at min(its envelope's map, the read's arrival) - D, so arrival - online time is
        # D exactly wherever the sample arrived on or below the online envelope (a new low) and more elsewhere:
        # D is the least arrival - online time of the channel (LOCKED ones through the PPS re-fit back to host).
        # The re-fit time is then the two-sided envelope minus D: it rests on the lowest arrivals of both sides,
        # where the online envelope, causal, rides above them by its wander (a median of the online times
        # against the envelope as offset carried that wander, and its median error, into the re-fit)
        # Where the log holds the service's FREE start, replaying rs_clock over it gives D exactly (no host->GPS
        # map in it); otherwise the touches of LOCKED samples, taken back to host through the PPS re-fit
        self.offset_source = "online LOCKED samples through the PPS re-fit"
        o_free = None
        if getattr(self, "delay_ns", None) is not None:
            o_free = -float(self.delay_ns)
            self.offset_source = "FREE start replayed through rs_clock (delay %d ns, spread %d ns)" % (
                self.delay_ns, self.delay_spread_ns)
        else:
            d_min = self._least_delay(ok2, osy, oq, otq, pps)
            if d_min is not None:
                o_free = -float(d_min)
                self.offset_source = (f"the service's constant delay: the least arrival - online time that "
                                      f"{self.TOUCH_BINS} bins share, {d_min} ns")
        if o_free is not None:
            for key, (xm, om, ref, on_host) in list(self.off.items()):
                if on_host:
                    self.off[key] = (xm, np.full(len(xm), o_free), ref, on_host)
        self.pps = pps
        self.ready = True
        self.seg_check = self._check_segments(mk, my, mx, ok2, on, osx, or0, osdr, oq, otq, pps)
        self._min_parts = []
        self._off_parts = []
        outl = int(sum(int(n) for n in self.seg_n if n < self.OUTLIER_MAX))
        kept = [c for c in self.seg_check if not c["refit"]]
        self.stats = {"refit": True, "tick_ns": self.tick_ns, "segments": len(self.segments),
                      "outlier_samples": outl,
                      "outliers": "samples whose t_dev leaves their segment and comes back (a flipped bit, a garbled "
                                  "message) or lies below the envelope: online times kept, t_refit false",
                      "segments_refitted": len(self.seg_check) - len(kept),
                      "segments_online_kept": len(kept),
                      "segment_checks": self.seg_check[:50],
                      "samples": self.samples,
                      "skew_ppm_median": float(np.median(skews) * 1e6) if skews else 0.0,
                      "window_s": self.window_ns / 1e9, "bin_s": self.bin_ns / 1e9,
                      "fit": f"rs_clock_fit_offline (bins {self.fit_bin_ns / 1e9:g} s, "
                             f"recent {self.recent_ns / 1e9:g} s)",
                      "offset_from": getattr(self, "offset_source", None),
                      "host_to_gps": "pps two-sided re-fit" if pps is not None and pps.ok else "online (no PPS in log)"}

    TOUCH_BINS = 3
    TOUCH_TOL_NS = 2_000.0

    def _least_delay(self, ok2, osy, oq, otq, pps):
        """The least arrival - online host time over the channel's fitted segments (None without such samples):
        FREE samples as they are, LOCKED/HOLDOVER ones taken back to host through the PPS re-fit."""
        oseg = ok2 >> 42
        m = np.isin(oseg, np.array(sorted(self.env), np.int64))
        free = m & (osy == SYNC_FREE)
        vals = [oq[free]]
        if pps is not None and pps.ok:
            lk = m & (osy != SYNC_FREE)
            if lk.any():
                vals.append(oq[lk] + (otq[lk] - pps.to_host(otq[lk])).astype(np.float64))
        v = np.sort(np.concatenate(vals))
        # the lowest value that TOUCH_BINS bins share within TOUCH_TOL_NS: a lone lower one is a sample the online
        # envelope mapped above its arrival (while it formed, or after a step), not a touch
        k = self.TOUCH_BINS
        if len(v) < k:
            return None
        close = np.flatnonzero(v[k - 1:] - v[:len(v) - k + 1] <= self.TOUCH_TOL_NS)
        if not len(close):
            return None
        lo = v[close[0]]
        return int(round(float(np.median(v[(v >= lo) & (v <= lo + self.TOUCH_TOL_NS)]))))

    # the re-fit replaces the online times of a segment only where its residual floor (host arrival minus the
    # time, lowest per bin) wanders less than the online times' own: a constant wire delay is a flat floor, a
    # wrong skew or a missed step a sloping or stepping one. The floors of single bins scatter with the arrival
    # delays (both fits see the same ones): CHECK_MARGIN_NS and CHECK_RATIO are that scatter's allowance.
    CHECK_MARGIN_NS = 2_000.0
    CHECK_RATIO = 1.1
    CHECK_SAMPLES = 12
    CHECK_GROUPS = 4
    CHECK_SPAN_NS = 4_000_000_000

    # the fit windows tried, longest first: (window, C fit bin, recent) ns; a shorter one is taken where it cuts
    # the residual floor's wander to below WINDOW_GAIN of the longer one's (minus CHECK_MARGIN_NS)
    WINDOWS = ((FIT_WINDOW_NS, FIT_BIN_NS, FIT_RECENT_NS), (30_000_000_000, 500_000_000, 10_000_000_000),
               (10_000_000_000, 500_000_000, 4_000_000_000))
    WINDOW_GAIN = 0.8
    # ... and only where the longest one's floor wanders by more than this: a delivery floor that the host's load
    # lifts (by up to ~40 us within a minute on the simulated rig) bends the residual floor like a crystal whose
    # rate moves, and a shorter window follows it (the truth does not move with the load: a 40 us rise over the
    # second half of a minute, followed by the 30 s window: p99 38.6 us against the online 30.9 us and the
    # longest window's 2 us); a crystal's swing of a few ppm over tens of seconds bends it by far more
    FOLLOW_MIN_NS = 60_000.0

    def _windows(self):
        return [w for w in self.WINDOWS if w[0] <= self.window_ns] or [self.WINDOWS[0]]

    def _groups(self, bins, count, span_ns):
        """Runs of consecutive bins (sorted bin indices) that hold CHECK_SAMPLES samples and span CHECK_SPAN_NS
        each: the floor of a run is its lowest bin's. Over shorter runs the floor is the arrival delays' (a
        0.5 s bin of a USB-held IMU is lifted by hundreds of us as often as not: the p95 of such floors was the
        same ~420 us for every model, right or wrong), over longer ones the delivery floor shows."""
        groups, cur, have = [], [], 0
        for b in bins:
            cur.append(b)
            have += count(b)
            if have >= self.CHECK_SAMPLES and (cur[-1] - cur[0] + 1) * self.bin_ns >= span_ns:
                groups.append(cur)
                cur, have = [], 0
        return groups

    def _floor_wander(self, bins, floor, s):
        """p95 of |floor - median| over groups of consecutive bins holding CHECK_SAMPLES samples or more (the
        group's lowest bin floor); None with fewer than CHECK_GROUPS groups."""
        fb = dict(zip(bins.tolist(), floor.tolist()))
        # bins of CHECK_SAMPLES (not CHECK_SPAN_NS: a short window passes through every long run's floor and
        # would always look flattest)
        groups = self._groups(sorted(fb), lambda b: self._bin_counts.get((s << 40) + b, 1), 0)
        if len(groups) < self.CHECK_GROUPS:
            return None
        g = np.array([min(fb[b] for b in grp) for grp in groups])
        return float(np.percentile(np.abs(g - np.median(g)), 95))

    def _check_segments(self, mk, my, mx, ok2, on, osx, or0, osdr, oq, otq, pps):
        checks = []
        bseg, bbin = mk >> 40, mk & ((1 << 40) - 1)
        oseg, obin, osy = ok2 >> 42, (ok2 >> 2) & ((1 << 40) - 1), ok2 & 3
        for s in range(len(self.segments)):
            c = {"segment": s, "samples": int(self.seg_n[s]), "t_dev_first": int(self.segments[s][0]),
                 "host_first_ns": int(self.segments[s][1])}
            checks.append(c)
            if s not in self.env:
                c.update(refit=False, reason=f"fewer than {self.OUTLIER_MAX} samples: outliers, online kept"
                         if self.seg_n[s] < self.OUTLIER_MAX else "too few bins to fit")
                continue
            if any((s, v) in self.off and not self.off[(s, v)][3] for v in (SYNC_LOCKED, SYNC_HOLDOVER)):
                self.accepted.add(s)
                c.update(refit=True, reason="not checked: no PPS in the log to take the online GPS times to host")
                continue
            mb = np.flatnonzero(bseg == s)
            mb = mb[~np.isin(bbin[mb], self.dropped_bins.get(s, []))]
            floor = dict(zip(bbin[mb].tolist(), (my[mb] - np.interp(mx[mb], *self.env[s])).tolist()))
            f_re, f_on = {}, {}
            js = np.flatnonzero(oseg == s)
            xms = osx[js] / on[js]
            locked = osy[js] != SYNC_FREE
            offs = np.full(len(js), np.nan)
            for sy in np.unique(osy[js]).tolist():
                if (s, sy) in self.off:
                    m = osy[js] == sy
                    offs[m] = np.interp(xms[m], *self.off[(s, sy)][:2])
            # the online floor's own sample back on host time (the GPS-host offset moves 15 us across a 0.5 s
            # bin at 30 ppm: taken at the bin's mean it tilted every LOCKED bin's online floor)
            corr = np.zeros(len(js))
            if locked.any():
                tq = otq[js][locked]
                corr[locked] = (tq - pps.to_host(tq)).astype(np.float64)
            qon = oq[js] + corr
            for b, q, off in zip(obin[js].tolist(), qon.tolist(), offs.tolist()):
                if b not in floor or off != off:            # no floor for the bin, or no offset for its sync
                    continue
                f_on[b] = min(f_on.get(b, np.inf), q)
                f_re[b] = min(f_re.get(b, np.inf), floor[b] - off)
            # bins grouped into runs of at least CHECK_SAMPLES samples: a floor from fewer pairs scatters with the
            # arrival delays, and the causal online fit, which follows each bin, would look better than it is
            nb = {}
            for j in np.flatnonzero(oseg == s).tolist():
                nb[int(obin[j])] = nb.get(int(obin[j]), 0) + int(on[j])
            groups = self._groups(sorted(f_on), nb.__getitem__, self.CHECK_SPAN_NS)
            if len(groups) < self.CHECK_GROUPS:
                self.accepted.add(s)
                c.update(refit=True, reason=f"fewer than {self.CHECK_GROUPS * self.CHECK_SAMPLES} samples to check "
                                            f"against the online times")
                continue
            fr = np.array([min(f_re[b] for b in g) for g in groups])
            fo = np.array([min(f_on[b] for b in g) for g in groups])
            # the raw pairs' floor about one straight line (a 2-parameter model that cannot follow the delays):
            # the scatter a right model shows too; the causal online fit rests on these same floors as it goes,
            # so its own floor can be flatter than the truth allows
            yb = {int(bbin[j]): (float(mx[j]), float(my[j])) for j in mb.tolist()}
            gx = np.array([yb[min(g, key=lambda b: yb[b][1])][0] for g in groups])
            gy = np.array([min(yb[b][1] for b in g) for g in groups])
            # Two such lines: the least-squares one (robust), and the line under every floor that most of them rest
            # on (the idle delivery floor): where the host's load lifts the floor for a while, the right times'
            # floor rises with it, as this line's does, while the online fit and a least-squares line follow some
            # of the rise and look flatter than the truth
            o = np.argsort(gx, kind="stable")
            sl = 0.0
            for a1, b1 in (_robust_line(gx, gy), _hull_line(gx[o], gy[o])):
                fl = gy - (a1 + b1 * gx)
                sl = max(sl, float(np.percentile(np.abs(fl - np.median(fl)), 95)))
            sr = float(np.percentile(np.abs(fr - np.median(fr)), 95))
            so = float(np.percentile(np.abs(fo - np.median(fo)), 95))
            ok = sr <= max(so, sl) * self.CHECK_RATIO + self.CHECK_MARGIN_NS
            c.update(refit=bool(ok), floor_wander_p95_ns={"refit": round(sr, 1), "online": round(so, 1),
                                                          "one_line": round(sl, 1)},
                     fit_window_s=self.fit_window.get(s, self.window_ns) / 1e9)
            if ok:
                self.accepted.add(s)
            else:
                c["reason"] = (f"re-fit residual floor wanders {sr / 1e3:.1f} us (p95) against the online times' "
                               f"{so / 1e3:.1f} us and one line's {sl / 1e3:.1f} us: online times kept")
        return checks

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
            if s not in self.env or s >= len(self.segments) or s not in self.accepted:
                continue
            dev0, host0 = self.segments[s]
            m = seg == s
            x = (dev[m] - dev0).astype(np.float64) * self.tick_ns
            xi = np.round(x).astype(np.int64)
            e = np.interp(x, *self.env[s])
            below = (host[m] - host0 - xi).astype(np.float64) - e < -self.sample_tol[s]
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
            res[below] = tns[m][below]
            dn[below] = False
            self.outliers_below += int(below.sum())
            self.stats["outlier_samples"] += int(below.sum())
            out[m] = res
            done[m] = dn
        return out, done


def _hull_line(x, y):
    """(a, b) of the line under every point (x ascending) that most of them rest on: of the lower convex hull's
    edges, the one with the most points within a typical height above it (the median height above the edge
    under the mean x, the line that minimises the sum of heights). The delivery floor is flat while the host is
    idle and rises with its load, never falls below: the idle floor is the line most bins touch; the edge under
    the mean x alone turns up the rise where the load grows after the middle of the log."""
    if len(x) < 2 or x[-1] == x[0]:
        return float(np.min(y)), 0.0
    hull = []
    for p in zip(x.tolist(), y.tolist()):
        while len(hull) >= 2 and ((hull[-1][0] - hull[-2][0]) * (p[1] - hull[-2][1]) -
                                  (hull[-1][1] - hull[-2][1]) * (p[0] - hull[-2][0])) <= 0:
            hull.pop()
        hull.append(p)
    if len(hull) < 2:
        return float(np.min(y)), 0.0
    xbar = float(np.mean(x))
    k = 0
    while k < len(hull) - 2 and hull[k + 1][0] < xbar:
        k += 1

    def line(j):
        (x0, y0), (x1, y1) = hull[j], hull[j + 1]
        b = (y1 - y0) / (x1 - x0) if x1 > x0 else 0.0
        return float(np.min(y - b * x)), b
    a, b = line(k)
    band = float(np.median(y - (a + b * x)))
    best = (int(np.count_nonzero(y - (a + b * x) <= band)), a, b)
    for j in range(len(hull) - 1):
        aj, bj = line(j)
        n = int(np.count_nonzero(y - (aj + bj * x) <= band))
        if n > best[0]:
            best = (n, aj, bj)
    return best[1], best[2]


def _min_with(starts, q, t):
    """Per group (groups begin at starts): the lowest q and the t of the sample that holds it."""
    qmin = np.minimum.reduceat(q, starts)
    grp = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(q))))
    hit = np.flatnonzero(q == qmin[grp])
    hit = hit[np.concatenate([[True], grp[hit][1:] != grp[hit][:-1]])]
    return qmin, t[hit]


LOW_WINDOW_NS = 5_000_000_000


def _not_low_outliers(x, y, window_ns=LOW_WINDOW_NS):
    """Mask of the bin minima to keep: drops those far below the lowest bins within window_ns on either side (a
    sample whose t_dev is too large lies below the floor, and a lower envelope would follow it). The reference
    is the line between the lowest bin on each side, not the adjacent bins: where the delivery delays are
    heavy-tailed (a USB-held INS, 5 telegrams a bin) the adjacent minima sit milliseconds above the floor as
    often as not, and a bin on the floor looked like an outlier (3 of the simulated rig's INS bins dropped, the
    envelope off its floor: a 0.8 ppm ramp). The allowance comes from the scatter of the local minima about
    that line (the floor's own wander), at least 20 us."""
    n = len(y)
    keep = np.ones(n, bool)
    if n < 3:
        return keep
    for _ in range(2):
        idx = np.flatnonzero(keep)
        if len(idx) < 3:
            break
        xx, yy = x[idx], y[idx]
        lo = np.searchsorted(xx, xx - window_ns, "left")
        hi = np.searchsorted(xx, xx + window_ns, "right")
        d = np.empty(len(xx))
        for i in range(len(xx)):
            left = lo[i] + int(np.argmin(yy[lo[i]:i])) if i > lo[i] else -1
            right = i + 1 + int(np.argmin(yy[i + 1:hi[i]])) if hi[i] > i + 1 else -1
            if left < 0 and right < 0:
                d[i] = 0.0
            elif left < 0 or right < 0:
                d[i] = yy[i] - yy[max(left, right)]
            else:
                w = (xx[i] - xx[left]) / max(xx[right] - xx[left], 1e-9)
                d[i] = yy[i] - (yy[left] + w * (yy[right] - yy[left]))
        m = d[d <= 0]                   # the local minima: their depth below the other side's is the floor's wander
        sig = 1.4826 * float(np.median(np.abs(m - np.median(m)))) if len(m) else 0.0
        low = d < -max(8 * sig, 20_000.0)
        if not low.any():
            break
        keep[idx[low]] = False
    return keep


def _running_median(x, y, window):
    """Centred running median of y over |x - x_k| <= window / 2 (x sorted)."""
    if len(x) == 0:
        return y
    lo = np.searchsorted(x, x - window / 2, "left")
    hi = np.searchsorted(x, x + window / 2, "right")
    return np.array([np.median(y[a:b]) for a, b in zip(lo, hi)])


# ---------------------------------------------------------------------------------------------------------------
# host -> GPS from the PPS channel


def _slope(x, y):
    """Least-squares slope of y on x; 0 when x does not spread (the same edge logged again and again)."""
    return float(np.polyfit(x, y, 1)[0]) if len(x) >= 2 and np.ptp(x) > 0 else 0.0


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
            r = r[np.isfinite(r)]
            mad = float(np.median(np.abs(r - np.median(r)))) * 1.4826 if len(r) else 0.0
            keep = np.abs(resid) <= max(5 * mad, 2000.0)      # NaN (a window of one host instant) is not kept
        self.hx, self.fit = hx[keep], fit[keep]
        self.ok = len(self.hx) >= 3
        if self.ok:
            n = min(len(self.hx), 20)
            self.slope_lo = _slope(self.hx[:n], self.fit[:n])
            self.slope_hi = _slope(self.hx[-n:], self.fit[-n:])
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
