/* libFuzzer target: the LCM subscribers of the C services, on any bytes: PPS (every service's time base:
 * rs_service's on_pps) and TRIGGER (rigsync-camera's on_trigger), each through the generated C decoder the
 * subscription runs, then what the handler does with the message: the time base's edge fit and map, the
 * camera's trigger matcher. PPS goes through rs_lcm_guard first, as in the services (LCM's own string decoder
 * leaked what it allocated for a string the bytes did not hold). The first byte picks the channel and whether the type's fingerprint leads. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "camera_frames.h"
#include "rigsync_pps_t.h"
#include "rigsync_trigger_t.h"
#include "rs_lcm_guard.h"
#include "rs_timebase.h"

static uint8_t *with_hash(int64_t hash, const uint8_t *data, size_t size, size_t *len)
{
    uint8_t *b = malloc(size + 8);
    if (!b)
        return NULL;
    for (int i = 0; i < 8; i++)
        b[i] = (uint8_t)((uint64_t)hash >> (56 - 8 * i));
    memcpy(b + 8, data, size);
    *len = size + 8;
    return b;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    const uint8_t sel = data[0];
    data++;
    size--;
    static rs_timebase_t *tb;
    static camera_matcher_t m;
    static int64_t frames;
    if (!tb || (sel & 0x80)) { /* state across inputs, as in a service, reset now and then */
        if (tb)
            rs_timebase_free(tb);
        tb = rs_timebase_new();
        camera_matcher_init(&m, 2000000);
    }
    size_t len = size;
    uint8_t *buf = NULL;
    if (sel & 2) {
        buf = with_hash((sel & 1) ? __rigsync_trigger_t_get_hash() : __rigsync_pps_t_get_hash(), data, size, &len);
        if (!buf)
            return 0;
    }
    const uint8_t *msg = buf ? buf : data;
    if (sel & 1) {
        rigsync_trigger_t t;
        if (rigsync_trigger_t_decode(msg, 0, (int)len, &t) >= 0) {
            camera_trigger_t ct = {.trigger_seq = t.trigger_seq,
                                   .t_ns = t.header.t_ns,
                                   .sync = t.header.sync,
                                   .t_sigma_ns = t.header.t_sigma_ns};
            camera_matcher_add_trigger(&m, &ct);
            camera_match_frame_t f = {.frame_id = (uint64_t)++frames,
                                      .t_dev_ns = t.header.t_dev,
                                      .t_est_ns = (int64_t)((uint64_t)t.header.t_ns + 1000),
                                      .t_est_sync = t.header.sync};
            camera_trigger_t out;
            (void)camera_matcher_frame(&m, &f, sel & 4 ? 1 : 0, &out);
            rigsync_trigger_t_decode_cleanup(&t);
        }
    } else {
        rigsync_pps_t p;
        if (rs_pps_decode_guarded(msg, (int)len, &p) == 0) {
            (void)rs_timebase_add_edge(tb, p.edge_host_ns, p.gps_s);
            int64_t t_ns;
            double sigma;
            (void)rs_timebase_map(tb, (int64_t)((uint64_t)p.edge_host_ns + 500000000), &t_ns, &sigma);
            (void)rs_timebase_rate_error_ppm(tb);
            rigsync_pps_t_decode_cleanup(&p);
        }
    }
    free(buf);
    return 0;
}
