/* camera_device: the Aravis side of rigsync-camera: find, configure, stream from and let go of the camera. */
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/eventfd.h>
#include <unistd.h>

/* from Aravis' threads: wakes the service's loop through the event fd */
static void cam_wake(cam_t *c)
{
    uint64_t one = 1;
    ssize_t r = write(c->dev.event_fd, &one, sizeof(one));
    (void)r;  /* EAGAIN: the counter is full, the loop is woken anyway */
}

static void on_control_lost(ArvGvDevice *dev, gpointer user)
{
    cam_t *c = user;
    (void)dev;
    g_atomic_int_set(&c->dev.control_lost, 1);
    cam_wake(c);
}

static void on_new_buffer(ArvStream *stream, gpointer user)
{
    (void)stream;
    cam_wake(user);
}

int cam_device_init(cam_t *c)
{
    c->dev.event_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    if (c->dev.event_fd < 0) {
        rs_log_error("eventfd for the camera stream: %s", strerror(errno));
        return -1;
    }
    return 0;
}

static void totals_fold(cam_totals_t *t)
{
    for (int i = 0; i < t->n; i++) {
        t->base[i] += t->now[i];
        t->now[i] = 0;
    }
}

void cam_totals_read(cam_t *c)
{
    ArvStream *s = c->dev.stream;
    cam_totals_t *t = &c->dev.totals;
    if (!s)
        return;
    guint n = arv_stream_get_n_infos(s);
    for (guint i = 0; i < n; i++) {
        if (arv_stream_get_info_type(s, i) != G_TYPE_UINT64)
            continue;
        const char *name = arv_stream_get_info_name(s, i);
        if (!name)
            continue;
        int k;
        for (k = 0; k < t->n; k++)
            if (strcmp(t->names[k], name) == 0)
                break;
        if (k == t->n) {
            if (t->n >= CAM_MAX_EXTRA)
                continue;
            snprintf(t->names[k], sizeof(t->names[k]), "%s", name);
            t->n++;
        }
        t->now[k] = (int64_t)arv_stream_get_info_uint64(s, i);
    }
}

int64_t cam_totals_get(const cam_t *c, const char *name)
{
    const cam_totals_t *t = &c->dev.totals;
    for (int k = 0; k < t->n; k++)
        if (strcmp(t->names[k], name) == 0)
            return t->base[k] + t->now[k];
    return 0;
}

void cam_device_close(cam_t *c)
{
    cam_device_t *d = &c->dev;
    /* frames waiting for a PTP poll or a report: there will be none, so they go out with what they have */
    cam_frames_release(c, rs_time_monotonic_ns(), 1);
    if (d->stream || d->camera)
        cam_totals_read(c);
    totals_fold(&d->totals);
    if (d->camera) {
        GError *err = NULL;
        if (!g_atomic_int_get(&d->control_lost))
            arv_camera_stop_acquisition(d->camera, &err);
        g_clear_error(&err);
    }
    if (d->stream) {
        arv_stream_set_emit_signals(d->stream, FALSE);
        g_signal_handlers_disconnect_by_func(d->stream, G_CALLBACK(on_new_buffer), c);
        g_clear_object(&d->stream);
    }
    g_clear_object(&d->camera);
    g_atomic_int_set(&d->control_lost, 0);
}

void cam_open_fail(cam_t *c, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    if (c->open_err && c->open_errlen)
        snprintf(c->open_err, c->open_errlen, "%s", msg);
    else
        rs_log_error("%s", msg);
}

/* a failed configuration step: says what and where; RS_OPEN_RETRY, or RS_OPEN_FATAL for a bad option */
static int cam_fail(cam_t *c, const char *what, GError *err, int fatal)
{
    cam_open_fail(c, "camera %s: %s: %s", c->dev.device_id, what, err ? err->message : "failed");
    g_clear_error(&err);
    return fatal ? RS_OPEN_FATAL : RS_OPEN_RETRY;
}

void cam_device_read_exposure_gain(cam_t *c)
{
    cam_device_t *d = &c->dev;
    GError *err = NULL;
    if (arv_camera_is_exposure_time_available(d->camera, NULL)) {
        double e = arv_camera_get_exposure_time(d->camera, &err);
        if (!err)
            d->exposure_us = e;
        g_clear_error(&err);
    }
    if (arv_camera_is_gain_available(d->camera, NULL)) {
        double g = arv_camera_get_gain(d->camera, &err);
        if (!err)
            d->gain_db = g;
        g_clear_error(&err);
    }
}

