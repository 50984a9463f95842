/* rs_clock: device clock -> host CLOCK_MONOTONIC by passive synchronisation (lower envelope). */
#ifndef RS_CLOCK_H
#define RS_CLOCK_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Transport delay is never negative, so every (t_dev, t_host) pair lies on or
 * above the line t_host = offset + (1 + skew) * t_dev. rs_clock keeps the
 * lowest pair of each bin of device time over a sliding window, takes the
 * lower convex hull of those minima and picks the hull edge that supports the
 * window's centroid (the linear programme of Olson, IROS 2010: the line below
 * all points with the least total residual) for the skew; the offset comes
 * from the lowest of the recent bins, so that the map at the newest sample
 * does not carry the skew error across the window. Jitter, USB bursts and
 * scheduling delays only ever lift points, so they do not reach the map.
 *
 * Times are int64 ns. The device clock is given in ticks with a nominal tick
 * period; skew is estimated, so the nominal period only has to be close.
 */
typedef struct rs_clock rs_clock_t;

typedef struct rs_clock_config {
    int64_t tick_ns;          /* nominal device tick period, ns (200 Hz counter: 5000000) */
    int64_t bin_ns;           /* width of a bin of device time, ns (default 500 ms) */
    int64_t window_ns;        /* span of device time kept, ns (default 60 s) */
    int64_t reset_below_ns;   /* a pair this far below the envelope means the device clock jumped (default 5 ms) */
    int64_t reset_above_ns;   /* every pair this far above for reset_hold_ns means a jump too (default 1 s: a stalled host is not a jump) */
    int64_t reset_hold_ns;    /* default 5 s of host time */
    double  max_skew_ppm;     /* skews beyond this are clamped (default 1000 ppm) */
    int64_t recent_ns;        /* the offset is taken from the lowest bin this recent, ns (default 15 s) */
} rs_clock_config_t;

/* defaults for a device clock of the given nominal tick */
rs_clock_config_t rs_clock_config_default(int64_t tick_ns);

rs_clock_t *rs_clock_new(const rs_clock_config_t *config);
void rs_clock_free(rs_clock_t *clock);
void rs_clock_reset(rs_clock_t *clock);

/*
 * Adds one pair: device ticks (already unwrapped) and the host time the
 * sample arrived. Returns the estimated host time of the device instant
 * (on the lower envelope). Detects a device clock jump (reset) and restarts.
 */
int64_t rs_clock_update(rs_clock_t *clock, int64_t t_dev_ticks, int64_t t_host_ns);

/* host time of a device instant under the current model (no update) */
int64_t rs_clock_map(const rs_clock_t *clock, int64_t t_dev_ticks);

double  rs_clock_skew_ppm(const rs_clock_t *clock);      /* device rate error against host, ppm */
double  rs_clock_residual_ns(const rs_clock_t *clock);   /* last pair above the envelope, ns */
/* 1-sigma of the map's error against the delivery floor (not the floor itself: passive sync cannot see it):
   the median scatter of the recent bins' minima above the line, 1 us at least; while it is forming (its
   first 2 s), the spread of its pairs' delays, 1 ms at least */
double rs_clock_sigma_ns(const rs_clock_t *clock);
int64_t rs_clock_resets(const rs_clock_t *clock);        /* jumps detected since creation */
int     rs_clock_ready(const rs_clock_t *clock);         /* at least one pair seen */

/*
 * Offline, two-sided: maps every pair of a whole log at once, each from the bins within half a window on
 * either side of it (strictly better than the causal online fit). Device ticks must not decrease (split a
 * log at device resets). t_out_ns[i] is the envelope host time of t_dev_ticks[i]. Returns 0, or -1 when
 * out of memory, -2 when device time goes back.
 */
int rs_clock_fit_offline(const rs_clock_config_t *config, const int64_t *t_dev_ticks, const int64_t *t_host_ns,
                         size_t n, int64_t *t_out_ns);

/*
 * sizeof of one of the time core's public structs by its type name ("rs_clock_config_t", "rs_unwrap_t",
 * "rs_timebase_config_t"), 0 for any other name: a binding in another language (tools/rigsync/clock.py,
 * through ctypes) compares its copy of the layout with it when it loads the library.
 */
size_t rs_clock_sizeof(const char *type_name);

/*
 * Counter unwrapping: a device counter of `bits` bits (1..63) is extended to
 * 64 bits. Host time resolves any number of wraps across a long gap. A
 * counter that does not fit the elapsed host time (device reset) is reported
 * by a return of 1 from rs_unwrap_update; the unwrapped value then continues
 * from the host-predicted count so that t_dev stays monotonic.
 *
 * Arrival times only ever come late, so the counter may fall behind the host
 * clock by a host stall, but it may run ahead only of a sample that itself
 * arrived late. "Ahead" is therefore measured from the earliest-arriving
 * recent sample (the least host-minus-device time, over the last 10 to 20 s
 * of host time), never from the previous sample: on a loaded host the
 * previous telegram often arrived late, or in the same read as this one, and
 * a device whose counter steps by more than the jitter allowance per sample
 * (an INS validity time: 100 ms a telegram at 10 Hz) looked reset.
 */
typedef struct rs_unwrap {
    int bits;
    int64_t tick_ns;          /* nominal tick period, ns */
    int     started;
    uint64_t last_raw;
    int64_t last_unwrapped;
    int64_t last_host_ns;
    int64_t tolerance_ticks;  /* allowed mismatch between counter and host, ticks (-1: counter ahead of the earliest
                                 recent arrival 8 + 50 ms + 0.1 %, behind the previous sample, as after a host
                                 stall, 8 + 2 s + 1 % of the elapsed time) */
    int64_t anchor_unwrapped; /* the earliest-arriving sample of the last two anchor periods ... */
    int64_t anchor_host_ns;   /* ... and its arrival, ns */
    int64_t next_unwrapped;   /* the earliest of the current period, the anchor once the period ends ... */
    int64_t next_host_ns;     /* ... and its arrival, ns */
    int64_t period_start_ns;  /* host time the current anchor period began, ns */
    int64_t min_step;         /* the least step between samples seen (the device's own: 1 a frame counter, 1000
                                 ticks a 10 Hz validity time); 0 before any */
} rs_unwrap_t;

void rs_unwrap_init(rs_unwrap_t *u, int bits, int64_t tick_ns);
/* returns 0 normally, 1 when the counter jumped (reset); *out gets the 64-bit count */
int  rs_unwrap_update(rs_unwrap_t *u, uint64_t raw, int64_t t_host_ns, int64_t *out);

#ifdef __cplusplus
}
#endif
#endif
