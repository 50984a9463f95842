/* libFuzzer target: the NMEA time-sentence parser on any bytes, split at fuzzer-chosen points. */
#include "pps_nmea.h"

#include <stddef.h>
#include <stdint.h>

static void sink(void *user, const pps_nmea_time_t *t)
{
    /* every delivered time has sane fields */
    if (t->frac_ns < 0 || t->frac_ns >= 1000000000 || t->utc_s < 315964800LL)
        __builtin_trap();
    *(volatile int64_t *)user = t->utc_s;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    pps_nmea_t p;
    pps_nmea_init(&p);
    volatile int64_t last = 0;
    size_t chunk = size ? (size_t)data[0] % 53 + 1 : 1;
    for (size_t i = 0; i < size;) {
        size_t n = size - i < chunk ? size - i : chunk;
        pps_nmea_push(&p, data + i, n, sink, (void *)&last);
        if (p.len > PPS_NMEA_MAX_LEN)
            __builtin_trap();
        i += n;
    }
    return 0;
}
