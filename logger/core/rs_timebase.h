/* rs_timebase: host CLOCK_MONOTONIC -> GPS time from labelled PPS edges (FREE, LOCKED, HOLDOVER). */
#ifndef RS_TIMEBASE_H
#define RS_TIMEBASE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { RS_SYNC_FREE = 0, RS_SYNC_LOCKED = 1, RS_SYNC_HOLDOVER = 2 };

typedef struct rs_timebase rs_timebase_t;

/*
 * The model: over a sliding window of accepted edges, GPS time minus host
 * time is fitted by least squares as a line (host rate error), or a parabola
 * (rate error and its drift) once the window spans quad_span_ns. Inside the
 * window the polynomial is used; beyond its ends the tangent at the end
 * (holdover extrapolates with the last rate). An edge is accepted when it
 * lies within a gate of the fit's prediction of a whole GPS second (the gate
 * grows with the stated uncertainty, so it opens during holdover); before the
 * first lock, lock_edges labelled edges whose host spacing fits their
 * labels at a plausible rate make the first fit. The output never jumps:
 * every new fit is joined to the previous output by a slew at slew_ppm (the
 * holdover error at a re-lock, sub-us at an ordinary update); only offsets
 * beyond step_above_ns (a wrong earlier lock, relabelled seconds) step.
 */
typedef struct rs_timebase_config {
    int     window_edges;       /* most edges in the fit window (default 120, at most 512) */
    int64_t window_span_ns;     /* edges older than this before the newest leave the window (default 120 s) */
    int64_t quad_span_ns;       /* the fit gains a rate-drift term once the window spans this (default 60 s) */
    int     lock_edges;         /* consistent labelled edges needed to lock or re-lock (default 6) */
    int64_t holdover_after_ns;  /* LOCKED becomes HOLDOVER this long after the newest edge (default 2.5 s) */
    int64_t gate_min_ns;        /* acceptance gate around the predicted second, at least (default 20 us) */
    int64_t gate_max_ns;        /* and at most (default 100 ms) */
    double  gate_sigmas;        /* gate = gate_min + gate_sigmas * stated sigma (default 6) */
    double  max_rate_ppm;       /* host rate errors beyond this are implausible when locking (default 500) */
    double  slew_ppm;           /* re-lock offsets are slewed away at this rate (default 100 ppm) */
    int64_t step_above_ns;      /* re-lock offsets beyond this step instead (default 1 ms) */
    double wander_ppm_per_s;    /* assumed host rate wander, for the holdover uncertainty (default 0.003: 5.4 us after a
                                   minute, against 4.1-4.4 us measured; 0.001 stated 2.2 us) */
    int     reacquire_after;    /* this many labelled edges in a row off the fit restart the lock (default 8) */
} rs_timebase_config_t;

rs_timebase_config_t rs_timebase_config_default(void);

rs_timebase_t *rs_timebase_new(void);
/* NULL config: defaults; returns NULL when a value is out of range */
rs_timebase_t *rs_timebase_new_with(const rs_timebase_config_t *config);
void rs_timebase_free(rs_timebase_t *tb);

/*
 * One PPS edge: its host CLOCK_MONOTONIC stamp and the GPS second that starts
 * at it (-1 when not labelled: once locked, the fit labels it). Returns 1
 * when the edge was accepted into the fit, 0 when rejected (spurious, off the
 * fit, label disagreeing with the fit, duplicate) or not usable yet
 * (unlabelled before the first lock).
 */
int rs_timebase_add_edge(rs_timebase_t *tb, int64_t edge_host_ns, int64_t gps_s);

/*
 * Maps a host time to the rig time base. Returns the sync state at t_host_ns;
 * *t_ns gets GPS ns (LOCKED/HOLDOVER) or t_host_ns itself (FREE), *sigma_ns
 * the stated 1-sigma uncertainty (0 when FREE). sigma_ns may be NULL.
 */
int rs_timebase_map(const rs_timebase_t *tb, int64_t t_host_ns, int64_t *t_ns, double *sigma_ns);

double  rs_timebase_rate_error_ppm(const rs_timebase_t *tb);   /* host runs fast when > 0 */
double  rs_timebase_last_residual_ns(const rs_timebase_t *tb); /* last edge minus the fit's prediction, ns */
int     rs_timebase_edges_used(const rs_timebase_t *tb);
int64_t rs_timebase_rejected_edges(const rs_timebase_t *tb);
int64_t rs_timebase_missing_edges(const rs_timebase_t *tb);
/* GPS second the last accepted edge was labelled with (-1 before any) */
int64_t rs_timebase_last_gps_s(const rs_timebase_t *tb);
/* times the lock was (re)acquired and times a re-lock stepped instead of slewing */
int64_t rs_timebase_locks(const rs_timebase_t *tb);
int64_t rs_timebase_steps(const rs_timebase_t *tb);

#ifdef __cplusplus
}
#endif
#endif
