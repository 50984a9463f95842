/* sb_crystal: the simulated crystal (exact tick count of true time, its inverse) and a seeded generator. */
#include "sb_crystal.h"

#include <math.h>

static long double ticks_real(const sb_crystal_t *x, long double t)
{
    const long double two_pi = 6.283185307179586476925L;
    long double p1 = x->wander_period_s, p2 = x->wander_period_s * 7.0L / 3.0L;
    long double w = x->wander_ppm * 1e-6L;
    long double integral = t * (1.0L + x->offset_ppm * 1e-6L) + w * p1 / two_pi * (1.0L - cosl(two_pi * t / p1)) +
                           (w / 3.0L) * p2 / two_pi * sinl(two_pi * t / p2);
    return x->phase_ticks + x->nominal_hz * integral;
}

double sb_crystal_ppm_at(const sb_crystal_t *x, int64_t t_ns)
{
    const double two_pi = 6.283185307179586;
    double t = (double)t_ns * 1e-9, p1 = x->wander_period_s, p2 = x->wander_period_s * 7.0 / 3.0;
    return x->offset_ppm + x->wander_ppm * sin(two_pi * t / p1) + (x->wander_ppm / 3.0) * cos(two_pi * t / p2);
}

int64_t sb_crystal_ticks_at(const sb_crystal_t *x, int64_t t_ns)
{
    return (int64_t)floorl(ticks_real(x, (long double)t_ns * 1e-9L));
}

double sb_crystal_time_at(const sb_crystal_t *x, int64_t ticks)
{
    long double t = ((long double)ticks - x->phase_ticks) / (x->nominal_hz * (1.0L + x->offset_ppm * 1e-6L));
    for (int i = 0; i < 4; i++) {
        long double f = x->nominal_hz * (1.0L + sb_crystal_ppm_at(x, (int64_t)(t * 1e9L)) * 1e-6L);
        t -= (ticks_real(x, t) - (long double)ticks) / f;
    }
    return (double)(t * 1e9L);
}

double sb_rng_uniform(sb_rng_t *r)
{
    r->s ^= r->s >> 12;
    r->s ^= r->s << 25;
    r->s ^= r->s >> 27;
    return (double)((r->s * 2685821657736338717ULL) >> 11) * (1.0 / 9007199254740992.0);
}

double sb_rng_gauss(sb_rng_t *r)
{
    double u1 = sb_rng_uniform(r), u2 = sb_rng_uniform(r);
    if (u1 < 1e-300)
        u1 = 1e-300;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}
