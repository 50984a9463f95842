/* rs_timebase: host CLOCK_MONOTONIC -> GPS time from labelled PPS edges (FREE, LOCKED, HOLDOVER). */
#ifndef RS_TIMEBASE_H
#define RS_TIMEBASE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { RS_SYNC_FREE = 0, RS_SYNC_LOCKED = 1, RS_SYNC_HOLDOVER = 2 };

typedef struct rs_timebase rs_timebase_t;

rs_timebase_t *rs_timebase_new(void);
void rs_timebase_free(rs_timebase_t *tb);

/*
 * One PPS edge: its host CLOCK_MONOTONIC stamp and the GPS second that starts
 * at it (-1 when not labelled). Returns 1 when the edge was accepted into the
 * fit, 0 when rejected (spurious, off the fit).
 */
int rs_timebase_add_edge(rs_timebase_t *tb, int64_t edge_host_ns, int64_t gps_s);

/*
 * Maps a host time to the rig time base. Returns the sync state at t_host_ns;
 * *t_ns gets GPS ns (LOCKED/HOLDOVER) or t_host_ns itself (FREE), *sigma_ns
 * the stated 1-sigma uncertainty (0 when FREE).
 */
int rs_timebase_map(const rs_timebase_t *tb, int64_t t_host_ns, int64_t *t_ns, double *sigma_ns);

double  rs_timebase_rate_error_ppm(const rs_timebase_t *tb);
double  rs_timebase_last_residual_ns(const rs_timebase_t *tb);
int     rs_timebase_edges_used(const rs_timebase_t *tb);
int64_t rs_timebase_rejected_edges(const rs_timebase_t *tb);
int64_t rs_timebase_missing_edges(const rs_timebase_t *tb);

#ifdef __cplusplus
}
#endif
#endif
