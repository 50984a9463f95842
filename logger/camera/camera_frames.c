/* camera_frames: frame-id gap counting, trigger matching, PTP time and Mono12Packed unpacking for rigsync-camera. */
#include "camera_frames.h"

#include <stddef.h>
#include <string.h>
#include <strings.h>

void camera_frame_ids_reset(camera_frame_ids_t *f)
{
    f->started = 0;
    f->last_id = 0;
}

int64_t camera_frame_ids_update(camera_frame_ids_t *f, uint64_t frame_id)
{
    if (!f->started) {
        f->started = 1;
        f->last_id = frame_id;
        return 0;
    }
    uint64_t last = f->last_id;
    int64_t gap;
    if (last >= 1 && last <= 65535 && frame_id >= 1 && frame_id <= 65535) {
        /* 16-bit ids in 1..65535: steps are taken modulo 65535 */
        int64_t step = ((int64_t)frame_id - (int64_t)last + 65535) % 65535;
        if (step == 0 || step > 32767) {
            f->duplicates++;
            if (step > 32767)   /* well behind: treat as a restart of the sequence */
                f->last_id = frame_id;
            return -1;
        }
        gap = step - 1;
    } else {
        if (frame_id <= last) {
            f->duplicates++;
            f->last_id = frame_id;
            return -1;
        }
        gap = (int64_t)(frame_id - last - 1);
    }
    f->last_id = frame_id;
    f->missing += gap;
    return gap;
}

void camera_triggers_add(camera_triggers_t *t, const camera_trigger_t *trig)
{
    t->ring[t->n % CAMERA_TRIGGERS_KEPT] = *trig;
    t->n++;
}

int camera_triggers_match(const camera_triggers_t *t, int64_t t_exposure_start_ns, int64_t tolerance_ns,
                          camera_trigger_t *out)
{
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    int64_t best_err = -1;
    for (int64_t i = 0; i < kept; i++) {
        const camera_trigger_t *c = &t->ring[i];
        int64_t err = c->t_ns - t_exposure_start_ns;
        if (err < 0)
            err = -err;
        if (err <= tolerance_ns && (best_err < 0 || err < best_err)) {
            best_err = err;
            *out = *c;
        }
    }
    return best_err >= 0;
}

void camera_trigger_lock_reset(camera_trigger_lock_t *lk)
{
    lk->locked = 0;
    lk->misses = 0;
    lk->bias_ns = 0;
}

/* the smallest positive interval between consecutive kept reports, or 0 with fewer than two */
static int64_t triggers_spacing_ns(const camera_triggers_t *t)
{
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    int64_t best = 0;
    for (int64_t k = t->n - kept + 1; k < t->n; k++) {
        int64_t d = t->ring[k % CAMERA_TRIGGERS_KEPT].t_ns - t->ring[(k - 1) % CAMERA_TRIGGERS_KEPT].t_ns;
        if (d > 0 && (best == 0 || d < best))
            best = d;
    }
    return best;
}

int camera_triggers_match_tracked(const camera_triggers_t *t, camera_trigger_lock_t *lk, int64_t t_est_ns,
                                  int64_t tolerance_ns, camera_trigger_t *out)
{
    if (lk->locked) {
        if (!camera_triggers_match(t, t_est_ns - lk->bias_ns, tolerance_ns, out))
            return 0;
        lk->bias_ns += (t_est_ns - out->t_ns - lk->bias_ns) / 8;
        lk->misses = 0;
        return 1;
    }
    int64_t spacing = triggers_spacing_ns(t);
    if (spacing <= 0)
        return camera_triggers_match(t, t_est_ns, tolerance_ns, out);
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    const camera_trigger_t *best = NULL;
    for (int64_t i = 0; i < kept; i++) {
        const camera_trigger_t *c = &t->ring[i];
        if (c->t_ns <= t_est_ns + tolerance_ns && (!best || c->t_ns > best->t_ns))
            best = c;
    }
    if (!best || (double)(t_est_ns - best->t_ns) >= 0.9 * (double)spacing)
        return 0;
    *out = *best;
    lk->locked = 1;
    lk->misses = 0;
    lk->bias_ns = t_est_ns - best->t_ns;
    return 1;
}

void camera_trigger_lock_miss(camera_trigger_lock_t *lk)
{
    if (lk->locked && ++lk->misses >= 3)
        camera_trigger_lock_reset(lk);
}

size_t camera_unpack_mono12packed(const uint8_t *in, size_t in_len, uint16_t *out, size_t npix)
{
    size_t n = 0;
    for (size_t i = 0; i + 2 < in_len && n + 1 < npix + 1; i += 3) {
        uint8_t b0 = in[i], b1 = in[i + 1], b2 = in[i + 2];
        if (n < npix)
            out[n++] = (uint16_t)((b0 << 4) | (b1 & 0x0f));
        if (n < npix)
            out[n++] = (uint16_t)((b2 << 4) | (b1 >> 4));
    }
    return n;
}

int64_t camera_ptp_to_gps_ns(int64_t t_ptp_ns, int timescale)
{
    return timescale == CAMERA_PTP_GPS ? t_ptp_ns : t_ptp_ns - CAMERA_PTP_TAI_MINUS_GPS_NS;
}

int camera_ptp_status_is_slave(const char *status)
{
    return status && strcasecmp(status, "Slave") == 0;
}

int camera_ptp_frame_in_slave_run(int slave_now, int64_t slave_since_ns, int64_t t_arrival_host_ns,
                                  int64_t exposure_ns, int64_t guard_ns)
{
    if (!slave_now || slave_since_ns <= 0)
        return 0;
    return t_arrival_host_ns - exposure_ns - guard_ns >= slave_since_ns;
}
