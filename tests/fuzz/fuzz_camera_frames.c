/* libFuzzer target: camera_frames.c (frame-id gaps, trigger matching by time and by sequence, PTP time and
 * status, Mono12Packed) driven by an operation stream: each step an opcode byte, then its operands. */
#include <stdint.h>
#include <string.h>

#include "camera_frames.h"

typedef struct {
    const uint8_t *p;
    size_t n;
} rd_t;

static uint64_t take(rd_t *r, int bytes)
{
    uint64_t v = 0;
    for (int i = 0; i < bytes; i++) {
        v = v << 8 | (r->n ? *r->p : 0);
        if (r->n) {
            r->p++;
            r->n--;
        }
    }
    return v;
}

/* a time near the others most of the time (small steps), anything sometimes */
static int64_t take_time(rd_t *r, int64_t *clock)
{
    uint8_t k = (uint8_t)take(r, 1);
    if (k < 200)
        *clock = (int64_t)((uint64_t)*clock + take(r, 3) * 1000 - 2000000); /* wraps, as the fuzzer asks */
    else
        *clock = (int64_t)take(r, 8);
    return *clock;
}

/* the service's own estimate of an exposure start (from its clocks, not from a message): within 2^60 ns */
static int64_t take_plausible(rd_t *r, int64_t *clock)
{
    return (int64_t)((uint64_t)take_time(r, clock) & (((uint64_t)1 << 60) - 1));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    rd_t r = {data, size};
    static camera_matcher_t m;
    camera_frame_ids_t ids;
    camera_trigger_lock_t lk;
    memset(&ids, 0, sizeof(ids)); /* as the service's state starts (calloc) */
    camera_frame_ids_reset(&ids);
    camera_trigger_lock_reset(&lk);
    camera_matcher_init(&m, 1000000 + (int64_t)take(&r, 2) * 1000);
    int64_t clock = 1000000000, dev = 0, seq = 0;
    uint64_t fid = 1;
    while (r.n > 0) {
        const uint8_t op = (uint8_t)take(&r, 1);
        switch (op % 10) {
        case 0: {
            const int64_t before = ids.missing;
            fid = (op & 0x80) ? take(&r, 8) : fid + take(&r, 1) % 4;
            const int64_t gap = camera_frame_ids_update(&ids, fid);
            if (gap < -1 || ids.missing < before)
                __builtin_trap();
            break;
        }
        case 1: {
            camera_trigger_t t = {.trigger_seq = (op & 0x80) ? (int64_t)take(&r, 8) : (seq += (int64_t)take(&r, 1) % 3),
                                  .t_ns = take_time(&r, &clock),
                                  .sync = (int8_t)(take(&r, 1) % 4),
                                  .t_sigma_ns = (float)take(&r, 2)};
            camera_matcher_add_trigger(&m, &t); /* the service's only way in: reports from TRIGGER */
            break;
        }
        case 2: {
            dev += (int64_t)take(&r, 3) * 100;
            camera_match_frame_t f = {.frame_id = (op & 0x80) ? take(&r, 2) : fid++,
                                      .t_dev_ns = dev,
                                      .t_est_ns = take_time(&r, &clock),
                                      .t_est_sync = (int8_t)(take(&r, 1) % 4)};
            camera_trigger_t out;
            const int k = camera_matcher_frame(&m, &f, op & 0x40 ? 1 : 0, &out);
            if (k < CAMERA_MATCH_NONE || k > CAMERA_MATCH_WAIT || ((op & 0x40) && k == CAMERA_MATCH_WAIT))
                __builtin_trap();
            break;
        }
        case 3: {
            camera_trigger_t out;
            (void)camera_triggers_match(&m.triggers, take_plausible(&r, &clock), (int64_t)take(&r, 3), &out);
            break;
        }
        case 4: {
            camera_trigger_t out;
            (void)camera_triggers_match_tracked(&m.triggers, &lk, take_plausible(&r, &clock), (int64_t)take(&r, 3),
                                                &out);
            break;
        }
        case 5:
            camera_trigger_lock_miss(&lk);
            break;
        case 6:
            if (op & 0x80)
                camera_matcher_unlock(&m);
            else
                camera_matcher_clock_stepped(&m);
            break;
        case 7:
            (void)camera_ptp_to_gps_ns((int64_t)take(&r, 8), (int)(take(&r, 1) % 3));
            /* host times (the service's CLOCK_MONOTONIC readings), an exposure and a guard: not from a message */
            (void)camera_ptp_frame_in_slave_run((int)(op >> 7), take_plausible(&r, &clock), take_plausible(&r, &clock),
                                                (int64_t)take(&r, 4), (int64_t)take(&r, 4));
            break;
        case 8: {
            size_t in_len = take(&r, 1) % 64, npix = take(&r, 1) % 48;
            if (in_len > r.n)
                in_len = r.n;
            uint16_t out[48];
            const size_t got = camera_unpack_mono12packed(r.p, in_len, out, npix);
            if (got > npix || got > in_len * 2 / 3 + 1)
                __builtin_trap();
            r.p += in_len;
            r.n -= in_len;
            break;
        }
        default: {
            char s[24];
            const size_t len = take(&r, 1) % sizeof(s);
            for (size_t i = 0; i < len; i++)
                s[i] = (char)take(&r, 1);
            s[len] = 0;
            const int slave = camera_ptp_status_is_slave(op & 0x80 ? NULL : s);
            if (slave != 0 && slave != 1)
                __builtin_trap();
        }
        }
    }
    if (m.frames_without_trigger < 0 || m.triggers_without_frame < 0)
        __builtin_trap();
    return 0;
}
