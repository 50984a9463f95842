/* sb_clock: the sync board's free-running timer disciplined to PPS (phase and rate), with holdover; plain C. */
#ifndef SB_CLOCK_H
#define SB_CLOCK_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * The board's only clock is a free-running 32-bit timer (84 MHz on the STM32F4 port, from a crystal good to
 * some tens of ppm). The PPS edge is captured by the timer's input-capture hardware, so interrupt latency
 * never enters an edge's tick count. The core extends the timer to 64 bits (sb_clock_now must be called at
 * least once per half wrap, 25 s at 84 MHz) and keeps a model of board time:
 *
 *     ticks(second, ns) = edge + (second - edge_second) * rate + ns * rate / 1e9
 *
 * edge is the model's PPS edge (Q8 ticks), rate the ticks per second (Q16). Each accepted PPS edge k seconds
 * after the model's edge corrects it with a type-2 phase-locked loop (proportional 1/4, integral 1/32 per
 * second; the PPS jitter of tens of ns is averaged, a crystal's drift of a few ppb per second tracked):
 *
 *     predicted = edge + k * rate;  e = measured - predicted
 *     edge = predicted + e / 4;     rate += e / (32 k);     edge_second += k
 *
 * Pulses: an edge is accepted when it lies within 10 us + 5 us per second of gap of the predicted whole
 * second (a missing pulse is just a gap of 2 s); anything else is spurious and counted. Three rejected edges
 * in a row that keep whole seconds among themselves mean the PPS itself moved: the model acquires again.
 * Acquiring (FREE): three edges whose gaps are whole seconds within 100 ppm of the nominal rate, the second
 * gap within 2 us of the first, lock the model (LOCKED). No edge for 1.5 s while LOCKED: HOLDOVER, the model
 * runs on at its last rate; the next accepted edge locks it again. Without PPS the model runs at the nominal
 * rate from power-up (FREE). The model's second count starts at 0 at power-up and goes on by whole seconds.
 */
enum { SB_CLOCK_FREE = 0, SB_CLOCK_LOCKED = 1, SB_CLOCK_HOLDOVER = 2 };

typedef struct sb_clock {
    uint32_t nominal_hz;
    int      state;            /* SB_CLOCK_* */
    int64_t  now;              /* last timer reading, extended to 64 bits */
    int      have_now;
    /* the model */
    int64_t  edge_q8;          /* the model's PPS edge, ticks * 256 */
    int64_t  rate_q16;         /* ticks per second * 65536 */
    int64_t  edge_second;      /* board second of that edge */
    int64_t  last_pps;         /* ticks of the last accepted edge (or acquisition edge) */
    int      locked_once;
    /* acquiring */
    int      acq_edges;        /* consistent edges in a row while FREE */
    int64_t  acq_last;         /* ticks of the last of them */
    int64_t  acq_gap;          /* ticks of the last whole-second gap / seconds */
    /* spurious run (the PPS may have moved) */
    int      rej_run;
    int64_t  rej_last;
    /* counters since power-up */
    uint32_t pps_accepted, pps_rejected, pps_missing, holdovers, relocks;
} sb_clock_t;

void sb_clock_init(sb_clock_t *c, uint32_t nominal_hz);
/* the timer now (32 bits) -> 64 bits; also enters HOLDOVER when PPS stopped, and keeps the model's edge recent */
int64_t sb_clock_now(sb_clock_t *c, uint32_t timer_now);
/* a captured PPS edge (32-bit capture, taken less than half a wrap before the last sb_clock_now); 1 accepted */
int sb_clock_pps(sb_clock_t *c, uint32_t capture);
/* model conversions: board time (second, ns with 0 <= ns < 1e9) <-> 64-bit ticks */
int64_t sb_clock_ticks_at(const sb_clock_t *c, int64_t second, int64_t ns);
void sb_clock_time_at(const sb_clock_t *c, int64_t ticks, int64_t *second, int64_t *ns);
/* the model's rate in whole ticks per second */
uint32_t sb_clock_ticks_per_s(const sb_clock_t *c);
/* ticks in a duration of us microseconds at the model's rate */
int64_t sb_clock_ticks_for_us(const sb_clock_t *c, uint32_t us);

#ifdef __cplusplus
}
#endif
#endif
