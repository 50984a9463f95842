"""Offline two-sided re-fit of camera frame times (image_t): lower envelope of frame arrival against camera clock."""
from __future__ import annotations

import numpy as np

from ..clock import envelope_line
from .timefit import SYNC_FREE, OnlineClock, PpsRefit

# rigsync-camera (logger/camera/camera_time.c) stamps a frame's t_ns, the MIDDLE of exposure, in one of these ways
# (image_t.time_source says which):
#   1. TIME_TRIGGER, the trigger board: the frame matched a TRIGGER report: t_ns = trigger time + exposure/2.
#      That is the board's own time of the exposure start, better than any clock fit: kept as stamped.
#   2. TIME_PTP: the camera's timestamp while it is a PTP slave of the rig's master (TAI -> GPS): the camera's
#      own disciplined clock, nothing in the log is better: kept as stamped.
#   3. TIME_PASSIVE with a latched counter (GevTimestampControlLatch): rs_clock is fed (latched ticks, host
#      time of the latch: middle of the command's round trip) pairs four times a second and maps t_dev, plus
#      exposure/2. The service logs the quickest pair of each second in HEALTH (extras timestamp_latch_*):
#      re-fitted here by a weighted least-squares line through those pairs over a centred window (the latch
#      falls anywhere in the round trip, so the middle is unbiased while the online lower envelope of the
#      pairs leans early). A log without the pairs (an older service) keeps the online times: nothing in it
#      can improve on them.
#   4. TIME_PASSIVE on the frames: rs_clock_update(t_dev + exposure_ns, t_host) gives the host time of the
#      exposure end on the causal lower envelope, minus exposure/2; then host -> GPS through rs_timebase.
#      Re-fitted here: the same pairs, the lower envelope fitted over a window centred on each frame (both
#      directions in time) instead of the past only, the service's constant convention kept (the envelope
#      itself is "zero delay": the camera's fixed delay from exposure end to the first packet stays in, as
#      online), then host -> GPS through the two-sided PPS re-fit.
# The service feeds its passive sync with every frame (PTP and trigger-board ones too) and starts it over at
# each reconnect and each time the camera becomes a PTP slave again; the replay here does the same.

MODE_TRIGGER, MODE_PTP, MODE_LATCH, MODE_PASSIVE = ("trigger board", "PTP", "latched counter",
                                                  "passive sync on the frames")
TIME_PASSIVE, TIME_TRIGGER, TIME_PTP = 0, 1, 2   # image_t.time_source
LATCH_EXTRA = "timestamp_latches"       # camera HEALTH extra: accepted latches since start (> 0: latched clock)
RECONNECT_EXTRA = "reconnects"          # camera HEALTH extra: the service reset its clock at each reconnect
LATCH_PAIR_EXTRAS = ("timestamp_latch_t_dev_ns", "timestamp_latch_host_ns", "timestamp_latch_rtt_ns")
LATCH_MIN_PAIRS = 10                    # pairs a clock segment needs for the latch re-fit
LATCH_WINDOW_NS = 120_000_000_000       # latch pairs fitted over a window this long centred on each knot
COPIES_FRAME_HEADER = ("tag_detections_t", "camera_fix_t")   # types that copy their frame's header times
CONSISTENT_SPREAD_NS = 50_000           # online minus the replayed online model: robust spread allowed, ns
TRIM_MIN_RISE_NS = 20_000               # a low point is an outlier only if it lies this far below the next ones
SUPPORT_NS = 2.0                        # a point this close to the envelope line carries it (the C fit rounds to ns)