/* region, pixel format, exposure, gain, trigger or rate, packets: the --options; RS_OPEN_* */
static int cam_configure(cam_t *c)
{
    const cam_config_t *cfg = &c->cfg;
    ArvCamera *cam = c->dev.camera;
    GError *err = NULL;
    if (cfg->pixel_format) {
        arv_camera_set_pixel_format_from_string(cam, cfg->pixel_format, &err);
        if (err)
            return cam_fail(c, "--pixel-format", err, 1);
    }
    if (cfg->roi[2] > 0) {
        arv_camera_set_region(cam, cfg->roi[0], cfg->roi[1], cfg->roi[2], cfg->roi[3], &err);
    } else {
        gint sw = 0, sh = 0;
        arv_camera_get_sensor_size(cam, &sw, &sh, &err);
        if (!err && sw > 0 && sh > 0)
            arv_camera_set_region(cam, 0, 0, sw, sh, &err);
    }
    if (err)
        return cam_fail(c, "--roi (region of interest)", err, 1);

    if (cfg->exposure_auto) {
        if (arv_camera_is_exposure_auto_available(cam, NULL))
            arv_camera_set_exposure_time_auto(cam, ARV_AUTO_CONTINUOUS, &err);
        else
            rs_log_warn("camera %s has no automatic exposure; keeping its exposure time", c->dev.device_id);
        c->dev.exposure_is_auto = 1;
    } else if (cfg->exposure_us >= 0) {
        arv_camera_set_exposure_time(cam, cfg->exposure_us, &err);
    }
    if (err)
        return cam_fail(c, "--exposure-us", err, 1);
    if (!isnan(cfg->gain_db)) {
        arv_camera_set_gain(cam, cfg->gain_db, &err);
        if (err)
            return cam_fail(c, "--gain", err, 1);
    }

    if (cfg->trigger) {
        arv_camera_set_trigger(cam, cfg->trigger, &err);
        if (err)
            return cam_fail(c, "--trigger", err, 1);
    } else {
        arv_camera_clear_triggers(cam, &err);
        g_clear_error(&err);  /* cameras without trigger features are free-running already */
        if (cfg->fps > 0) {
            arv_camera_set_frame_rate(cam, cfg->fps, &err);
            if (err)
                return cam_fail(c, "--fps", err, 1);
        }
    }

    if (arv_camera_is_gv_device(cam)) {
        if (cfg->packet_size > 0)
            arv_camera_gv_set_packet_size(cam, cfg->packet_size, &err);
        else
            arv_camera_gv_auto_packet_size(cam, &err);
        if (err)
            return cam_fail(c, "packet size", err, 0);
        if (cfg->bandwidth_bytes_s > 0 && arv_camera_is_feature_available(cam, "StreamBytesPerSecond", NULL)) {
            arv_camera_set_integer(cam, "StreamBytesPerSecond", cfg->bandwidth_bytes_s, &err);
            if (err) {
                rs_log_warn("camera %s: StreamBytesPerSecond: %s", c->dev.device_id, err->message);
                g_clear_error(&err);
            }
        }
    }
    return 0;
}

