/* sb_sim: runs the sync board's core against a simulated crystal and PPS (jitter, missing, spurious pulses). */
#ifndef SB_SIM_H
#define SB_SIM_H

#include "sb_board.h"
#include "sb_crystal.h"

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * The simulated world: true time t_ns (GPS time minus an origin, from 0), a crystal (sb_crystal), a PPS edge
 * at every whole true second with Gaussian jitter, pulses missing at random or during an outage, spurious
 * pulses at random instants. The board is polled every poll_ns of true time, as a main loop would; a PPS
 * edge is captured at its exact tick (input capture); an armed trigger fires at its exact tick (output
 * compare) and sb_board_fired is called then. Each fired trigger's true rising-edge time is kept by seq.
 */
#define SB_SIM_FIRED_KEPT 4096

typedef struct sb_sim {
    sb_board_t board;
    sb_crystal_t xtal;
    sb_rng_t rng;
    double pps_jitter_ns;          /* 1-sigma */
    double p_missing;              /* chance a pulse is missing */
    double spurious_per_s;         /* mean spurious pulses a second */
    int64_t outage_from_s, outage_until_s;   /* no PPS for true seconds in [from, until) */
    int pps_enabled;
    /* state */
    int64_t t_ns;
    int64_t next_pps_s;
    double next_pps_ns;            /* true time of the next edge (jittered), or of the next spurious one */
    double next_spurious_ns;
    int armed;
    int64_t rise_ticks, fall_ticks;/* 64-bit */
    double rise_true_ns;
    /* fired triggers: true rising edge by seq */
    uint32_t fired_seq[SB_SIM_FIRED_KEPT];
    double fired_true_ns[SB_SIM_FIRED_KEPT];
    uint64_t n_fired;
    uint64_t pps_emitted, pps_spurious_emitted;
} sb_sim_t;

void sb_sim_init(sb_sim_t *s, uint64_t seed, double nominal_hz, double offset_ppm, double wander_ppm);
/* runs true time forward to t_end_ns, polling every poll_ns */
void sb_sim_run_until(sb_sim_t *s, int64_t t_end_ns, int64_t poll_ns);
/* the true rising-edge time of trigger seq (if still kept): 1 found */
int sb_sim_fired_time(const sb_sim_t *s, uint32_t seq, double *t_true_ns);

#ifdef __cplusplus
}
#endif
#endif