class CameraHealth:
    """What the camera services' HEALTH says about each image channel: latches, reconnect times."""

    def __init__(self) -> None:
        self.latches = {}               # channel -> max timestamp_latches seen
        self.reconnects = {}            # channel -> [(t_host_ns of the HEALTH, reconnects count)] at each change
        self.latch_pairs = {}           # channel -> [(t_dev ns, host ns, round trip ns)] (one a second)

    def add(self, t_host_ns: np.ndarray, channels: list[str | None], extra_names: list[list[str]],
            extra_values: list[list[int]]) -> None:
        for t, ch, names, vals in zip(np.asarray(t_host_ns).tolist(), channels, extra_names, extra_values):
            if ch is None or not names:
                continue
            d = dict(zip(names, (int(v) for v in vals)))
            if LATCH_EXTRA in d:
                self.latches[ch] = max(self.latches.get(ch, 0), d[LATCH_EXTRA])
            if all(k in d for k in LATCH_PAIR_EXTRAS) and d[LATCH_PAIR_EXTRAS[2]] > 0:
                self.latch_pairs.setdefault(ch, []).append(tuple(d[k] for k in LATCH_PAIR_EXTRAS))
            if RECONNECT_EXTRA in d and LATCH_EXTRA in d:        # camera services only
                r = self.reconnects.setdefault(ch, [])
                if not r or r[-1][1] != d[RECONNECT_EXTRA]:
                    r.append((int(t), d[RECONNECT_EXTRA]))


