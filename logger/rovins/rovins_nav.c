/* rovins_nav: the status flags a field crew needs, decoded from the iXblue raw status words. */
#include "rovins_nav.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* bit positions from the iXblue INS interface description */
#define ALGO1_NAVIGATION      (1u << 0)
#define ALGO1_ALIGNMENT       (1u << 1)
#define ALGO1_FINE_ALIGNMENT  (1u << 2)
#define SYS1_INTERNAL_TIME    (1u << 24)
#define SYS2_UTC_DETECTED     (1u << 9)
#define SYS2_PPS_DETECTED     (1u << 11)
#define SENSOR2_DEGRADED      (1u << 30)
#define SENSOR2_FAILURE       (1u << 31)

void rovins_nav_flags(const rovins_nav_t *n, rovins_flags_t *f)
{
    memset(f, 0, sizeof(*f));
    if (n->have & ROVINS_HAVE_ALGO_STATUS) {
        f->navigation = !!(n->algo_status[0] & ALGO1_NAVIGATION);
        f->alignment = !!(n->algo_status[0] & ALGO1_ALIGNMENT);
        f->fine_alignment = !!(n->algo_status[0] & ALGO1_FINE_ALIGNMENT);
    }
    if (n->have & ROVINS_HAVE_SYSTEM_STATUS) {
        f->internal_time = !!(n->system_status[0] & SYS1_INTERNAL_TIME);
        f->utc_detected = !!(n->system_status[1] & SYS2_UTC_DETECTED);
        f->pps_detected = !!(n->system_status[1] & SYS2_PPS_DETECTED);
    }
    if (n->have & ROVINS_HAVE_SENSOR_STATUS) {
        f->degraded = !!(n->sensor_status[1] & SENSOR2_DEGRADED);
        f->failure = !!(n->sensor_status[1] & SENSOR2_FAILURE);
    }
}

int rovins_parse_origin(const char *s, double v[3])
{
    for (int i = 0; i < 3; i++) {
        char *end;
        v[i] = strtod(s, &end);
        if (end == s || (i < 2 && *end != ',') || (i == 2 && *end) || !isfinite(v[i]))
            return -1;
        s = end + 1;
    }
    return fabs(v[0]) > 90.0 ? -2 : 0;
}
