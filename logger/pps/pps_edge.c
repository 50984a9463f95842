/* pps_edge: the edge-source interface and the dispatch on the spec prefix. */
#include "pps_edge.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct pps_edge {
    const pps_edge_ops_t *ops;
    void *impl;
    char describe[160];
};

pps_edge_t *pps_edge_wrap(const pps_edge_ops_t *ops, void *impl, const char *describe)
{
    pps_edge_t *e = calloc(1, sizeof(*e));
    if (!e) {
        ops->close(impl);
        return NULL;
    }
    e->ops = ops;
    e->impl = impl;
    snprintf(e->describe, sizeof(e->describe), "%s", describe);
    return e;
}

pps_edge_t *pps_edge_open(const char *spec, char *err, size_t errlen)
{
    if (!spec || !*spec) {
        snprintf(err, errlen, "no edge source given (gpiod:CHIP:LINE[:falling], pps:/dev/ppsN or fifo:PATH)");
        return NULL;
    }
    if (strncmp(spec, "fifo:", 5) == 0)
        return pps_edge_fifo_open(spec + 5, err, errlen);
    if (strncmp(spec, "gpiod:", 6) == 0)
        return pps_edge_gpiod_open(spec + 6, err, errlen);
    if (strncmp(spec, "pps:", 4) == 0)
        return pps_edge_ppsapi_open(spec + 4, err, errlen);
    snprintf(err, errlen, "edge source '%s': unknown kind (gpiod:CHIP:LINE[:falling], pps:/dev/ppsN or fifo:PATH)", spec);
    return NULL;
}

void pps_edge_close(pps_edge_t *e)
{
    if (!e)
        return;
    e->ops->close(e->impl);
    free(e);
}

int pps_edge_fd(const pps_edge_t *e) { return e->ops->fd(e->impl); }

int pps_edge_read(pps_edge_t *e, int64_t *edge_ns, int max, char *err, size_t errlen)
{
    return e->ops->read(e->impl, edge_ns, max, err, errlen);
}

const char *pps_edge_describe(const pps_edge_t *e) { return e->describe; }
