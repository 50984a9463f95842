/* rs_time: clock readings in int64 ns, and the paired reading that converts REALTIME stamps to MONOTONIC. */
#ifndef RS_TIME_H
#define RS_TIME_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

int64_t rs_time_monotonic_ns(void);
int64_t rs_time_realtime_ns(void);
/* CLOCK_REALTIME minus CLOCK_MONOTONIC now, from the tightest of a few bracketed readings, ns */
int64_t rs_time_realtime_minus_monotonic_ns(void);

#ifdef __cplusplus
}
#endif
#endif
