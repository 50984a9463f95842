/* camera_stream: each buffer from the stream becomes an image_t, timed by camera_time, published in order. */
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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
    m->header.seq = rs_service_next_seq(c->svc);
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
    const char *channel = rs_service_channel(c->svc);
    rs_counters_t *n = rs_service_counters(c->svc);
    if (rigsync_image_t_publish(c->lcm, channel, m) != 0) {
        c->count.publish_errors++;
        n->errors++;
        rs_log_warn("LCM publish of frame id %llu (%d bytes) on %s failed", (unsigned long long)m->frame_id, m->size,
                    channel);
        return;
    }
    c->count.published++;
    c->count.bytes_published += m->size;
    if (m->size > c->count.largest_bytes)
        c->count.largest_bytes = m->size;
    n->samples++;
    n->bytes += m->size;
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

/*
 * whether the frame's time is final: its trigger is decided (a frame held while acquiring: the lock is taken, or
 * the matcher no longer holds it, or its hold is over), and it had its PTP poll if it needs one
 */
static int cam_pending_ready(cam_t *c, cam_pending_t *p, int64_t now_ns)
{
    if (!p->trigger_decided)
        return 0;
    if (p->held && !p->time.trigger_matched && !c->trigger_match.locked &&
        camera_matcher_holds(&c->trigger_match, (uint64_t)p->m.frame_id) && now_ns < p->hold_until_ns)
        return 0;
    p->held = 0;
    return !camera_time_needs_ptp_poll(&p->time) || p->polled;
}

/* a frame acquired the lock: the held frames it tied back take their triggers */
static void cam_frames_tie_back(cam_t *c)
{
    camera_match_resolved_t r[CAMERA_MATCH_HELD];
    int n = camera_matcher_take_resolved(&c->trigger_match, r, CAMERA_MATCH_HELD);
    for (int k = 0; k < n; k++)
        for (int i = 0; i < c->n_pending; i++) {
            cam_pending_t *p = &c->pending[i];
            if (p->held && !p->time.trigger_matched && (uint64_t)p->m.frame_id == r[k].frame_id) {
                p->time.trigger = r[k].trigger;
                p->time.trigger_matched = 1;
                p->held = 0;
                c->count.trigger_tied_back++;
            }
        }
}

/* the frame's time is final: publishes it (the buffer stays the caller's) */
static void cam_pending_publish(cam_t *c, cam_pending_t *p)
{
    if (p->time.trigger_matched) {
        c->count.trigger_matched++;
    } else if (c->trigger_match.triggers.n > 0) {
        c->count.trigger_unmatched++;
        if (p->acquiring)
            c->count.trigger_unmatched_acquiring++;
    } else if (c->cfg.trigger) {
        c->count.triggered_before_reports++; /* hardware-triggered, and no TRIGGER report has come yet */
    }
    cam_set_time(&p->m, &p->time, p->polled ? &p->poll : NULL);
    p->m.pixel_format = p->pfname;
    size_t size = 0;
    const uint8_t *data = p->buf ? arv_buffer_get_image_data(p->buf, &size) : NULL;
    cam_publish_frame(c, &p->m, data, size);
}

/*
 * The matcher's step for the frames of the queue, in order (camera_matcher_frame wants every frame, in order): a
 * frame is final once its wait is over (force: now). Stops at the first frame whose report may still come.
 */
static void cam_frames_match(cam_t *c, int64_t now_ns, int force)
{
    for (int i = 0; i < c->n_pending; i++) {
        cam_pending_t *p = &c->pending[i];
        if (p->trigger_decided)
            continue;
        int final = force || p->trigger_deadline_ns == 0 || now_ns >= p->trigger_deadline_ns;
        int r = camera_time_match_trigger_by_seq(&p->time, &c->trigger_match, (uint64_t)p->m.frame_id, final);
        if (r == CAMERA_MATCH_WAIT)
            return;
        p->trigger_decided = 1;
        if (r == CAMERA_MATCH_TIME)
            cam_frames_tie_back(c);
        /* left unmatched while acquiring (the matcher holds it): a later frame that acquires may tie it back;
         * while the board is reporting the frame waits for that here */
        if (!p->time.trigger_matched && camera_matcher_holds(&c->trigger_match, (uint64_t)p->m.frame_id)) {
            p->acquiring = 1;
            if (p->trigger_deadline_ns && c->cfg.trigger_hold_ns > 0) {
                p->held = 1;
                p->hold_until_ns = p->trigger_deadline_ns - c->cfg.trigger_wait_ns + c->cfg.trigger_hold_ns;
            }
        }
    }
}

