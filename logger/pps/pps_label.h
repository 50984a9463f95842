/* pps_label: gives each PPS edge the GPS second that starts at it, from NMEA times that arrive after it. */
#ifndef PPS_LABEL_H
#define PPS_LABEL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Edges that keep whole seconds between them (within a tolerance that grows
 * with the gap) form a grid: grid edge number n. A time sentence for second
 * S arriving at host time t labels the grid position just before t, so it
 * votes for the offset L = S - n; the edge n carries label n + L. L changes
 * only when a new value wins a majority of the recent votes, so a sentence
 * that is late by most of a second, missing, or a stray edge between the
 * pulse and its sentence cannot make a label one second off. Once the offset
 * is known it is held: a new offset that wins the votes (the receiver's time
 * jumped against the PPS grid: +1 h, a wrong GPS - UTC) is a disagreement,
 * counted and kept in disagree_s while it lasts, never a step of the labels;
 * pps_label_shift moves the offset on purpose (GPS - UTC changed: a leap
 * second the receiver or the leap-second file announced). Edges that are
 * not on the grid (noise, a second pulse) get no label. When the grid is lost
 * (no grid edge for a while) three edges a whole number of seconds apart
 * start it again; the numbering continues when the gap is short enough for
 * the host clock not to lose count.
 */
#define PPS_LABEL_VOTES 8
#define PPS_LABEL_CANDIDATES 8

typedef struct pps_label_config {
    int64_t grid_tol_ns;       /* edge-to-grid tolerance, plus the rate term below (default 1 ms) */
    double  max_rate_ppm;      /* host rate error allowed before the period is learnt (default 500) */
    double  rate_tol_ppm;      /* once it is learnt (default 20) */
    int     votes_needed;      /* agreeing votes for a new offset (default 3), and more than half */
    int64_t max_gap_s;         /* longest edge gap the numbering survives (default 1200 s) */
} pps_label_config_t;

typedef struct pps_label {
    pps_label_config_t cfg;
    int     have_grid;
    int64_t grid_h_ns;         /* newest grid edge, host ns */
    int64_t grid_n;            /* its number */
    double  period_ns;         /* host ns per GPS second */
    int     period_known;
    int64_t cand_h[PPS_LABEL_CANDIDATES];
    int     ncand;
    int64_t vote[PPS_LABEL_VOTES];
    int     nvote, vote_next;
    int     have_offset;
    int64_t offset;            /* L = GPS second - grid number */
    uint64_t regrids, offset_changes, off_grid;
    int64_t last_jump_s; /* the last jump of the receiver's time against the held offset, s */
    int64_t disagree_s;  /* the receiver's time minus the labels now (0: they agree) */
} pps_label_t;

pps_label_config_t pps_label_config_default(void);
void pps_label_init(pps_label_t *l, const pps_label_config_t *cfg); /* NULL: defaults */

/* an edge (host ns, in arrival order): returns its GPS second, or -1 (no label yet, off the grid) */
int64_t pps_label_edge(pps_label_t *l, int64_t edge_host_ns);

/* a time sentence: GPS second gps_s (UTC + leap) read at host time t_host_ns */
void pps_label_time(pps_label_t *l, int64_t gps_s, int64_t t_host_ns);

/* GPS - UTC changed by delta_s: the held offset and the votes move with it (the labels step by delta_s) */
void pps_label_shift(pps_label_t *l, int64_t delta_s);

#ifdef __cplusplus
}
#endif
#endif
