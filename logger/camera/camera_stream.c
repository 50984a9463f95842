/* camera_stream: each buffer from the stream becomes an image_t, timed by camera_time, published in order. */
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

_Static_assert(CAMERA_TIME_PASSIVE == RIGSYNC_IMAGE_T_TIME_PASSIVE && CAMERA_TIME_TRIGGER == RIGSYNC_IMAGE_T_TIME_TRIGGER &&
                   CAMERA_TIME_PTP == RIGSYNC_IMAGE_T_TIME_PTP,
               "camera_time sources are image_t's");

static int64_t cpu_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* PNG-encodes where asked, publishes and counts one frame; m gets its seq here (frames go out in order) */
static void cam_publish_frame(cam_t *c, rigsync_image_t *m, const uint8_t *data, size_t size)
{
    m->header.seq = c->seq++;
    m->encoding = RIGSYNC_IMAGE_T_ENCODING_RAW;
    m->size = (int32_t)size;
    m->data = (uint8_t *)data;
    if (c->cfg.encoding == RIGSYNC_IMAGE_T_ENCODING_PNG) {
        const uint8_t *png = NULL;
        size_t png_len = 0;
        int64_t t0 = cpu_ns();
        if (camera_png_encode(&c->png, data, size, m->width, m->height, m->pixel_format, c->cfg.png_level, &png,
                              &png_len) == 0) {
            m->encoding = RIGSYNC_IMAGE_T_ENCODING_PNG;
            m->size = (int32_t)png_len;
            m->data = (uint8_t *)png;
        } else {
            rs_log_warn("camera %s: cannot PNG-encode %s; publishing raw", c->dev.device_id, m->pixel_format);
        }
        c->count.png_ns_total += cpu_ns() - t0;
    }
    if (m->time_source == RIGSYNC_IMAGE_T_TIME_PTP)
        c->ptp.frames++;
    else if (m->time_source == RIGSYNC_IMAGE_T_TIME_PASSIVE && c->ptp.status_feature)
        c->ptp.fallback_frames++;
    if (rigsync_image_t_publish(c->lcm, c->cfg.channel, m) != 0) {
        c->count.publish_errors++;
        rs_log_warn("LCM publish of frame id %llu (%d bytes) on %s failed", (unsigned long long)m->frame_id, m->size,
                    c->cfg.channel);
        return;
    }
    c->count.published++;
    c->count.bytes_published += m->size;
}

/* the frame's header times and time_source from the choice */
static void cam_set_time(rigsync_image_t *m, const camera_frame_time_t *ft, const camera_ptp_poll_state_t *poll)
{
    camera_time_t t;
    camera_time_choose(ft, poll, &t);
    m->header.t_ns = t.t_ns;
    m->header.t_host_ns = ft->t_host_ns;
    m->header.t_dev = ft->t_dev_ns;
    m->header.sync = t.sync;
    m->header.t_sigma_ns = t.t_sigma_ns;
    m->time_source = t.source;
    m->trigger_seq = t.trigger_seq;
}

void cam_frames_flush(cam_t *c, const camera_ptp_poll_state_t *poll)
{
    for (int i = 0; i < c->n_pending; i++) {
        cam_pending_t *p = &c->pending[i];
        cam_set_time(&p->m, &p->time, poll);
        p->m.pixel_format = p->pfname;
        size_t size = 0;
        const uint8_t *data = arv_buffer_get_image_data(p->buf, &size);
        cam_publish_frame(c, &p->m, data, size);
        if (c->dev.stream)
            arv_stream_push_buffer(c->dev.stream, p->buf);
        else
            g_object_unref(p->buf);
        p->buf = NULL;
    }
    c->n_pending = 0;
}

static void cam_pixel_format_name(ArvPixelFormat pf, char *out, size_t len)
{
    const char *name = NULL;
    switch (pf) {
    case ARV_PIXEL_FORMAT_MONO_8: name = "Mono8"; break;
    case ARV_PIXEL_FORMAT_MONO_10: name = "Mono10"; break;
    case ARV_PIXEL_FORMAT_MONO_12: name = "Mono12"; break;
    case ARV_PIXEL_FORMAT_MONO_12_PACKED: name = "Mono12Packed"; break;
    case ARV_PIXEL_FORMAT_MONO_16: name = "Mono16"; break;
    default: name = NULL;
    }
    if (name)
        snprintf(out, len, "%s", name);
    else
        snprintf(out, len, "0x%08x", (unsigned)pf);
}