static void cam_pending_give_back(cam_t *c, cam_pending_t *p)
{
    if (c->dev.stream)
        arv_stream_push_buffer(c->dev.stream, p->buf);
    else
        g_object_unref(p->buf);
    p->buf = NULL;
}

/*
 * Frames held back while acquiring that become final together (the frames a lock was acquired on, and the frames
 * after them) leave CAM_BURST_FRAMES at a time, CAM_BURST_GAP_NS apart: a burst of full frames overflows the receivers' socket buffers (16 MB,
 * systemd/rigsync-lcm.conf: three 5 MB frames) and LCM loses the last ones.
 */
void cam_frames_release(cam_t *c, int64_t now_ns, int force)
{
    cam_frames_match(c, now_ns, force);
    /* what is over is over (the next deadline is then a future one) */
    if (now_ns >= c->release_resume_ns)
        c->release_resume_ns = 0;
    for (int i = 0; i < c->n_pending; i++)
        if (c->pending[i].held && now_ns >= c->pending[i].hold_until_ns)
            c->pending[i].held = 0;
    int k = 0, burst = 0;
    while (k < c->n_pending &&
           (force || (now_ns >= c->release_resume_ns && cam_pending_ready(c, &c->pending[k], now_ns)))) {
        cam_pending_t *p = &c->pending[k];
        if (!force && k >= CAM_BURST_FRAMES && (burst || p->acquiring)) {
            c->release_resume_ns = now_ns + CAM_BURST_GAP_NS;
            break;
        }
        burst |= p->acquiring;
        cam_pending_publish(c, p);
        cam_pending_give_back(c, p);
        k++;
    }
    if (k == 0)
        return;
    memmove(c->pending, c->pending + k, (size_t)(c->n_pending - k) * sizeof(c->pending[0]));
    c->n_pending -= k;
}

/* the trigger deadline of the first frame still undecided (its report may still come), INT64_MAX when none */
static int64_t cam_frames_report_due(const cam_t *c)
{
    for (int i = 0; i < c->n_pending; i++) {
        const cam_pending_t *p = &c->pending[i];
        if (!p->trigger_decided)
            return p->trigger_deadline_ns ? p->trigger_deadline_ns : INT64_MAX;
    }
    return INT64_MAX;
}

/*
 * The service stops: a frame in the queue that waits for its TRIGGER report keeps waiting for it until its own
 * deadline (trigger_wait at most), the reports read as they come (and those already received but not yet read
 * first), so that a frame whose report exists takes the trigger's time and not its PTP or passive one. Then the
 * frames that wait for a PTP poll get it now, and every frame goes out (one whose report did not come is
 * decided without it and counted).
 */
void cam_frames_finish(cam_t *c)
{
    int64_t now = rs_time_monotonic_ns();
    int64_t end = now + c->cfg.trigger_wait_ns;
    while (c->n_pending > 0) {
        int r;
        do
            r = lcm_handle_timeout(c->lcm, 0);
        while (r > 0 && rs_time_monotonic_ns() < end);
        now = rs_time_monotonic_ns();
        cam_frames_match(c, now, 0);
        int64_t due = cam_frames_report_due(c);
        if (r < 0 || due == INT64_MAX || now >= end)
            break;
        if (due > end)
            due = end;
        if (lcm_handle_timeout(c->lcm, (int)((due - now + 999999) / 1000000)) < 0)
            break;
    }
    if (cam_frames_wait_for_poll(c) && c->dev.camera && !g_atomic_int_get(&c->dev.control_lost))
        cam_ptp_poll(c);
    cam_frames_release(c, rs_time_monotonic_ns(), 1);
}

void cam_frames_on_poll(cam_t *c, const camera_ptp_poll_state_t *poll)
{
    for (int i = 0; i < c->n_pending; i++) {
        cam_pending_t *p = &c->pending[i];
        if (!p->polled) {
            p->poll = *poll;
            p->polled = 1;
        }
    }
    cam_frames_release(c, rs_time_monotonic_ns(), 0);
}

void cam_frames_on_trigger(cam_t *c)
{
    if (c->n_pending)
        cam_frames_release(c, rs_time_monotonic_ns(), 0);
}

int64_t cam_frames_next_deadline(const cam_t *c)
{
    int64_t t = INT64_MAX;
    for (int i = 0; i < c->n_pending; i++) {
        const cam_pending_t *p = &c->pending[i];
        if (!p->trigger_decided && p->trigger_deadline_ns && p->trigger_deadline_ns < t)
            t = p->trigger_deadline_ns;
        if (p->held && p->hold_until_ns < t)
            t = p->hold_until_ns;
    }
    if (c->n_pending && c->release_resume_ns > 0 && c->release_resume_ns < t)
        t = c->release_resume_ns;
    return t;
}