int cam_device_open(cam_t *c)
{
    const cam_config_t *cfg = &c->cfg;
    cam_device_t *d = &c->dev;
    GError *err = NULL;
    arv_update_device_list();
    d->camera = arv_camera_new(cfg->camera_id, &err);
    if (!d->camera) {
        cam_open_fail(c, "camera %s not found (%s)", cfg->camera_id ? cfg->camera_id : "(first)",
                      err ? err->message : "no camera");
        g_clear_error(&err);
        return RS_OPEN_RETRY;
    }
    snprintf(d->device_id, sizeof(d->device_id), "%s", arv_camera_get_device_id(d->camera, NULL) ?: "?");

    if (arv_camera_is_gv_device(d->camera))
        g_signal_connect(arv_camera_get_device(d->camera), "control-lost", G_CALLBACK(on_control_lost), c);

    int rc = cam_configure(c);
    if (rc != RS_OPEN_OK)
        return rc;
    cam_device_read_exposure_gain(c);

    /* PTP first: turning it on may change the timestamp clock (Allied Vision: 1 GHz with PTP) */
    if (cam_ptp_setup(c) != 0)
        return RS_OPEN_FATAL;

    cam_latch_find(c);
    d->tick_hz = 1e9;
    if (arv_camera_is_gv_device(d->camera)) {
        guint64 f = arv_gv_device_get_timestamp_tick_frequency(ARV_GV_DEVICE(arv_camera_get_device(d->camera)), &err);
        g_clear_error(&err);
        if (f > 0)
            d->tick_hz = (double)f;
    }
    if (c->ptp.status_feature && d->tick_hz != 1e9)
        rs_log_warn("camera %s: timestamp ticks at %.0f Hz, not the 1 GHz of PTP cameras (scaled to ns anyway)",
                    d->device_id, d->tick_hz);

    /* the packet-socket receiver (root only) hands packets over in blocks, a few ms late: the system timestamp
     * then lags the leader's arrival by that much. The plain socket receiver stamps on arrival. */
    if (arv_camera_is_gv_device(d->camera) && !cfg->packet_socket)
        arv_camera_gv_set_stream_options(d->camera, ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
    d->stream = arv_camera_create_stream(d->camera, NULL, NULL, &err);
    if (!d->stream)
        return cam_fail(c, "stream", err, 0);
    if (ARV_IS_GV_STREAM(d->stream))
        g_object_set(d->stream, "packet-resend", ARV_GV_STREAM_PACKET_RESEND_ALWAYS, "socket-buffer",
                     ARV_GV_STREAM_SOCKET_BUFFER_AUTO, NULL);
    guint payload = arv_camera_get_payload(d->camera, &err);
    if (err)
        return cam_fail(c, "payload size", err, 0);
    for (int i = 0; i < cfg->n_buffers; i++)
        arv_stream_push_buffer(d->stream, arv_buffer_new_allocate(payload));
    /* each complete buffer is announced on the event fd (from the stream thread) */
    g_signal_connect(d->stream, "new-buffer", G_CALLBACK(on_new_buffer), c);
    arv_stream_set_emit_signals(d->stream, TRUE);

    arv_camera_start_acquisition(d->camera, &err);
    if (err)
        return cam_fail(c, "start acquisition", err, 0);

    gint x = 0, y = 0, w = 0, h = 0;
    arv_camera_get_region(d->camera, &x, &y, &w, &h, NULL);
    const char *pf = arv_camera_get_pixel_format_as_string(d->camera, NULL);
    if (!d->ever_opened) {  /* when it comes back, the core says so */
        rs_log_info("camera %s: %dx%d+%d+%d %s, %s, exposure %.0f us, gain %.1f dB, payload %u B, %d buffers",
                    d->device_id, w, h, x, y, pf ? pf : "?",
                    cfg->trigger ? cfg->trigger : (cfg->fps > 0 ? "free-running" : "camera's own rate"),
                    d->exposure_us, d->gain_db, payload, cfg->n_buffers);
    }
    d->ever_opened = 1;
    /* a camera that comes back may have restarted its clock and its frame ids */
    rs_clock_reset(c->clock);
    camera_matcher_unlock(&c->trigger_match);
    camera_frame_ids_reset(&c->ids);
    d->last_frame_mono_ns = rs_time_monotonic_ns();
    /* the PTP state at connect: no frame can wait for this poll yet */
    cam_ptp_poll(c);
    c->ptp.next_poll_ns = rs_time_monotonic_ns() + c->cfg.ptp_poll_ns;
    return RS_OPEN_OK;
}

int cam_device_lost(cam_t *c, int64_t now_ns, char *why, size_t len)
{
    cam_device_t *d = &c->dev;
    int lost = g_atomic_int_get(&d->control_lost);
    int silent = now_ns - d->last_frame_mono_ns > CAM_SILENT_NS && !c->cfg.trigger;
    if (!lost && !silent)
        return 0;
    if (!lost) {
        /* no frames for 3 s while free-running: is the camera still there? */
        GError *err = NULL;
        guint32 version = 0;  /* bootstrap register 0 (GigE Vision version): never cached */
        arv_device_read_register(arv_camera_get_device(d->camera), 0x0000, &version, &err);
        if (!err) {
            d->last_frame_mono_ns = now_ns;
            rs_log_warn("camera %s: no frames for 3 s but it answers; waiting", d->device_id);
            return 0;
        }
        g_clear_error(&err);
    }
    snprintf(why, len, "camera %s vanished (%s)", d->device_id, lost ? "control lost" : "no frames, no answer");
    return 1;
}