/* the board is reporting triggers: this frame's report may still be on its way; waits up to --trigger-wait-ms */
static int cam_wait_for_trigger(cam_t *c, camera_frame_time_t *ft, uint64_t frame_id)
{
    int64_t deadline = rs_time_monotonic_ns() + c->cfg.trigger_wait_ns;
    int lcm_fd = lcm_get_fileno(c->lcm);
    int r = CAMERA_MATCH_WAIT;
    for (int64_t now = rs_time_monotonic_ns(); r == CAMERA_MATCH_WAIT && now < deadline; now = rs_time_monotonic_ns()) {
        struct pollfd pfd = {.fd = lcm_fd, .events = POLLIN};
        int ms = (int)((deadline - now) / 1000000) + 1;
        if (poll(&pfd, 1, ms) > 0 && (pfd.revents & POLLIN)) {
            lcm_handle_timeout(c->lcm, 0);
            r = camera_time_match_trigger_by_seq(ft, &c->trigger_match, frame_id, 0);
        }
    }
    if (r == CAMERA_MATCH_WAIT)
        r = camera_time_match_trigger_by_seq(ft, &c->trigger_match, frame_id, 1);
    return r;
}

int cam_frame_handle(cam_t *c, ArvBuffer *buf)
{
    int64_t rt_minus_mono = rs_time_realtime_minus_monotonic_ns();
    ArvBufferStatus st = arv_buffer_get_status(buf);
    uint64_t frame_id = arv_buffer_get_frame_id(buf);
    /* 0 is never a GigE Vision block id: a buffer that failed before its leader arrived has no id */
    int64_t gap = frame_id ? camera_frame_ids_update(&c->ids, frame_id) : 0;
    if (gap > 0)
        rs_log_warn("camera %s: %lld frame(s) missing before frame id %llu", c->dev.device_id, (long long)gap,
                    (unsigned long long)frame_id);
    c->dev.last_frame_mono_ns = rs_time_monotonic_ns();
    if (st != ARV_BUFFER_STATUS_SUCCESS || arv_buffer_get_payload_type(buf) != ARV_BUFFER_PAYLOAD_TYPE_IMAGE) {
        /* incomplete or broken: counted and dropped, never published as if whole */
        c->count.incomplete++;
        return 0;
    }
    size_t size = 0;
    const uint8_t *data = arv_buffer_get_image_data(buf, &size);
    gint w = arv_buffer_get_image_width(buf), h = arv_buffer_get_image_height(buf);
    ArvPixelFormat pf = arv_buffer_get_image_pixel_format(buf);
    if (!data || w <= 0 || h <= 0) {
        c->count.incomplete++;
        return 0;
    }
    if (c->dev.exposure_is_auto)
        cam_device_read_exposure_gain(c);

    cam_pending_t fr;
    memset(&fr, 0, sizeof(fr));
    rigsync_image_t *m = &fr.m;
    /* Aravis' system timestamp is CLOCK_REALTIME (first packet of the frame): to MONOTONIC with the paired reading */
    int64_t t_host = (int64_t)arv_buffer_get_system_timestamp(buf) - rt_minus_mono;
    int64_t t_dev = (int64_t)arv_buffer_get_timestamp(buf);
    int64_t exposure_ns = (int64_t)llround(c->dev.exposure_us * 1000.0);
    camera_frame_time_t *ft = &fr.time;
    camera_time_begin(ft, t_dev, t_host, exposure_ns, c->clock, c->latch.cmd && c->latch.since_open, c->timebase,
                      c->ptp.status_feature && c->ptp.slave, c->cfg.ptp_timescale);
    /* by sequence (camera_frames.h); a frame whose report may still come waits for it while the board reports */
    int expected = camera_time_trigger_expected(&c->trigger_match.triggers, c->last_trigger_rx_ns, rs_time_monotonic_ns());
    if (camera_time_match_trigger_by_seq(ft, &c->trigger_match, frame_id, !expected) == CAMERA_MATCH_WAIT)
        cam_wait_for_trigger(c, ft, frame_id);
    if (ft->trigger_matched)
        c->count.trigger_matched++;
    else if (c->trigger_match.triggers.n > 0)
        c->count.trigger_unmatched++;

    m->width = w;
    m->height = h;
    m->stride = (int32_t)(size / (size_t)h);
    cam_pixel_format_name(pf, fr.pfname, sizeof(fr.pfname));
    m->pixel_format = fr.pfname;
    m->frame_id = (int64_t)frame_id;
    m->exposure_us = (float)c->dev.exposure_us;
    m->gain_db = (float)c->dev.gain_db;
    if (!camera_time_needs_ptp_poll(ft) && c->n_pending == 0) {
        cam_set_time(m, ft, NULL);
        cam_publish_frame(c, m, data, size);
        return 0;
    }
    /* a PTP candidate waits for the next status poll; any frame after one waits too, to keep the order */
    if (c->n_pending == CAM_PENDING_MAX)
        cam_ptp_poll(c);  /* resolves (and empties) the queue now */
    fr.buf = buf;
    c->pending[c->n_pending] = fr;
    c->pending[c->n_pending].m.pixel_format = c->pending[c->n_pending].pfname;
    c->n_pending++;
    return 1;
}