int cam_frames_wait_for_poll(const cam_t *c)
{
    for (int i = 0; i < c->n_pending; i++)
        if (!c->pending[i].polled && camera_time_needs_ptp_poll(&c->pending[i].time))
            return 1;
    return 0;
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

/* one buffer from the stream: 1 when it is kept (its frame waits in the queue), 0 when done with it */
static int cam_frame_handle(cam_t *c, ArvBuffer *buf)
{
    int64_t rt_minus_mono = rs_time_realtime_minus_monotonic_ns();
    ArvBufferStatus st = arv_buffer_get_status(buf);
    uint64_t frame_id = arv_buffer_get_frame_id(buf);
    /* 0 is never a GigE Vision block id: a buffer that failed before its leader arrived has no id */
    int64_t gap = frame_id ? camera_frame_ids_update(&c->ids, frame_id) : 0;
    if (gap > 0)
        rs_log_warn("camera %s: %lld frame(s) missing before frame id %llu", c->dev.device_id, (long long)gap,
                    (unsigned long long)frame_id);
    rs_service_counters(c->svc)->dropped = c->ids.missing;
    int64_t now = rs_time_monotonic_ns();
    c->dev.last_frame_mono_ns = now;
    if (st != ARV_BUFFER_STATUS_SUCCESS || arv_buffer_get_payload_type(buf) != ARV_BUFFER_PAYLOAD_TYPE_IMAGE) {
        /* incomplete or broken: counted and dropped, never published as if whole */
        c->count.incomplete++;
        rs_service_counters(c->svc)->errors++;
        return 0;
    }
    size_t size = 0;
    const uint8_t *data = arv_buffer_get_image_data(buf, &size);
    gint w = arv_buffer_get_image_width(buf), h = arv_buffer_get_image_height(buf);
    ArvPixelFormat pf = arv_buffer_get_image_pixel_format(buf);
    if (!data || w <= 0 || h <= 0) {
        c->count.incomplete++;
        rs_service_counters(c->svc)->errors++;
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
    /* the board is reporting triggers: this frame's report may still be on its way, it waits for it until then */
    if (c->cfg.trigger_wait_ns > 0 &&
        camera_time_trigger_expected(&c->trigger_match.triggers, c->last_trigger_rx_ns, now))
        fr.trigger_deadline_ns = now + c->cfg.trigger_wait_ns;

    m->width = w;
    m->height = h;
    m->stride = (int32_t)(size / (size_t)h);
    cam_pixel_format_name(pf, fr.pfname, sizeof(fr.pfname));
    m->pixel_format = fr.pfname;
    m->frame_id = (int64_t)frame_id;
    m->exposure_us = (float)c->dev.exposure_us;
    m->gain_db = (float)c->dev.gain_db;
    fr.buf = buf;
    /* the queue: it waits for its report or its PTP poll; any frame after one waits too, to keep the order */
    if (c->n_pending == CAM_PENDING_MAX) {
        /* full: the oldest frames get a poll now if they need one, or give up their wait */
        if (cam_frames_wait_for_poll(c))
            cam_ptp_poll(c);
        if (c->n_pending == CAM_PENDING_MAX)
            cam_frames_release(c, now, 1);
    }
    c->pending[c->n_pending] = fr;
    c->pending[c->n_pending].m.pixel_format = c->pending[c->n_pending].pfname;
    c->n_pending++;
    /* most frames are final at once and leave right here, their buffers given back by the caller */
    cam_frames_match(c, now, 0);
    cam_pending_t *last = &c->pending[c->n_pending - 1];
    if (c->n_pending == 1 && now >= c->release_resume_ns && cam_pending_ready(c, last, now)) {
        cam_pending_publish(c, last);
        last->buf = NULL;
        c->n_pending = 0;
        return 0;
    }
    cam_frames_release(c, now, 0);  /* frames before it may be final now */
    return 1;
}

void cam_frames_take(cam_t *c)
{
    uint64_t n;
    ssize_t r = read(c->dev.event_fd, &n, sizeof(n));  /* first: a buffer that comes meanwhile wakes us again */
    (void)r;
    while (c->dev.stream) {
        ArvBuffer *buf = arv_stream_try_pop_buffer(c->dev.stream);
        if (!buf)
            break;
        if (!cam_frame_handle(c, buf))
            arv_stream_push_buffer(c->dev.stream, buf);
    }
}
