/* sb_clock: PPS capture, the PLL that disciplines the timer's phase and rate, pulse checks and holdover. */
#include "sb_clock.h"

#include <string.h>

#define NS_PER_S 1000000000LL

void sb_clock_init(sb_clock_t *c, uint32_t nominal_hz)
{
    memset(c, 0, sizeof(*c));
    c->nominal_hz = nominal_hz;
    c->rate_q16 = (int64_t)nominal_hz << 16;
}

/* ns (0 <= ns < 1e9) at rate_q16 -> ticks * 65536, without overflowing 64 bits at rates up to 4 GHz */
static int64_t ns_to_ticks_q16(int64_t ns, int64_t rate_q16)
{
    uint64_t hi = (uint64_t)rate_q16 >> 16, lo = (uint64_t)rate_q16 & 0xFFFFu;
    uint64_t a = (uint64_t)ns * hi;
    uint64_t q = a / NS_PER_S, r = a % NS_PER_S;
    uint64_t b = (uint64_t)ns * lo;
    return (int64_t)(q * 65536u + (r * 65536u + b) / NS_PER_S);
}

int64_t sb_clock_ticks_at(const sb_clock_t *c, int64_t second, int64_t ns)
{
    int64_t q16 = (second - c->edge_second) * c->rate_q16 + ns_to_ticks_q16(ns, c->rate_q16);
    int64_t q8 = c->edge_q8 + (q16 >> 8);
    return (q8 + 128) >> 8;
}

void sb_clock_time_at(const sb_clock_t *c, int64_t ticks, int64_t *second, int64_t *ns)
{
    int64_t d_q16 = ((ticks << 8) - c->edge_q8) << 8;
    int64_t s = d_q16 / c->rate_q16;
    int64_t rem = d_q16 - s * c->rate_q16;
    if (rem < 0) {
        s--;
        rem += c->rate_q16;
    }
    uint64_t n = ((uint64_t)rem >> 12) * (uint64_t)NS_PER_S / ((uint64_t)c->rate_q16 >> 12);
    if (n >= (uint64_t)NS_PER_S) {
        n -= NS_PER_S;
        s++;
    }
    *second = c->edge_second + s;
    *ns = (int64_t)n;
}

uint32_t sb_clock_ticks_per_s(const sb_clock_t *c)
{
    return (uint32_t)((c->rate_q16 + 32768) >> 16);
}

int64_t sb_clock_ticks_for_us(const sb_clock_t *c, uint32_t us)
{
    return ((int64_t)us * (c->rate_q16 >> 16) + 500000) / 1000000;
}

/* moves the model's edge forward by whole seconds so that it stays within a second or two of now */
static void advance_edge(sb_clock_t *c)
{
    while (c->now - (c->edge_q8 >> 8) > 2 * (c->rate_q16 >> 16)) {
        c->edge_q8 += c->rate_q16 >> 8;
        c->edge_second++;
    }
}

int64_t sb_clock_now(sb_clock_t *c, uint32_t timer_now)
{
    if (!c->have_now) {
        c->now = timer_now;
        c->have_now = 1;
        c->edge_q8 = (int64_t)timer_now << 8;   /* free-running from power-up */
    } else {
        c->now += (uint32_t)(timer_now - (uint32_t)c->now);
    }
    int64_t tps = c->rate_q16 >> 16;
    if (c->state == SB_CLOCK_LOCKED && c->now - c->last_pps > tps + tps / 2) {
        c->state = SB_CLOCK_HOLDOVER;
        c->holdovers++;
    }
    advance_edge(c);
    return c->now;
}

/* whole seconds in a gap of d ticks at rate tps, and how far the gap is from them (ticks) */
static int64_t whole_seconds(int64_t d, int64_t tps, int64_t *err)
{
    int64_t k = (d + tps / 2) / tps;
    *err = d - k * tps;
    return k;
}

static void acquire_from(sb_clock_t *c, int64_t edge)
{
    c->acq_edges = 1;
    c->acq_last = edge;
}

