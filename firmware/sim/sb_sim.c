/* sb_sim: the simulated board world (crystal, PPS, capture and compare at exact ticks) around sb_board. */
#include "sb_sim.h"

#include <math.h>
#include <string.h>

static void next_edge(sb_sim_t *s)
{
    s->next_pps_ns = (double)s->next_pps_s * 1e9 + s->pps_jitter_ns * sb_rng_gauss(&s->rng);
}

static void next_spurious(sb_sim_t *s)
{
    if (s->spurious_per_s <= 0) {
        s->next_spurious_ns = INFINITY;
        return;
    }
    double u = sb_rng_uniform(&s->rng);
    s->next_spurious_ns = (double)s->t_ns - log(1.0 - u) / s->spurious_per_s * 1e9;
}

void sb_sim_init(sb_sim_t *s, uint64_t seed, double nominal_hz, double offset_ppm, double wander_ppm)
{
    memset(s, 0, sizeof(*s));
    s->rng.s = seed ? seed : 1;
    s->xtal = (sb_crystal_t){.nominal_hz = nominal_hz, .offset_ppm = offset_ppm, .wander_ppm = wander_ppm,
                             .wander_period_s = 300.0, .phase_ticks = 1e9 * sb_rng_uniform(&s->rng)};
    sb_board_init(&s->board, (uint32_t)nominal_hz);
    s->pps_jitter_ns = 50.0;
    s->pps_enabled = 1;
    s->next_pps_s = 1;
    next_edge(s);
    next_spurious(s);
}

int sb_sim_fired_time(const sb_sim_t *s, uint32_t seq, double *t_true_ns)
{
    uint64_t kept = s->n_fired < SB_SIM_FIRED_KEPT ? s->n_fired : SB_SIM_FIRED_KEPT;
    for (uint64_t i = 0; i < kept; i++) {
        uint64_t k = (s->n_fired - 1 - i) % SB_SIM_FIRED_KEPT;
        if (s->fired_seq[k] == seq) {
            *t_true_ns = s->fired_true_ns[k];
            return 1;
        }
    }
    return 0;
}

static void capture(sb_sim_t *s, double t_edge_ns)
{
    int64_t ticks = sb_crystal_ticks_at(&s->xtal, (int64_t)floor(t_edge_ns));
    sb_board_pps(&s->board, (uint32_t)ticks);
}

void sb_sim_run_until(sb_sim_t *s, int64_t t_end_ns, int64_t poll_ns)
{
    if (isinf(s->next_spurious_ns) && s->spurious_per_s > 0)
        next_spurious(s);   /* spurious pulses switched on after init */
    while (s->t_ns < t_end_ns) {
        int64_t t = s->t_ns + poll_ns;
        if (t > t_end_ns)
            t = t_end_ns;
        /* a trigger armed at the last poll fires at its tick, before this poll */
        if (s->armed && s->rise_true_ns <= (double)t) {
            uint32_t seq = s->board.armed_telegram.seq;
            sb_board_fired(&s->board);
            uint64_t k = s->n_fired % SB_SIM_FIRED_KEPT;
            s->fired_seq[k] = seq;
            s->fired_true_ns[k] = s->rise_true_ns;
            s->n_fired++;
            s->armed = 0;
        }
        /* PPS edges (real and spurious) up to t: captured at their exact ticks, handled at this poll */
        s->t_ns = t;
        int64_t now_ticks = sb_crystal_ticks_at(&s->xtal, t);
        sb_clock_now(&s->board.clock, (uint32_t)now_ticks);
        while (s->next_pps_ns <= (double)t || s->next_spurious_ns <= (double)t) {
            if (s->next_pps_ns <= s->next_spurious_ns) {
                int64_t sec = s->next_pps_s;
                int out = !s->pps_enabled || (sec >= s->outage_from_s && sec < s->outage_until_s) ||
                          sb_rng_uniform(&s->rng) < s->p_missing;
                if (!out) {
                    capture(s, s->next_pps_ns);
                    s->pps_emitted++;
                }
                s->next_pps_s++;
                next_edge(s);
            } else {
                if (s->pps_enabled)
                    capture(s, s->next_spurious_ns);
                s->pps_spurious_emitted++;
                double tt = s->next_spurious_ns;
                next_spurious(s);
                if (s->next_spurious_ns <= tt)
                    s->next_spurious_ns = tt + 1.0;
            }
        }
        sb_arm_t arm;
        if (!s->armed && sb_board_poll(&s->board, (uint32_t)now_ticks, &arm)) {
            s->armed = 1;
            s->rise_ticks = now_ticks + (int32_t)(arm.rise_ticks - (uint32_t)now_ticks);
            s->fall_ticks = now_ticks + (int32_t)(arm.fall_ticks - (uint32_t)now_ticks);
            s->rise_true_ns = sb_crystal_time_at(&s->xtal, s->rise_ticks);
        }
    }
}