def robust_envelope_line(x: np.ndarray, y: np.ndarray, max_trim: int = 3) -> tuple[float, float, int]:
    """Lower envelope line (a, b) of y = a + b x (x sorted), and how many isolated low points it ignored.

    The line is rs_clock's, through rigsync.clock.envelope_line (the C fit over one window: the slope of the
    lower-hull edge under the centroid, refined by least squares over the points near that line, the offset
    from the lowest point under that slope). Before that, points too low (a corrupt t_dev, a logged exposure
    that was not the frame's) are dropped: the points the line rests on, as long as dropping them lifts the line
    at the centroid by much more than the spacing of the lowest delays expected from n points (8 mean
    residuals / n) and by more than TRIM_MIN_RISE_NS."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    keep = np.ones(len(x), bool)
    a, b = envelope_line(x, y)
    for _ in range(max_trim):
        xk, yk = x[keep], y[keep]
        n = len(xk)
        if n < 20:
            break
        r = yk - (a + b * xk)
        sup = r <= SUPPORT_NS                   # the points the line rests on
        if sup.sum() >= n // 10 or sup.all():
            break
        a2, b2 = envelope_line(xk[~sup], yk[~sup])
        xc = float(np.mean(xk))
        if (a2 + b2 * xc) - (a + b * xc) <= max(8.0 * float(np.mean(r)) / n, TRIM_MIN_RISE_NS):
            break
        keep[np.flatnonzero(keep)[sup]] = False
        a, b = a2, b2
    return a, b, int((~keep).sum())


class CameraFrameRefit:
    """Re-fit of one image channel's frame times; pass 1: add(); finish(pps, health); pass 2: apply().

    Memory: a few numbers per frame (frames are kilobytes to megabytes each in the log, so this stays a small
    fraction of the log). apply() looks frames up by (t_dev, t_host_ns), so it serves the channels that copy a
    frame's header too (TAGS, FIX) and callers without the exposure column (inspect)."""

    def __init__(self, channel: str, window_ns: int | None = None, min_window_ns: int = 120_000_000_000,
                 max_window_ns: int = 600_000_000_000, window_frames: int = 1000, knot_ns: int = 5_000_000_000,
                 jump_ns: int = 1_000_000_000) -> None:
        self.channel = channel
        self.window_ns = window_ns
        self.min_window_ns = min_window_ns
        self.max_window_ns = max_window_ns
        self.window_frames = window_frames
        self.knot_ns = knot_ns
        self.jump_ns = jump_ns
        self._parts = []
        self.ready = False
        self.stats = {}

    def add(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray, sync: np.ndarray,
            exposure_us: np.ndarray, trigger_seq: np.ndarray, time_source: np.ndarray | None = None) -> None:
        n = len(t_dev)
        src = np.zeros(n, np.int8) if time_source is None else np.asarray(time_source, np.int8)
        self._parts.append((np.asarray(t_dev, np.int64), np.asarray(t_host_ns, np.int64),
                            np.asarray(t_ns_online, np.int64), np.asarray(sync, np.int8),
                            np.asarray(exposure_us, np.float64), np.asarray(trigger_seq, np.int64), src))

    # -- the fit

    def finish(self, pps: PpsRefit | None = None, health: CameraHealth | None = None) -> None:
        health = health or CameraHealth()
        if not self._parts:
            self.stats = {"refit": False, "reason": "no frames"}
            return
        dev, host, tns, sync, exp_us, tseq, src = (np.concatenate(c) for c in zip(*self._parts))
        self._parts = []
        n = len(dev)
        exp_ns = np.round(np.where(np.isfinite(exp_us), exp_us, 0.0) * 1000.0).astype(np.int64)
        trig = (src == TIME_TRIGGER) | (tseq >= 0)
        ptp = (src == TIME_PTP) & ~trig
        out = tns.copy()
        done = np.zeros(n, bool)
        latches = health.latches.get(self.channel, 0)
        st = {"refit": False, "frames": int(n), "modes": {MODE_TRIGGER: int(trig.sum())},
              "kept_trigger_board": "frames timed by the sync board's trigger report keep that time "
                                    "(the board's own time of the exposure start: better than any clock fit)"}
        if ptp.any():
            st["modes"][MODE_PTP] = int(ptp.sum())
            st["kept_ptp"] = ("frames timed by the camera's PTP clock (a slave of the rig's master) keep that time: "
                              "nothing in the log is better")
        self._table(dev, host, out, done)
        passive = ~trig & ~ptp
        if latches > 0:
            st["modes"][MODE_LATCH] = int(passive.sum())
            pairs = health.latch_pairs.get(self.channel, [])
            if len(pairs) < LATCH_MIN_PAIRS:
                st["reason"] = (f"the camera clock was fitted online on latched counter readings (HEALTH "
                                f"{LATCH_EXTRA} = {latches}) that this log does not hold (a camera service older "
                                f"than the HEALTH extras {', '.join(LATCH_PAIR_EXTRAS)}); a re-fit on the frames' "
                                f"arrival would only add their delay jitter, so the online times are kept")
                self.stats = st
                return
            self._finish_latched(dev, host, tns, sync, exp_ns, passive, ptp, pairs, pps, st, out, done)
            return
        st["modes"][MODE_PASSIVE] = int(passive.sum())
        if not passive.any():
            st["reason"] = "every frame is timed by the trigger board or PTP (kept as stamped)"
            self.stats = st
            return

        x = dev + exp_ns                        # the camera-clock instant the service pairs with t_host
        # the online model replayed exactly (rs_clock in C, reset where the service reset it)
        ptp_on = np.concatenate([[False], ptp[1:] & ~ptp[:-1]])      # the camera became a PTP slave (again)
        ptp_change = np.concatenate([[False], ptp[1:] != ptp[:-1]])
        replay = self._replay(x, host, health.reconnects.get(self.channel, []), ptp_on)
        mid_online_model = replay - exp_ns // 2
        # which base each passive frame's online t_ns is on, and that base's host time
        free = passive & (sync == SYNC_FREE)
        gps = passive & (sync != SYNC_FREE)
        have_pps = pps is not None and pps.ok
        k_free = (tns - mid_online_model)[free]
        if have_pps and gps.any():
            k_gps = pps.to_host(tns[gps]) - mid_online_model[gps]
        else:
            k_gps = np.zeros(0, np.int64)
        k = k_free if len(k_free) >= 5 else k_gps
        if len(k) == 0 and not gps.any():
            # a few FREE frames and no PPS: too few to check the online model against, nothing to fit
            st["reason"] = (f"{int(free.sum())} FREE frame(s) without PPS: too few to re-fit (5 needed); "
                            f"the online times are kept")
            self.stats = st
            return
        if len(k) == 0 and gps.any():
            # LOCKED without PPS in the log: the online GPS map stays; check the model on the GPS base,
            # detrended (the host runs at a few ppm against GPS)
            kk = (tns - mid_online_model)[gps].astype(np.float64)
            xx = (host[gps] - host[gps][0]).astype(np.float64)
            # a trend only where the host times spread (equal host times give polyfit a singular system)
            kk = kk - np.polyval(np.polyfit(xx, kk, 1), xx) if len(kk) > 2 and np.ptp(xx) > 0 else kk - kk.mean()
            spread = float(1.4826 * np.median(np.abs(kk - np.median(kk))))
            c = 0
        else:
            c = int(np.median(k))
            spread = float(1.4826 * np.median(np.abs(k - c)))
        st["online_model_check"] = {
            "frames": int(len(k)) if len(k) else int(gps.sum()),
            "against": "FREE frames" if len(k_free) >= 5 else ("LOCKED frames through the PPS re-fit" if len(k)
                                                                 else "LOCKED frames, detrended"),
            "constant_ns": c, "robust_spread_ns": spread}
        if spread > CONSISTENT_SPREAD_NS:
            st["reason"] = (f"the online frame times do not follow the service's passive sync of t_dev "
                            f"(robust spread {spread / 1000:.0f} us against the replayed rs_clock): another "
                            f"clock mode (PTP?) stamped them; the online times are kept")
            self.stats = st
            return

        env, segs, info = self._envelope(x, host, ptp_change, ~ptp)
        mid = x + env - exp_ns // 2 + c        # host time of mid-exposure, the service's convention
        if free.any():
            out[free] = mid[free]
            done[free] = True
        if gps.any():
            if have_pps:
                g, inside = pps.to_gps(mid[gps])
                out[gps] = np.where(inside, g, tns[gps])
                done[gps] = inside
            else:
                # keep the online host -> GPS map, swap the causal envelope for the two-sided one
                out[gps] = tns[gps] + (x + env - replay)[gps]
                done[gps] = True
        self._table(dev, host, out, done)
        resid = (tns - out)[done]
        st.update({
            "refit": True,
            "model": "t_ns = GPS(E(t_dev + exposure) - exposure/2 + c): E the lower envelope of (t_dev + "
                     "exposure, t_host) fitted over a centred window (both directions), c the service's constant "
                     "(median of the online times against rs_clock replayed on the same pairs)",
            "segments": int(segs), "window_s": info["window_ns"] / 1e9, "knot_s": self.knot_ns / 1e9,
            "skew_ppm_median": info["skew_ppm"], "trimmed_low_points": info["trimmed"],
            "envelope_residual_p50_us": info["resid_p50_ns"] / 1000.0,
            "host_to_gps": "pps two-sided re-fit" if have_pps else "online (no PPS in log)",
            "online_minus_refit_us": {"p50": float(np.median(resid)) / 1000.0 if len(resid) else None,
                                      "p99_abs": float(np.percentile(np.abs(resid), 99)) / 1000.0
                                      if len(resid) else None},
        })
        if not done[passive].all():
            st["not_refitted_passive"] = int((~done[passive]).sum())
        self.stats = st
        self.ready = True

    def _finish_latched(self, dev, host, tns, sync, exp_ns, passive, ptp, pairs, pps, st, out, done):
        """The latched-counter model re-fitted from the logged pairs: t_mid_host = t_dev + L(t_dev) + exposure/2."""
        pr = np.array(sorted(set(pairs)), np.int64).reshape(-1, 3)
        pdev, phost, prtt = pr[:, 0], pr[:, 1], pr[:, 2]
        # the frames' clock segments (counter jumps, PTP on/off); each takes the pairs on its clock
        n = len(dev)
        brk = np.concatenate([[True], (np.diff(dev) < -self.jump_ns) |
                              (np.abs(np.diff(host) - np.diff(dev)) > self.jump_ns) | (ptp[1:] != ptp[:-1])])
        seg = np.cumsum(brk) - 1
        have_pps = pps is not None and pps.ok
        mid = np.zeros(n, np.int64)
        fitted = np.zeros(n, bool)
        used, segs = 0, 0
        for s in range(int(seg[-1]) + 1):
            ii = np.flatnonzero((seg == s) & passive)
            if len(ii) == 0:
                continue
            off = float(np.median(host[ii] - dev[ii]))          # host - dev of the frames: delay of ms only
            m = (np.abs((phost - pdev) - off) < self.jump_ns) & (phost >= host[ii].min() - 5_000_000_000) & \
                (phost <= host[ii].max() + 5_000_000_000)
            if m.sum() < LATCH_MIN_PAIRS:
                continue
            segs += 1
            used += int(m.sum())
            o = np.argsort(pdev[m], kind="stable")
            d0 = int(pdev[m][o[0]])
            px = (pdev[m][o] - d0).astype(np.float64)
            py = ((phost[m][o] - pdev[m][o]) - int(off)).astype(np.float64)
            w = 1.0 / np.maximum(prtt[m][o].astype(np.float64), 1000.0) ** 2
            xq = (dev[ii] - d0).astype(np.float64)
            knots = np.append(np.arange(min(px[0], xq.min()), max(px[-1], xq.max()), self.knot_ns),
                              max(px[-1], xq.max()))
            ev = np.array([_window_wls(px, py, w, k, LATCH_WINDOW_NS) for k in knots])
            mid[ii] = dev[ii] + int(off) + np.round(np.interp(xq, knots, ev)).astype(np.int64) + exp_ns[ii] // 2
            fitted[ii] = True
        free = fitted & (sync == SYNC_FREE)
        gps = fitted & (sync != SYNC_FREE)
        out[free] = mid[free]
        done[free] = True
        if gps.any() and have_pps:
            g, inside = pps.to_gps(mid[gps])
            out[gps] = np.where(inside, g, tns[gps])
            done[gps] = inside
        self._table(dev, host, out, done)
        if not done.any():
            st["reason"] = ("the camera clock was fitted online on latched counter readings; the log's pairs do "
                            "not cover its frames" + ("" if have_pps else " (or, LOCKED, no PPS in the log to "
                                                      "take them to GPS time)") + ": the online times are kept")
            self.stats = st
            return
        resid = (tns - out)[done]
        st.update({
            "refit": True,
            "model": "t_ns = GPS(t_dev + L(t_dev) + exposure/2): L a least-squares line (weight 1/round trip^2) "
                     "through the latched counter pairs logged in HEALTH (host time = middle of the latch "
                     "command's round trip), over a centred window (both directions)",
            "latch_pairs": used, "segments": segs, "window_s": LATCH_WINDOW_NS / 1e9, "knot_s": self.knot_ns / 1e9,
            "latch_rtt_median_us": float(np.median(prtt)) / 1000.0,
            "host_to_gps": "pps two-sided re-fit" if have_pps else "online (no PPS in log)",
            "online_minus_refit_us": {"p50": float(np.median(resid)) / 1000.0,
                                      "p99_abs": float(np.percentile(np.abs(resid), 99)) / 1000.0},
        })
        if not done[passive].all():
            st["not_refitted_latched"] = int((~done[passive]).sum())
        self.stats = st
        self.ready = True

    def _replay(self, x, host, reconnects, resets):
        """rs_clock_update for every frame, in log order, through the C code the service runs; a fresh clock
        where the service reset its own (camera reconnects: HEALTH reconnects rose across a gap in the
        frames; the counter going back; resets: the camera became a PTP slave again)."""
        n = len(x)
        brk = resets.copy()
        brk[0] = True
        if n > 1:
            brk[1:] |= np.diff(x) < 0
            if reconnects:
                rt = np.array([t for t, _ in reconnects[1:]], np.int64)    # HEALTH that first showed a new count
                gap = np.flatnonzero(np.diff(host) > 1_000_000_000) + 1
                for g in gap.tolist():
                    # a new count published after the frame before the gap and before ~1 s past the one after
                    if np.any((rt > host[g - 1]) & (rt <= host[g] + 1_500_000_000)):
                        brk[g] = True
        out = np.empty(n, np.int64)
        starts = np.flatnonzero(brk).tolist() + [n]
        for a, b in zip(starts[:-1], starts[1:]):
            clk = OnlineClock(1)
            out[a:b] = clk.update(x[a:b], host[a:b])
            clk.close()
        return out

    def _envelope(self, x, host, breaks, use):
        """E(x): host - x on the two-sided lower envelope, per clock segment (split where the counter jumps
        and at breaks: PTP on or off may step or re-rate the camera clock), fitted on the frames in use (not
        those of a PTP run: they keep their PTP time), 0 for the others; (E, segments fitted, info)."""
        n = len(x)
        y = host - x
        brk = breaks.copy()
        brk[0] = True
        if n > 1:
            dx = np.diff(x)
            brk[1:] |= (dx < -self.jump_ns) | (np.abs(np.diff(host) - dx) > self.jump_ns)
        seg = np.cumsum(brk) - 1
        env = np.zeros(n, np.int64)
        skews, trimmed, resid = [], 0, []
        win_used = 0
        fitted = 0
        for s in range(int(seg[-1]) + 1):
            ii = np.flatnonzero((seg == s) & use)
            if len(ii) == 0:
                continue
            fitted += 1
            o = ii[np.argsort(x[ii], kind="stable")]
            x0, y0 = int(x[o[0]]), int(np.min(y[o]))
            px = (x[o] - x0).astype(np.float64)
            py = (y[o] - y0).astype(np.float64)
            span = px[-1] - px[0]
            if self.window_ns is not None:
                win = float(self.window_ns)
            else:
                rate = (len(px) - 1) / span if span > 0 else 0.0          # frames per ns
                win = self.window_frames / rate if rate > 0 else self.max_window_ns
                win = min(max(win, self.min_window_ns), self.max_window_ns)
            win_used = max(win_used, win)
            if len(px) < 3 or span <= 0:
                env[o] = y0 + (np.round(py.min()) if len(py) else 0)
                continue
            knots = np.arange(px[0], px[-1], self.knot_ns)
            knots = np.append(knots, px[-1])
            ev = np.empty(len(knots))
            for j, kx in enumerate(knots):
                lo_x, hi_x = kx - win / 2, kx + win / 2
                if lo_x < px[0]:                        # near the ends the window slides inside the data
                    lo_x, hi_x = px[0], min(px[-1], px[0] + win)
                if hi_x > px[-1]:
                    lo_x, hi_x = max(px[0], px[-1] - win), px[-1]
                a_i = int(np.searchsorted(px, lo_x, "left"))
                b_i = int(np.searchsorted(px, hi_x, "right"))
                if b_i - a_i < 2:
                    ev[j] = py[a_i:b_i].min() if b_i > a_i else py.min()
                    continue
                a, b, t = robust_envelope_line(px[a_i:b_i], py[a_i:b_i])
                trimmed = max(trimmed, t)
                ev[j] = a + b * kx
                skews.append(b)
            e = np.interp(px, knots, ev)
            env[o] = y0 + np.round(e).astype(np.int64)
            resid.append(py - e)
        r = np.concatenate(resid) if resid else np.zeros(1)
        info = {"window_ns": win_used, "skew_ppm": float(np.median(skews) * 1e6) if skews else 0.0,
                "trimmed": int(trimmed), "resid_p50_ns": float(np.median(r))}
        return env, fitted, info

    # -- pass 2

    def _table(self, dev, host, tns, done):
        o = np.lexsort((dev, host))
        self._host, self._dev, self._tns, self._done = host[o], dev[o], tns[o], done[o]

    def apply(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray,
              sync: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(t_ns re-fitted, mask of the re-fitted) for frames (or copies of frame headers) by (t_dev, t_host_ns);
        anything that is no frame of this channel keeps its online time."""
        dev = np.asarray(t_dev, np.int64)
        host = np.asarray(t_host_ns, np.int64)
        out = np.asarray(t_ns_online, np.int64).copy()
        done = np.zeros(len(dev), bool)
        if not self.ready or len(dev) == 0 or len(self._host) == 0:
            return out, done
        i = np.searchsorted(self._host, host, "left")
        matched = np.zeros(len(dev), bool)
        for step in range(4):                  # equal host stamps: the next rows, matched on t_dev too
            j = np.minimum(i + step, len(self._host) - 1)
            hit = ~matched & (self._host[j] == host) & (self._dev[j] == dev)
            matched |= hit
            sel = hit & self._done[j]
            out[sel] = self._tns[j[sel]]
            done |= sel
        return out, done


def _window_wls(x, y, w, at, window):
    """Value at `at` of the weighted least-squares line through the points within window/2 of it (robust: a
    second pass without points beyond 4 robust sigmas); the window slides inside the data near its ends."""
    lo, hi = at - window / 2, at + window / 2
    if lo < x[0]:
        lo, hi = x[0], x[0] + window
    if hi > x[-1]:
        lo, hi = x[-1] - window, x[-1]
    a_i, b_i = int(np.searchsorted(x, lo, "left")), int(np.searchsorted(x, hi, "right"))
    xs, ys, ws = x[a_i:b_i], y[a_i:b_i], w[a_i:b_i]
    if len(xs) < 2 or np.ptp(xs) <= 0:
        return float(np.average(ys, weights=ws)) if len(xs) else float(np.median(y))
    keep = np.ones(len(xs), bool)
    for _ in range(2):
        b, a = np.polyfit(xs[keep] - at, ys[keep], 1, w=np.sqrt(ws[keep]))
        r = ys - (a + b * (xs - at))
        sig = 1.4826 * float(np.median(np.abs(r[keep]))) + 1.0
        keep = np.abs(r) <= 4 * sig
        if keep.sum() < 2:
            break
    return float(a)


class CopiedFrameTimes:
    """Times of a channel that copies its camera frame's header (tag_detections_t, camera_fix_t): the
    re-fitted time of the frame with the same (t_dev, t_host_ns), on any re-fitted image channel."""

    def __init__(self, channel: str, cameras: dict[str, CameraFrameRefit]) -> None:
        self.channel = channel
        self.cameras = cameras          # {image channel: CameraFrameRefit}, filled by pass 1
        self.stats = {}

    @property
    def ready(self) -> bool:
        return any(c.ready for c in self.cameras.values())

    def finish(self) -> None:
        src = sorted(ch for ch, c in self.cameras.items() if c.ready)
        if src:
            self.stats = {"refit": True, "from": f"the re-fitted time of the frame (on {', '.join(src)}) whose "
                                                 f"t_dev and t_host_ns this message copies; others keep online"}
        else:
            self.stats = {"refit": False, "reason": "copies its frame's time, and no image channel was re-fitted"}

    def apply(self, t_dev: np.ndarray, t_host_ns: np.ndarray, t_ns_online: np.ndarray,
              sync: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        out = np.asarray(t_ns_online, np.int64).copy()
        done = np.zeros(len(out), bool)
        for cam in self.cameras.values():
            if not cam.ready:
                continue
            o, d = cam.apply(t_dev, t_host_ns, t_ns_online)
            out = np.where(d & ~done, o, out)
            done |= d
        return out, done
