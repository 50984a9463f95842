/* rs_unwrap: extends a narrow device counter to 64 bits, resolving wraps from host time and reporting device resets. */
#include "rs_clock.h"

#include <math.h>
#include <string.h>

void rs_unwrap_init(rs_unwrap_t *u, int bits, int64_t tick_ns)
{
    memset(u, 0, sizeof(*u));
    u->bits = bits < 1 ? 1 : (bits > 63 ? 63 : bits);
    u->tick_ns = tick_ns > 0 ? tick_ns : 1;
    u->tolerance_ticks = -1;
}

#define RS_UNWRAP_ANCHOR_PERIOD_NS 10000000000LL   /* the earliest arrival is kept over 10 to 20 s of host time */
#define RS_UNWRAP_NEXT_MAX 8                       /* counts past the previous sample that are still "its next" */

/* counter ticks by which sample (unwrapped, host_ns) is ahead of the host time elapsed since a reference sample */
static double unwrap_ahead_ticks(const rs_unwrap_t *u, int64_t unwrapped, int64_t host_ns, int64_t ref_unwrapped,
                                 int64_t ref_host_ns, double *since_ref_ticks)
{
    double since = (double)(host_ns - ref_host_ns) / (double)u->tick_ns;
    if (since < 0)
        since = 0;
    if (since_ref_ticks)
        *since_ref_ticks = since;
    return (double)(unwrapped - ref_unwrapped) - since;
}

static void unwrap_anchor_restart(rs_unwrap_t *u, int64_t unwrapped, int64_t host_ns)
{
    u->anchor_unwrapped = u->next_unwrapped = unwrapped;
    u->anchor_host_ns = u->next_host_ns = host_ns;
    u->period_start_ns = host_ns;
}

/* keeps the earliest arrival: a sample ahead of the anchor (or of the period's best) arrived relatively earlier */
static void unwrap_anchor_update(rs_unwrap_t *u, int64_t unwrapped, int64_t host_ns)
{
    if (host_ns - u->period_start_ns >= RS_UNWRAP_ANCHOR_PERIOD_NS) {
        u->anchor_unwrapped = u->next_unwrapped;
        u->anchor_host_ns = u->next_host_ns;
        u->next_unwrapped = unwrapped;
        u->next_host_ns = host_ns;
        u->period_start_ns = host_ns;
    }
    if (unwrap_ahead_ticks(u, unwrapped, host_ns, u->next_unwrapped, u->next_host_ns, NULL) > 0) {
        u->next_unwrapped = unwrapped;
        u->next_host_ns = host_ns;
    }
    if (unwrap_ahead_ticks(u, unwrapped, host_ns, u->anchor_unwrapped, u->anchor_host_ns, NULL) > 0) {
        u->anchor_unwrapped = unwrapped;
        u->anchor_host_ns = host_ns;
    }
}

int rs_unwrap_update(rs_unwrap_t *u, uint64_t raw, int64_t t_host_ns, int64_t *out)
{
    uint64_t mask = (1ULL << u->bits) - 1ULL;
    int64_t modulus = (int64_t)(1ULL << u->bits);
    raw &= mask;
    if (!u->started) {
        u->started = 1;
        u->last_raw = raw;
        u->last_unwrapped = (int64_t)raw;
        u->last_host_ns = t_host_ns;
        unwrap_anchor_restart(u, u->last_unwrapped, t_host_ns);
        *out = u->last_unwrapped;
        return 0;
    }
    int64_t delta = (int64_t)((raw - u->last_raw) & mask);  /* 0 .. modulus-1 */
    int64_t elapsed_ns = t_host_ns - u->last_host_ns;
    if (elapsed_ns < 0)
        elapsed_ns = 0;
    double expected = (double)elapsed_ns / (double)u->tick_ns;
    /* the number of whole wraps that best fits the elapsed host time */
    double nwrap = floor((expected - (double)delta) / (double)modulus + 0.5);
    if (nwrap < 0)
        nwrap = 0;
    int64_t step = delta + (int64_t)nwrap * modulus;
    /*
     * The counter may not run ahead of the host clock, from the earliest recent arrival, by more than arrival
     * jitter (tens of ms) and skew allow; it may fall behind the previous sample by a host stall (samples
     * buffered while the reader was not scheduled, seconds at worst), which is no device reset.
     */
    double since_anchor;
    double ahead = unwrap_ahead_ticks(u, u->last_unwrapped + step, t_host_ns, u->anchor_unwrapped, u->anchor_host_ns,
                                      &since_anchor);
    double tol_ahead = u->tolerance_ticks >= 0 ? (double)u->tolerance_ticks
                                               : 8.0 + 50e6 / (double)u->tick_ns + 1e-3 * since_anchor;
    double tol_behind = u->tolerance_ticks >= 0 ? (double)u->tolerance_ticks
                                                : 8.0 + 2e9 / (double)u->tick_ns + 1e-2 * expected;
    /*
     * Behind by more than that is a reset, unless the counter is (within a few of the device's steps) the previous
     * sample's next one: the host stalled for longer than the allowance and the frames waited for it (a FIFO's backlog arrives
     * first; what overflowed shows as a gap after it). A device that restarted its counter lands on the next count
     * by chance once in 2^bits.
     */
    int64_t unit = u->min_step > 0 ? u->min_step : 1;
    int next_one = nwrap == 0 && delta >= 1 && delta <= RS_UNWRAP_NEXT_MAX * unit;
    int reset = ahead > tol_ahead || (expected - (double)step > tol_behind && !next_one);
    if (!reset && step >= 1 && (u->min_step == 0 || step < u->min_step))
        u->min_step = step;
    if (reset) {
        /* continue from the host prediction so t_dev stays monotonic */
        step = (int64_t)llround(expected);
        if (step < 1)
            step = 1;
    }
    u->last_unwrapped += step;
    u->last_raw = raw;
    u->last_host_ns = t_host_ns;
    if (reset)
        unwrap_anchor_restart(u, u->last_unwrapped, t_host_ns);
    else
        unwrap_anchor_update(u, u->last_unwrapped, t_host_ns);
    *out = u->last_unwrapped;
    return reset;
}