/* FREE: three edges a whole number of seconds apart at the nominal rate (100 ppm), the gaps agreeing to 2 us */
static int acquire(sb_clock_t *c, int64_t edge)
{
    int64_t nominal = c->nominal_hz, err;
    if (c->acq_edges == 0) {
        acquire_from(c, edge);
        return 0;
    }
    int64_t d = edge - c->acq_last;
    int64_t k = whole_seconds(d, nominal, &err);
    if (k < 1 || k > 8 || (err < 0 ? -err : err) > k * nominal / 10000) {
        acquire_from(c, edge);
        return 0;
    }
    int64_t gap_q16 = (d << 16) / k;   /* ticks per second, Q16 */
    if (c->acq_edges >= 2) {
        int64_t diff = (gap_q16 - c->acq_gap) >> 16;   /* ticks per second of disagreement */
        if ((diff < 0 ? -diff : diff) > nominal / 500000 + 1) {   /* 2 us */
            acquire_from(c, edge);
            return 0;
        }
    }
    c->acq_gap = gap_q16;
    c->acq_last = edge;
    if (++c->acq_edges < 3)
        return 0;
    /* lock: the model's edge is this one; its second is the model's second nearest to it (time goes on) */
    int64_t s, ns;
    sb_clock_time_at(c, edge, &s, &ns);
    c->rate_q16 = gap_q16;
    c->edge_q8 = edge << 8;
    c->edge_second = s + (ns >= NS_PER_S / 2 ? 1 : 0);
    c->last_pps = edge;
    c->state = SB_CLOCK_LOCKED;
    if (c->locked_once)
        c->relocks++;
    c->locked_once = 1;
    c->acq_edges = 0;
    c->pps_accepted++;
    return 1;
}

int sb_clock_pps(sb_clock_t *c, uint32_t capture)
{
    /* the capture was taken before the last reading of the timer, less than half a wrap ago */
    int64_t edge = c->now + (int32_t)(capture - (uint32_t)c->now);
    if (c->state == SB_CLOCK_FREE)
        return acquire(c, edge);
    int64_t tps = c->rate_q16 >> 16, err;
    int64_t from = edge - (c->edge_q8 >> 8);
    int64_t k = whole_seconds(from, tps, &err);
    int64_t gap_s = (edge - c->last_pps + tps / 2) / tps;
    int64_t tol = (10000 + 5000 * (gap_s > 0 ? gap_s : 1)) * tps / NS_PER_S;
    if (k < 1 || (err < 0 ? -err : err) > tol) {
        c->pps_rejected++;
        /* a run of rejected edges a whole second apart among themselves: the PPS moved, acquire again */
        int64_t e2;
        int64_t k2 = whole_seconds(edge - c->rej_last, tps, &e2);
        if (c->rej_run > 0 && k2 >= 1 && k2 <= 2 && (e2 < 0 ? -e2 : e2) <= 2 * tol)
            c->rej_run++;
        else
            c->rej_run = 1;
        c->rej_last = edge;
        if (c->rej_run >= 3) {
            c->state = SB_CLOCK_FREE;
            c->rej_run = 0;
            acquire_from(c, edge);
        }
        return 0;
    }
    c->rej_run = 0;
    /* the PLL (Q8 ticks): predicted edge, error, phase 1/2, rate 1/8 per second of the gap */
    int64_t predicted_q8 = c->edge_q8 + ((k * c->rate_q16) >> 8);
    int64_t e_q8 = (edge << 8) - predicted_q8;
    int64_t e_ns = (e_q8 >> 8) * NS_PER_S / tps;
    if (gap_s >= 3) {
        /* back from holdover: the rate takes the mean error over the gap, the phase steps if it is off by a us */
        c->rate_q16 += (e_q8 << 8) / gap_s;
        c->edge_q8 = (e_ns > 1000 || e_ns < -1000) ? edge << 8 : predicted_q8 + e_q8 / 2;
    } else {
        c->edge_q8 = predicted_q8 + e_q8 / 2;
        c->rate_q16 += (e_q8 << 8) / (8 * (gap_s > 0 ? gap_s : 1));
    }
    c->edge_second += k;
    if (gap_s > 1)
        c->pps_missing += (uint32_t)(gap_s - 1);
    c->last_pps = edge;
    c->pps_accepted++;
    c->state = SB_CLOCK_LOCKED;
    return 1;
}
