/* rs_timebase: host -> GPS time. Until PPS support lands this stays FREE on the host base. */
#include "rs_timebase.h"

#include <stdlib.h>

struct rs_timebase {
    int64_t edges;
};

rs_timebase_t *rs_timebase_new(void)
{
    return calloc(1, sizeof(rs_timebase_t));
}

void rs_timebase_free(rs_timebase_t *tb)
{
    free(tb);
}

int rs_timebase_add_edge(rs_timebase_t *tb, int64_t edge_host_ns, int64_t gps_s)
{
    (void)edge_host_ns;
    (void)gps_s;
    tb->edges++;
    return 0;
}

int rs_timebase_map(const rs_timebase_t *tb, int64_t t_host_ns, int64_t *t_ns, double *sigma_ns)
{
    (void)tb;
    *t_ns = t_host_ns;
    if (sigma_ns)
        *sigma_ns = 0.0;
    return RS_SYNC_FREE;
}

double rs_timebase_rate_error_ppm(const rs_timebase_t *tb) { (void)tb; return 0.0; }
double rs_timebase_last_residual_ns(const rs_timebase_t *tb) { (void)tb; return 0.0; }
int rs_timebase_edges_used(const rs_timebase_t *tb) { (void)tb; return 0; }
int64_t rs_timebase_rejected_edges(const rs_timebase_t *tb) { (void)tb; return 0; }
int64_t rs_timebase_missing_edges(const rs_timebase_t *tb) { (void)tb; return 0; }
