/* sb_crystal: a simulated board timer for host tests and the board simulator (offset, slow wander, true time). */
#ifndef SB_CRYSTAL_H
#define SB_CRYSTAL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * The board's crystal, simulated: nominal_hz * (1 + offset_ppm + wander), the wander two slow sinusoids
 * (wander_ppm over wander_period_s, and a third of it over 7/3 of that period), so that
 *
 *   ticks(t) = phase + nominal_hz * (t + offset * t + integral of the wander)     (t: true time, s)
 *
 * is exact (no integration error). True time is GPS time in ns from an arbitrary origin.
 */
typedef struct sb_crystal {
    double nominal_hz;
    double offset_ppm;
    double wander_ppm;
    double wander_period_s;
    double phase_ticks;
} sb_crystal_t;

/* 64-bit tick count at true time t_ns (floor: what a capture latches) */
int64_t sb_crystal_ticks_at(const sb_crystal_t *x, int64_t t_ns);
/* true time (ns, fractional) at which the count reaches ticks */
double sb_crystal_time_at(const sb_crystal_t *x, int64_t ticks);
/* frequency error at t_ns, ppm */
double sb_crystal_ppm_at(const sb_crystal_t *x, int64_t t_ns);

/* a small deterministic generator (xorshift64*) for jitter, missing and spurious pulses */
typedef struct sb_rng {
    uint64_t s;
} sb_rng_t;
double sb_rng_uniform(sb_rng_t *r);   /* [0, 1) */
double sb_rng_gauss(sb_rng_t *r);     /* N(0, 1) */

#ifdef __cplusplus
}
#endif
#endif
