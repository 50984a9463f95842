/* rs_time: int64 ns clock readings. */
#include "rs_time.h"

#include <time.h>

static int64_t ts_ns(clockid_t id)
{
    struct timespec ts;
    clock_gettime(id, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int64_t rs_time_monotonic_ns(void)
{
    return ts_ns(CLOCK_MONOTONIC);
}

int64_t rs_time_realtime_ns(void)
{
    return ts_ns(CLOCK_REALTIME);
}

int64_t rs_time_realtime_minus_monotonic_ns(void)
{
    int64_t best_gap = INT64_MAX, best = 0;
    for (int i = 0; i < 5; i++) {
        int64_t m0 = ts_ns(CLOCK_MONOTONIC);
        int64_t r = ts_ns(CLOCK_REALTIME);
        int64_t m1 = ts_ns(CLOCK_MONOTONIC);
        if (m1 - m0 < best_gap) {
            best_gap = m1 - m0;
            best = r - (m0 + (m1 - m0) / 2);
        }
    }
    return best;
}
