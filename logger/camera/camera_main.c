/* rigsync-camera: GigE Vision camera (Aravis 0.8) -> image_t on CAMERA, health_t on HEALTH; reconnects by itself. */
/*
 * Not a byte-stream sensor, so this service has its own main loop (the
 * core's rs_service drives serial/UDP/TCP drivers) but uses the same core
 * pieces: rs_log, rs_time, rs_clock (passive sync), rs_timebase (PPS).
 *
 * Times of a frame (image_t.header):
 *   t_host_ns  the buffer's system timestamp (Aravis stamps CLOCK_REALTIME when
 *              the frame's first packet arrives), converted to CLOCK_MONOTONIC
 *              with a paired REALTIME/MONOTONIC reading taken when the buffer
 *              is popped (rs_time_realtime_minus_monotonic_ns).
 *   t_dev      the camera timestamp from the GVSP leader, in ns of the camera
 *              clock (Aravis scales ticks by GevTimestampTickFrequency: 1 tick
 *              = 1 ns on the 1 GHz models); latched at the start of exposure.
 *   t_ns       MIDDLE of exposure on the rig time base, from, in this order:
 *              1. the sync board's trigger time of this frame (TRIGGER, matched
 *                 to the frame by time; the frame gets its trigger_seq),
 *              2. PTP: while the camera is an IEEE 1588 slave of a master on the
 *                 rig time base (ptp4l on the host, its clock disciplined by the
 *                 PPS: README.md here), its timestamp is on the master's
 *                 timescale, TAI: t_ns = t_dev - (315964800 + 19) s + exposure / 2
 *                 (GPS = TAI - 19 s, from the GPS epoch; --ptp-timescale gps for
 *                 a master whose ARB timescale is GPS time already), sync LOCKED.
 *                 The PTP status is polled off the frame path (PtpDataSetLatch +
 *                 PtpStatus + PtpOffsetFromMaster, or the older GevIEEE1588*
 *                 names; --ptp-poll-ms). A frame takes its PTP time only when
 *                 the camera read Slave at every poll from before its exposure
 *                 up to the first poll after its arrival: such frames wait for
 *                 that poll (taken right after it, polls >= 20 ms apart); any other frame, e.g.
 *                 while the master is lost, is stamped by 3 and says so
 *                 (image_t.time_source), never with a PTP time it may not have,
 *              3. passive sync of the camera clock to the host, then host -> GPS
 *                 by rs_timebase. Where the camera can latch its counter
 *                 (GevTimestampControlLatch + GevTimestampValue, or SFNC
 *                 TimestampLatch + TimestampLatchValue), rs_clock is fed four
 *                 times a second with (latched ticks, middle of the host times around
 *                 the latch command): no exposure or transfer delay enters.
 *                 The quickest pair of each second also goes into HEALTH (extras
 *                 timestamp_latch_t_dev_ns/_host_ns/_rtt_ns), for the export's
 *                 offline re-fit (tools/rigsync/export/camfit.py).
 *                 Otherwise it is fed from the frames: the leader cannot leave
 *                 the camera before the exposure has ended, so the pair
 *                 (t_dev + exposure, t_host) lies on or above the lower envelope
 *                 (the camera's fixed delay from exposure end to leader stays in).
 */
#include "camera_frames.h"

#include "rs_app.h"
#include "rs_clock.h"
#include "rs_log.h"
#include "rs_time.h"
#include "rs_timebase.h"

#include "rigsync_health_t.h"
#include "rigsync_image_t.h"
#include "rigsync_pps_t.h"
#include "rigsync_trigger_t.h"

#include <arv.h>
#include <lcm/lcm.h>
#include <png.h>

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


#ifndef RIGSYNC_VERSION
#define RIGSYNC_VERSION "0.0.0"
#endif

#define CAM_DEFAULT_LCM "udpm://239.255.76.67:7667?ttl=0"
#define CAM_MAX_EXTRA 32

typedef struct cam_config {
    const char *camera_id;     /* NULL: first camera found */
    const char *pixel_format;  /* NULL: leave as is */
    int roi[4];                /* x, y, w, h; w == 0: full sensor */
    double exposure_us;        /* < 0: leave; NAN with exposure_auto */
    int exposure_auto;
    double gain_db;            /* NAN: leave */
    double fps;                /* > 0 free-running at this rate */
    const char *trigger;       /* e.g. Line1 */
    int encoding;              /* RIGSYNC_IMAGE_T_ENCODING_RAW / _PNG */
    int png_level;             /* zlib level for PNG */
    const char *lcm_url;
    const char *channel;
    int packet_size;           /* 0: negotiate */
    int64_t bandwidth_bytes_s; /* StreamBytesPerSecond where the camera has it; 0: leave */
    int n_buffers;
    int64_t trigger_tolerance_ns;
    int64_t trigger_wait_ns;   /* how long a frame waits for its trigger report */
    int packet_socket;         /* use Aravis' packet-socket receiver (less CPU, later system timestamps) */
    int ptp_mode;              /* CAM_PTP_OFF, _AUTO, _REQUIRE */
    int ptp_timescale;         /* CAMERA_PTP_TAI (PTP's own) or CAMERA_PTP_GPS (a master on an ARB GPS timescale) */
    int64_t ptp_poll_ns;       /* period of the PTP status poll */
    int64_t ptp_guard_ns;      /* a frame's exposure must start this long after the first Slave reading */
} cam_config_t;

enum { CAM_PTP_OFF = 0, CAM_PTP_AUTO = 1, CAM_PTP_REQUIRE = 2 };
#define CAM_PENDING_MAX 8
#define CAM_PTP_MIN_POLL_NS 20000000LL  /* a waiting frame gets a poll right away, but polls are 20 ms apart at least */
#define CAM_PTP_SIGMA_FLOOR_NS 500.0  /* stated 1-sigma of a PTP time at least (the master's own PPS discipline) */

/* a frame waiting for the PTP status poll that follows its arrival (it holds its Aravis buffer) */
typedef struct cam_pending {
    ArvBuffer *buf;
    rigsync_image_t m;         /* complete but for seq; times from the trigger or the passive sync */
    int w, h;
    ArvPixelFormat pf;
    char pfname[32];
    int ptp_candidate;         /* 0: m's times are final (trigger, or no PTP slave when it arrived) */
    int64_t t_ptp_ns;          /* middle of exposure from the camera's PTP timestamp, GPS ns */
    int64_t t_host_ns;         /* arrival of its first packet, host CLOCK_MONOTONIC */
    int64_t exposure_ns;
} cam_pending_t;

typedef struct cam_totals {
    /* stream counters of earlier connections (Aravis' restart with each stream) */
    char names[CAM_MAX_EXTRA][40];
    int64_t base[CAM_MAX_EXTRA];
    int64_t now[CAM_MAX_EXTRA];
    int n;
} cam_totals_t;

typedef struct cam {
    cam_config_t cfg;
    lcm_t *lcm;
    ArvCamera *camera;
    ArvStream *stream;
    volatile gint control_lost;
    char device_id[128];
    int ever_opened;
    int64_t last_frame_mono_ns;
    double exposure_us;
    double gain_db;
    int exposure_is_auto;
    const char *latch_cmd;     /* timestamp latch command feature, NULL when the camera has none */
    const char *latch_value;
    double tick_hz;            /* camera timestamp ticks per second */
    int64_t next_latch_ns;
    int64_t latches;
    int64_t latch_errors;
    int64_t latch_rejected;    /* latches dropped for a slow round trip */
    int latched_since_open;    /* the clock model holds a latch of this connection */
    int64_t min_latch_rtt_ns;
    int64_t latch_pair_dev_ns;   /* the accepted latch with the shortest round trip since the last HEALTH, */
    int64_t latch_pair_host_ns;  /* logged in HEALTH (timestamp_latch_*) for the offline re-fit of the clock */
    int64_t latch_pair_rtt_ns;   /* 0: none since the last HEALTH */
    rs_clock_t *clock;
    rs_timebase_t *timebase;
    camera_frame_ids_t ids;
    camera_triggers_t triggers;
    camera_trigger_lock_t trigger_lock;  /* the passive-sync frames' bias against the board's reports */
    int64_t seq;
    int64_t health_seq;
    /* counters */
    int64_t published;
    int64_t incomplete;        /* buffers that arrived with a status other than SUCCESS: dropped */
    int64_t reconnects;
    int64_t publish_errors;
    int64_t png_ns_total;      /* CPU time spent encoding PNG, ns */
    int64_t bytes_published;
    int64_t trigger_matched;   /* frames timed by the sync board's trigger report */
    int64_t trigger_unmatched; /* frames that found none while triggers were coming */
    int64_t last_trigger_rx_ns;
    cam_totals_t totals;
    uint8_t *png_buf;
    size_t png_cap;
    uint16_t *unpack_buf;
    size_t unpack_cap;
    /* PTP (IEEE 1588): feature names on this camera, NULL where it has none */
    const char *ptp_status_feature;
    const char *ptp_latch_feature;
    const char *ptp_offset_feature;
    int ptp_slave;             /* the last poll read Slave */
    int64_t ptp_slave_since_ns;/* host time of the first Slave reading of the current run, 0: not a slave */
    int64_t ptp_next_poll_ns;
    int64_t ptp_last_poll_ns;  /* host time the last poll started */
    int64_t ptp_offset_ns;     /* last PtpOffsetFromMaster, ns */
    int ptp_offset_valid;
    char ptp_status[32];       /* last status read, "" before any */
    int64_t ptp_frames;        /* frames stamped with their PTP time */
    int64_t ptp_fallback_frames; /* frames stamped by passive sync while PTP is on but the camera no slave */
    int64_t ptp_losses;        /* Slave -> not Slave transitions */
    int64_t ptp_poll_errors;
    cam_pending_t pending[CAM_PENDING_MAX];
    int n_pending;
    char status[200];
} cam_t;

/* ---- LCM inputs: PPS edges (time base) and the sync board's triggers ---- */

static void on_pps(const lcm_recv_buf_t *rbuf, const char *channel, const rigsync_pps_t *msg, void *user)
{
    cam_t *c = user;
    (void)rbuf;
    (void)channel;
    rs_timebase_add_edge(c->timebase, msg->edge_host_ns, msg->gps_s);
}

static void on_trigger(const lcm_recv_buf_t *rbuf, const char *channel, const rigsync_trigger_t *msg, void *user)
{
    cam_t *c = user;
    (void)rbuf;
    (void)channel;
    camera_trigger_t t = {.trigger_seq = msg->trigger_seq, .t_ns = msg->header.t_ns, .sync = msg->header.sync,
                          .t_sigma_ns = msg->header.t_sigma_ns};
    camera_triggers_add(&c->triggers, &t);
    c->last_trigger_rx_ns = rs_time_monotonic_ns();
}

/* ---- the camera ---- */

static void on_control_lost(ArvGvDevice *dev, gpointer user)
{
    cam_t *c = user;
    (void)dev;
    g_atomic_int_set(&c->control_lost, 1);
}

static void totals_fold(cam_t *c)
{
    for (int i = 0; i < c->totals.n; i++) {
        c->totals.base[i] += c->totals.now[i];
        c->totals.now[i] = 0;
    }
}

static void totals_read(cam_t *c)
{
    if (!c->stream)
        return;
    guint n = arv_stream_get_n_infos(c->stream);
    for (guint i = 0; i < n; i++) {
        if (arv_stream_get_info_type(c->stream, i) != G_TYPE_UINT64)
            continue;
        const char *name = arv_stream_get_info_name(c->stream, i);
        if (!name)
            continue;
        int k;
        for (k = 0; k < c->totals.n; k++)
            if (strcmp(c->totals.names[k], name) == 0)
                break;
        if (k == c->totals.n) {
            if (c->totals.n >= CAM_MAX_EXTRA)
                continue;
            snprintf(c->totals.names[k], sizeof(c->totals.names[k]), "%s", name);
            c->totals.n++;
        }
        c->totals.now[k] = (int64_t)arv_stream_get_info_uint64(c->stream, i);
    }
}

static int64_t totals_get(const cam_t *c, const char *name)
{
    for (int k = 0; k < c->totals.n; k++)
        if (strcmp(c->totals.names[k], name) == 0)
            return c->totals.base[k] + c->totals.now[k];
    return 0;
}

static void cam_pending_resolve(cam_t *c, int slave_now);

static void cam_close(cam_t *c)
{
    /* frames waiting for a PTP poll: there will be none, so they go out with their passive-sync times */
    cam_pending_resolve(c, 0);
    if (c->stream || c->camera)
        totals_read(c);
    totals_fold(c);
    if (c->camera) {
        GError *err = NULL;
        if (!g_atomic_int_get(&c->control_lost))
            arv_camera_stop_acquisition(c->camera, &err);
        g_clear_error(&err);
    }
    if (c->stream) {
        arv_stream_set_emit_signals(c->stream, FALSE);
        g_clear_object(&c->stream);
    }
    g_clear_object(&c->camera);
    g_atomic_int_set(&c->control_lost, 0);
}

/* a failed configuration step: says what and where, returns -1 */
static int cam_fail(cam_t *c, const char *what, GError *err)
{
    rs_log_error("camera %s: %s: %s", c->device_id, what, err ? err->message : "failed");
    g_clear_error(&err);
    return -1;
}

static void cam_read_exposure_gain(cam_t *c)
{
    GError *err = NULL;
    if (arv_camera_is_exposure_time_available(c->camera, NULL)) {
        double e = arv_camera_get_exposure_time(c->camera, &err);
        if (!err)
            c->exposure_us = e;
        g_clear_error(&err);
    }
    if (arv_camera_is_gain_available(c->camera, NULL)) {
        double g = arv_camera_get_gain(c->camera, &err);
        if (!err)
            c->gain_db = g;
        g_clear_error(&err);
    }
}

/* ---- PTP (IEEE 1588) ---- */

static const char *cam_first_feature(cam_t *c, const char *const *names, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (arv_camera_is_feature_available(c->camera, names[i], NULL))
            return names[i];
    return NULL;
}

/*
 * Finds the camera's PTP features (names differ between models, as in Aravis' camera layer: SFNC PtpEnable,
 * PtpStatus, PtpDataSetLatch, PtpOffsetFromMaster; GigE Vision 1.2 / older Basler GevIEEE1588,
 * GevIEEE1588Status, GevIEEE1588DataSetLatch, GevIEEE1588OffsetFromMaster; Allied Vision PtpMode
 * Off/Slave/Master/Auto with PtpStatus) and turns PTP on as a slave. 0 ok (with or without PTP), -2 when
 * --ptp require cannot be met.
 */
static int cam_ptp_setup(cam_t *c)
{
    static const char *const status_names[] = {"PtpStatus", "GevIEEE1588Status"};
    static const char *const latch_names[] = {"PtpDataSetLatch", "GevIEEE1588DataSetLatch"};
    static const char *const offset_names[] = {"PtpOffsetFromMaster", "GevIEEE1588OffsetFromMaster"};
    c->ptp_status_feature = c->ptp_latch_feature = c->ptp_offset_feature = NULL;
    c->ptp_slave = 0;
    c->ptp_slave_since_ns = 0;
    c->ptp_offset_valid = 0;
    c->ptp_status[0] = 0;
    c->ptp_next_poll_ns = 0;
    if (c->cfg.ptp_mode == CAM_PTP_OFF)
        return 0;
    const char *status = cam_first_feature(c, status_names, 2);
    if (!status) {
        if (c->cfg.ptp_mode == CAM_PTP_REQUIRE) {
            rs_log_error("camera %s: --ptp require: the camera has no PTP features (PtpStatus, GevIEEE1588Status)",
                         c->device_id);
            return -2;
        }
        rs_log_info("camera %s has no PTP features: frames are timed by passive sync", c->device_id);
        return 0;
    }
    GError *err = NULL;
    const char *how = NULL;
    if (arv_camera_is_feature_available(c->camera, "PtpMode", NULL)) {
        /* Allied Vision: slave only, the camera must never become the rig's master */
        arv_camera_set_string(c->camera, "PtpMode", "Slave", &err);
        how = "PtpMode=Slave";
    } else if (arv_camera_is_feature_available(c->camera, "PtpEnable", NULL)) {
        arv_camera_set_boolean(c->camera, "PtpEnable", TRUE, &err);
        how = "PtpEnable=true";
    } else if (arv_camera_is_feature_available(c->camera, "GevIEEE1588", NULL)) {
        arv_camera_set_boolean(c->camera, "GevIEEE1588", TRUE, &err);
        how = "GevIEEE1588=true";
    }
    if (err || !how) {
        const char *why = err ? err->message : "no PtpMode, PtpEnable or GevIEEE1588 feature";
        if (c->cfg.ptp_mode == CAM_PTP_REQUIRE) {
            rs_log_error("camera %s: --ptp require: cannot turn PTP on: %s", c->device_id, why);
            g_clear_error(&err);
            return -2;
        }
        rs_log_warn("camera %s: cannot turn PTP on (%s); using it if the camera is a slave anyway", c->device_id, why);
        g_clear_error(&err);
    }
    c->ptp_status_feature = status;
    c->ptp_latch_feature = cam_first_feature(c, latch_names, 2);
    c->ptp_offset_feature = cam_first_feature(c, offset_names, 2);
    rs_log_info("camera %s: PTP on (%s), status from %s%s%s, polled every %lld ms; frames take the PTP time (%s -> GPS)"
                " while it is a slave", c->device_id, how ? how : "as the camera was", status,
                c->ptp_latch_feature ? " after " : "", c->ptp_latch_feature ? c->ptp_latch_feature : "",
                (long long)(c->cfg.ptp_poll_ns / 1000000), c->cfg.ptp_timescale == CAMERA_PTP_GPS ? "GPS" : "TAI");
    return 0;
}

/*
 * Reads the PTP status (and offset from master) now, off the frame path. Every frame waiting for this poll
 * arrived before it started: it is resolved to PTP or passive time here.
 */
static void cam_ptp_poll(cam_t *c)
{
    if (!c->camera || !c->ptp_status_feature)
        return;
    GError *err = NULL;
    c->ptp_last_poll_ns = rs_time_monotonic_ns();
    if (c->ptp_latch_feature)  /* SFNC: status and offset are read from the data set latched by this command */
        arv_camera_execute_command(c->camera, c->ptp_latch_feature, &err);
    const char *st = err ? NULL : arv_camera_get_string(c->camera, c->ptp_status_feature, &err);
    int slave = !err && camera_ptp_status_is_slave(st);
    if (!err)
        snprintf(c->ptp_status, sizeof(c->ptp_status), "%s", st ? st : "?");
    int64_t t_read = rs_time_monotonic_ns();
    if (err) {
        if (c->ptp_poll_errors++ == 0 || c->ptp_slave)
            rs_log_warn("camera %s: reading %s: %s (counted as no PTP slave)", c->device_id, c->ptp_status_feature,
                        err->message);
        snprintf(c->ptp_status, sizeof(c->ptp_status), "unreadable");
        g_clear_error(&err);
    } else if (c->ptp_offset_feature) {
        gint64 off = arv_camera_get_integer(c->camera, c->ptp_offset_feature, &err);
        c->ptp_offset_valid = !err;
        if (!err)
            c->ptp_offset_ns = off;
        g_clear_error(&err);
    }
    if (slave && !c->ptp_slave) {
        c->ptp_slave_since_ns = t_read;
        if (c->ptp_next_poll_ns != 0) {
            /* (re)locking may have stepped the camera clock onto the master's time: the passive sync, which
             * the frames fall back to, starts over (from the next latch, or from the frames until then) */
            rs_clock_reset(c->clock);
            camera_trigger_lock_reset(&c->trigger_lock);
            c->latched_since_open = 0;
        }
        if (c->ptp_offset_valid)
            rs_log_info("camera %s: PTP slave (offset from master %lld ns): frames take the camera's PTP time",
                        c->device_id, (long long)c->ptp_offset_ns);
        else
            rs_log_info("camera %s: PTP slave: frames take the camera's PTP time", c->device_id);
    } else if (!slave && c->ptp_slave) {
        c->ptp_losses++;
        c->ptp_slave_since_ns = 0;
        rs_log_warn("camera %s: no longer a PTP slave (%s %s): frames fall back to passive sync until it is again",
                    c->device_id, c->ptp_status_feature, c->ptp_status);
    } else if (!slave && c->ptp_next_poll_ns == 0) {  /* the poll at connect */
        rs_log_info("camera %s: PTP status %s, not a slave (yet): frames are timed by passive sync", c->device_id,
                    c->ptp_status);
    }
    if (!slave)
        c->ptp_slave_since_ns = 0;
    c->ptp_slave = slave;
    cam_pending_resolve(c, slave);
}

/* opens and configures the camera; returns 0 when streaming, -1 (retry later), -2 (configuration error: give up) */
static int cam_open(cam_t *c, int quiet)
{
    const cam_config_t *cfg = &c->cfg;
    GError *err = NULL;
    arv_update_device_list();
    c->camera = arv_camera_new(cfg->camera_id, &err);
    if (!c->camera) {
        if (!quiet)
            rs_log_warn("camera %s not found (%s); retrying every 1 s", cfg->camera_id ? cfg->camera_id : "(first)",
                        err ? err->message : "no camera");
        g_clear_error(&err);
        return -1;
    }
    snprintf(c->device_id, sizeof(c->device_id), "%s", arv_camera_get_device_id(c->camera, NULL) ?: "?");

    if (arv_camera_is_gv_device(c->camera))
        g_signal_connect(arv_camera_get_device(c->camera), "control-lost", G_CALLBACK(on_control_lost), c);

    if (cfg->pixel_format) {
        arv_camera_set_pixel_format_from_string(c->camera, cfg->pixel_format, &err);
        if (err)
            return cam_fail(c, "--pixel-format", err) * 2;
    }
    if (cfg->roi[2] > 0) {
        arv_camera_set_region(c->camera, cfg->roi[0], cfg->roi[1], cfg->roi[2], cfg->roi[3], &err);
    } else {
        gint sw = 0, sh = 0;
        arv_camera_get_sensor_size(c->camera, &sw, &sh, &err);
        if (!err && sw > 0 && sh > 0)
            arv_camera_set_region(c->camera, 0, 0, sw, sh, &err);
    }
    if (err)
        return cam_fail(c, "--roi (region of interest)", err) * 2;

    if (cfg->exposure_auto) {
        if (arv_camera_is_exposure_auto_available(c->camera, NULL))
            arv_camera_set_exposure_time_auto(c->camera, ARV_AUTO_CONTINUOUS, &err);
        else
            rs_log_warn("camera %s has no automatic exposure; keeping its exposure time", c->device_id);
        c->exposure_is_auto = 1;
    } else if (cfg->exposure_us >= 0) {
        arv_camera_set_exposure_time(c->camera, cfg->exposure_us, &err);
    }
    if (err)
        return cam_fail(c, "--exposure-us", err) * 2;
    if (!isnan(cfg->gain_db)) {
        arv_camera_set_gain(c->camera, cfg->gain_db, &err);
        if (err)
            return cam_fail(c, "--gain", err) * 2;
    }

    if (cfg->trigger) {
        arv_camera_set_trigger(c->camera, cfg->trigger, &err);
        if (err)
            return cam_fail(c, "--trigger", err) * 2;
    } else {
        arv_camera_clear_triggers(c->camera, &err);
        g_clear_error(&err);  /* cameras without trigger features are free-running already */
        if (cfg->fps > 0) {
            arv_camera_set_frame_rate(c->camera, cfg->fps, &err);
            if (err)
                return cam_fail(c, "--fps", err) * 2;
        }
    }

    if (arv_camera_is_gv_device(c->camera)) {
        if (cfg->packet_size > 0)
            arv_camera_gv_set_packet_size(c->camera, cfg->packet_size, &err);
        else
            arv_camera_gv_auto_packet_size(c->camera, &err);
        if (err)
            return cam_fail(c, "packet size", err);
        if (cfg->bandwidth_bytes_s > 0 && arv_camera_is_feature_available(c->camera, "StreamBytesPerSecond", NULL)) {
            arv_camera_set_integer(c->camera, "StreamBytesPerSecond", cfg->bandwidth_bytes_s, &err);
            if (err) {
                rs_log_warn("camera %s: StreamBytesPerSecond: %s", c->device_id, err->message);
                g_clear_error(&err);
            }
        }
    }
    cam_read_exposure_gain(c);

    /* PTP first: turning it on may change the timestamp clock (Allied Vision: 1 GHz with PTP) */
    if (cam_ptp_setup(c) != 0)
        return -2;

    /* can the camera latch its timestamp counter for us? (feature names differ between models) */
    static const char *latch_names[][2] = {{"GevTimestampControlLatch", "GevTimestampValue"},
                                           {"TimestampLatch", "TimestampLatchValue"}};
    c->latch_cmd = c->latch_value = NULL;
    for (size_t i = 0; i < sizeof(latch_names) / sizeof(latch_names[0]); i++)
        if (arv_camera_is_feature_available(c->camera, latch_names[i][0], NULL) &&
            arv_camera_is_feature_available(c->camera, latch_names[i][1], NULL)) {
            c->latch_cmd = latch_names[i][0];
            c->latch_value = latch_names[i][1];
            break;
        }
    c->tick_hz = 1e9;
    if (arv_camera_is_gv_device(c->camera)) {
        guint64 f = arv_gv_device_get_timestamp_tick_frequency(ARV_GV_DEVICE(arv_camera_get_device(c->camera)), &err);
        g_clear_error(&err);
        if (f > 0)
            c->tick_hz = (double)f;
    }
    if (c->ptp_status_feature && c->tick_hz != 1e9)
        rs_log_warn("camera %s: timestamp ticks at %.0f Hz, not the 1 GHz of PTP cameras (scaled to ns anyway)",
                    c->device_id, c->tick_hz);
    c->next_latch_ns = 0;
    c->min_latch_rtt_ns = 0;
    c->latched_since_open = 0;
    c->latch_pair_rtt_ns = 0;

    /* the packet-socket receiver (root only) hands packets over in blocks, a few ms late: the system timestamp
     * then lags the leader's arrival by that much. The plain socket receiver stamps on arrival. */
    if (arv_camera_is_gv_device(c->camera) && !cfg->packet_socket)
        arv_camera_gv_set_stream_options(c->camera, ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
    c->stream = arv_camera_create_stream(c->camera, NULL, NULL, &err);
    if (!c->stream)
        return cam_fail(c, "stream", err);
    if (ARV_IS_GV_STREAM(c->stream))
        g_object_set(c->stream, "packet-resend", ARV_GV_STREAM_PACKET_RESEND_ALWAYS, "socket-buffer",
                     ARV_GV_STREAM_SOCKET_BUFFER_AUTO, NULL);
    guint payload = arv_camera_get_payload(c->camera, &err);
    if (err)
        return cam_fail(c, "payload size", err);
    for (int i = 0; i < cfg->n_buffers; i++)
        arv_stream_push_buffer(c->stream, arv_buffer_new_allocate(payload));

    arv_camera_start_acquisition(c->camera, &err);
    if (err)
        return cam_fail(c, "start acquisition", err);

    gint x = 0, y = 0, w = 0, h = 0;
    arv_camera_get_region(c->camera, &x, &y, &w, &h, NULL);
    const char *pf = arv_camera_get_pixel_format_as_string(c->camera, NULL);
    if (c->ever_opened) {
        c->reconnects++;
        rs_log_info("camera %s is back (reconnect %lld)", c->device_id, (long long)c->reconnects);
    } else {
        rs_log_info("camera %s: %dx%d+%d+%d %s, %s, exposure %.0f us, gain %.1f dB, payload %u B, %d buffers",
                    c->device_id, w, h, x, y, pf ? pf : "?",
                    cfg->trigger ? cfg->trigger : (cfg->fps > 0 ? "free-running" : "camera's own rate"),
                    c->exposure_us, c->gain_db, payload, cfg->n_buffers);
    }
    c->ever_opened = 1;
    /* a camera that comes back may have restarted its clock and its frame ids */
    rs_clock_reset(c->clock);
    camera_trigger_lock_reset(&c->trigger_lock);
    camera_frame_ids_reset(&c->ids);
    c->last_frame_mono_ns = rs_time_monotonic_ns();
    /* the PTP state at connect: no frame can wait for this poll yet */
    cam_ptp_poll(c);
    c->ptp_next_poll_ns = rs_time_monotonic_ns() + c->cfg.ptp_poll_ns;
    return 0;
}

/* ---- PNG (lossless) ---- */

typedef struct png_sink {
    uint8_t *buf;
    size_t len, cap;
    int oom;
} png_sink_t;

static void png_sink_write(png_structp png, png_bytep data, png_size_t len)
{
    png_sink_t *s = png_get_io_ptr(png);
    if (s->oom)
        return;
    if (s->len + len > s->cap) {
        size_t cap = s->cap ? s->cap * 2 : 1 << 20;
        while (cap < s->len + len)
            cap *= 2;
        uint8_t *nb = realloc(s->buf, cap);
        if (!nb) {
            s->oom = 1;
            return;
        }
        s->buf = nb;
        s->cap = cap;
    }
    memcpy(s->buf + s->len, data, len);
    s->len += len;
}

static void png_sink_flush(png_structp png) { (void)png; }

/* libpng writes w x h grey rows (bits 8 or 16, big-endian samples) into the sink; 0 ok (own frame for setjmp) */
static int png_write_gray(png_sink_t *sink, const uint8_t *rows, int w, int h, int bits, int level)
{
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!info) {
        png_destroy_write_struct(&png, NULL);
        return -1;
    }
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        return -1;
    }
    png_set_write_fn(png, sink, png_sink_write, png_sink_flush);
    png_set_compression_level(png, level);
    png_set_filter(png, 0, PNG_FILTER_SUB);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, bits, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    size_t row_bytes = (size_t)w * (size_t)(bits / 8);
    for (int y = 0; y < h; y++)
        png_write_row(png, (png_const_bytep)(rows + (size_t)y * row_bytes));
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    return 0;
}

/* encodes the raw frame as a grey PNG (8 bits for Mono8, 16 bits for Mono10/12/16 and Mono12Packed); 0 ok */
static int cam_encode_png(cam_t *c, const uint8_t *data, size_t size, int w, int h, ArvPixelFormat pf, uint8_t **out,
                          size_t *out_len)
{
    int bits = 8;
    size_t npix = (size_t)w * (size_t)h;
    const uint8_t *rows8 = data;
    if (pf == ARV_PIXEL_FORMAT_MONO_8) {
        if (size < npix)
            return -1;
    } else if (pf == ARV_PIXEL_FORMAT_MONO_10 || pf == ARV_PIXEL_FORMAT_MONO_12 || pf == ARV_PIXEL_FORMAT_MONO_16 ||
               pf == ARV_PIXEL_FORMAT_MONO_12_PACKED) {
        bits = 16;
        if (c->unpack_cap < npix) {
            free(c->unpack_buf);
            c->unpack_buf = malloc(npix * 2);
            c->unpack_cap = c->unpack_buf ? npix : 0;
            if (!c->unpack_buf)
                return -1;
        }
        if (pf == ARV_PIXEL_FORMAT_MONO_12_PACKED) {
            if (camera_unpack_mono12packed(data, size, c->unpack_buf, npix) != npix)
                return -1;
        } else {
            if (size < npix * 2)
                return -1;
            memcpy(c->unpack_buf, data, npix * 2);
        }
        for (size_t i = 0; i < npix; i++)  /* PNG samples are big-endian */
            c->unpack_buf[i] = (uint16_t)((c->unpack_buf[i] >> 8) | (c->unpack_buf[i] << 8));
        rows8 = (const uint8_t *)c->unpack_buf;
    } else {
        return -1;
    }
    png_sink_t sink = {.buf = c->png_buf, .cap = c->png_cap};
    int rc = png_write_gray(&sink, rows8, w, h, bits, c->cfg.png_level);
    c->png_buf = sink.buf;
    c->png_cap = sink.cap;
    if (rc != 0 || sink.oom)
        return -1;
    *out = sink.buf;
    *out_len = sink.len;
    return 0;
}

/* ---- frames ---- */

static int64_t cpu_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/*
 * Latches the camera's counter and feeds (ticks in ns, host time of the latch) to the passive sync. The camera
 * latches somewhere between sending the command and its acknowledgement: the middle of the two is the host
 * time, and of two tries the one with the shorter round trip is kept (a slow acknowledgement only blurs).
 */
static void cam_latch(cam_t *c)
{
    int64_t best_rtt = INT64_MAX, best_host = 0, best_dev = 0;
    for (int attempt = 0; attempt < 2; attempt++) {
        GError *err = NULL;
        int64_t t0 = rs_time_monotonic_ns();
        arv_camera_execute_command(c->camera, c->latch_cmd, &err);
        int64_t t1 = rs_time_monotonic_ns();
        gint64 ticks = err ? 0 : arv_camera_get_integer(c->camera, c->latch_value, &err);
        if (err) {
            if (c->latch_errors++ == 0)
                rs_log_warn("camera %s: %s/%s: %s", c->device_id, c->latch_cmd, c->latch_value, err->message);
            g_clear_error(&err);
            return;
        }
        if (t1 - t0 < best_rtt) {
            best_rtt = t1 - t0;
            best_host = t0 + (t1 - t0) / 2;
            best_dev = (int64_t)llround((double)ticks * (1e9 / c->tick_hz));
        }
    }
    /* a round trip far above the best seen says the host was busy: the pair would only blur the fit */
    if (c->min_latch_rtt_ns == 0 || best_rtt < c->min_latch_rtt_ns)
        c->min_latch_rtt_ns = best_rtt;
    if (best_rtt > 4 * c->min_latch_rtt_ns + 200000) {
        c->latch_rejected++;
        return;
    }
    rs_clock_update(c->clock, best_dev, best_host);
    c->latches++;
    if (c->latch_pair_rtt_ns == 0 || best_rtt < c->latch_pair_rtt_ns) {
        c->latch_pair_dev_ns = best_dev;
        c->latch_pair_host_ns = best_host;
        c->latch_pair_rtt_ns = best_rtt > 0 ? best_rtt : 1;
    }
    c->latched_since_open = 1;
}

/* PNG-encodes where asked, publishes and counts one frame; m gets its seq here (frames go out in order) */
static void cam_publish_frame(cam_t *c, rigsync_image_t *m, const uint8_t *data, size_t size, int w, int h,
                              ArvPixelFormat pf)
{
    m->header.seq = c->seq++;
    m->encoding = RIGSYNC_IMAGE_T_ENCODING_RAW;
    m->size = (int32_t)size;
    m->data = (uint8_t *)data;
    if (c->cfg.encoding == RIGSYNC_IMAGE_T_ENCODING_PNG) {
        uint8_t *png = NULL;
        size_t png_len = 0;
        int64_t t0 = cpu_ns();
        if (cam_encode_png(c, data, size, w, h, pf, &png, &png_len) == 0) {
            m->encoding = RIGSYNC_IMAGE_T_ENCODING_PNG;
            m->size = (int32_t)png_len;
            m->data = png;
        } else {
            rs_log_warn("camera %s: cannot PNG-encode %s; publishing raw", c->device_id, m->pixel_format);
        }
        c->png_ns_total += cpu_ns() - t0;
    }
    if (m->time_source == RIGSYNC_IMAGE_T_TIME_PTP)
        c->ptp_frames++;
    else if (m->time_source == RIGSYNC_IMAGE_T_TIME_PASSIVE && c->ptp_status_feature)
        c->ptp_fallback_frames++;
    if (rigsync_image_t_publish(c->lcm, c->cfg.channel, m) != 0) {
        c->publish_errors++;
        rs_log_warn("LCM publish of frame id %llu (%d bytes) on %s failed", (unsigned long long)m->frame_id, m->size,
                    c->cfg.channel);
        return;
    }
    c->published++;
    c->bytes_published += m->size;
}

/*
 * Publishes the frames waiting for the PTP poll, in order, and gives their buffers back to the stream. A PTP
 * candidate takes its PTP time when the camera read Slave at this poll (slave_now) and at every poll since
 * before its exposure (camera_ptp_frame_in_slave_run); otherwise it keeps its passive-sync time.
 */
static void cam_pending_resolve(cam_t *c, int slave_now)
{
    for (int i = 0; i < c->n_pending; i++) {
        cam_pending_t *p = &c->pending[i];
        if (p->ptp_candidate && camera_ptp_frame_in_slave_run(slave_now, c->ptp_slave_since_ns, p->t_host_ns,
                                                              p->exposure_ns, c->cfg.ptp_guard_ns)) {
            p->m.header.t_ns = p->t_ptp_ns;
            p->m.header.sync = RS_SYNC_LOCKED;
            double off = c->ptp_offset_valid ? fabs((double)c->ptp_offset_ns) : 0;
            p->m.header.t_sigma_ns = (float)(off > CAM_PTP_SIGMA_FLOOR_NS ? off : CAM_PTP_SIGMA_FLOOR_NS);
            p->m.time_source = RIGSYNC_IMAGE_T_TIME_PTP;
        }
        p->m.pixel_format = p->pfname;
        size_t size = 0;
        const uint8_t *data = arv_buffer_get_image_data(p->buf, &size);
        cam_publish_frame(c, &p->m, data, size, p->w, p->h, p->pf);
        if (c->stream)
            arv_stream_push_buffer(c->stream, p->buf);
        else
            g_object_unref(p->buf);
        p->buf = NULL;
    }
    c->n_pending = 0;
}

/* one frame from the stream; returns 1 when it keeps the buffer (waiting for a PTP poll), 0 when done with it */
static int cam_handle_buffer(cam_t *c, ArvBuffer *buf)
{
    int64_t rt_minus_mono = rs_time_realtime_minus_monotonic_ns();
    ArvBufferStatus st = arv_buffer_get_status(buf);
    uint64_t frame_id = arv_buffer_get_frame_id(buf);
    /* 0 is never a GigE Vision block id: a buffer that failed before its leader arrived has no id */
    int64_t gap = frame_id ? camera_frame_ids_update(&c->ids, frame_id) : 0;
    if (gap > 0)
        rs_log_warn("camera %s: %lld frame(s) missing before frame id %llu", c->device_id, (long long)gap,
                    (unsigned long long)frame_id);
    c->last_frame_mono_ns = rs_time_monotonic_ns();
    if (st != ARV_BUFFER_STATUS_SUCCESS || arv_buffer_get_payload_type(buf) != ARV_BUFFER_PAYLOAD_TYPE_IMAGE) {
        /* incomplete or broken: counted and dropped, never published as if whole */
        c->incomplete++;
        return 0;
    }
    size_t size = 0;
    const uint8_t *data = arv_buffer_get_image_data(buf, &size);
    gint w = arv_buffer_get_image_width(buf), h = arv_buffer_get_image_height(buf);
    ArvPixelFormat pf = arv_buffer_get_image_pixel_format(buf);
    if (!data || w <= 0 || h <= 0) {
        c->incomplete++;
        return 0;
    }
    if (c->exposure_is_auto)
        cam_read_exposure_gain(c);

    cam_pending_t fr;
    memset(&fr, 0, sizeof(fr));
    rigsync_image_t *m = &fr.m;
    /* Aravis' system timestamp is CLOCK_REALTIME (first packet of the frame): to MONOTONIC with the paired reading */
    int64_t t_host = (int64_t)arv_buffer_get_system_timestamp(buf) - rt_minus_mono;
    int64_t t_dev = (int64_t)arv_buffer_get_timestamp(buf);
    int64_t exposure_ns = (int64_t)llround(c->exposure_us * 1000.0);
    /* the passive sync is fed and used for every frame, PTP or not: it is what a frame falls back to */
    int64_t t_mid_host;
    if (c->latch_cmd && c->latched_since_open) {
        /* the counter is latched once a second: map the exposure start with that model */
        t_mid_host = rs_clock_map(c->clock, t_dev) + exposure_ns / 2;
    } else {
        /* passive sync from the frames: the leader leaves the camera after the exposure ends */
        int64_t t_end_host = rs_clock_update(c->clock, t_dev + exposure_ns, t_host);
        t_mid_host = t_end_host - exposure_ns / 2;
    }
    int64_t t_ns;
    double sigma = 0;
    int sync = rs_timebase_map(c->timebase, t_mid_host, &t_ns, &sigma);
    /* PTP: the camera's timestamp is the exposure start on the master's timescale */
    int ptp_candidate = c->ptp_status_feature && c->ptp_slave;
    int64_t t_ptp_mid = camera_ptp_to_gps_ns(t_dev, c->cfg.ptp_timescale) + exposure_ns / 2;
    m->trigger_seq = -1;
    m->time_source = RIGSYNC_IMAGE_T_TIME_PASSIVE;
    camera_trigger_t trig;
    /* the trigger board's reports are matched on the passive-sync time, or on the PTP time (both GPS) */
    int64_t t_start_est = t_ns - exposure_ns / 2;
    int64_t t_start_ptp = t_ptp_mid - exposure_ns;
    int matched = c->triggers.n > 0 &&
                  (camera_triggers_match_tracked(&c->triggers, &c->trigger_lock, t_start_est,
                                                 c->cfg.trigger_tolerance_ns, &trig) ||
                   (ptp_candidate &&
                    camera_triggers_match(&c->triggers, t_start_ptp, c->cfg.trigger_tolerance_ns, &trig)));
    if (!matched && c->triggers.n > 0 && rs_time_monotonic_ns() - c->last_trigger_rx_ns < 2000000000LL) {
        /* the board is reporting triggers: its report for this frame may still be on its way */
        int64_t deadline = rs_time_monotonic_ns() + c->cfg.trigger_wait_ns;
        int lcm_fd = lcm_get_fileno(c->lcm);
        for (int64_t now = rs_time_monotonic_ns(); !matched && now < deadline; now = rs_time_monotonic_ns()) {
            struct pollfd pfd = {.fd = lcm_fd, .events = POLLIN};
            int ms = (int)((deadline - now) / 1000000) + 1;
            if (poll(&pfd, 1, ms) > 0 && (pfd.revents & POLLIN)) {
                lcm_handle_timeout(c->lcm, 0);
                matched = camera_triggers_match_tracked(&c->triggers, &c->trigger_lock, t_start_est,
                                                        c->cfg.trigger_tolerance_ns, &trig) ||
                          (ptp_candidate &&
                           camera_triggers_match(&c->triggers, t_start_ptp, c->cfg.trigger_tolerance_ns, &trig));
            }
        }
    }
    if (matched) {
        /* the board's time comes first */
        t_ns = trig.t_ns + exposure_ns / 2;
        sync = trig.sync;
        sigma = trig.t_sigma_ns;
        m->trigger_seq = trig.trigger_seq;
        m->time_source = RIGSYNC_IMAGE_T_TIME_TRIGGER;
        c->trigger_matched++;
        ptp_candidate = 0;
    } else if (c->triggers.n > 0) {
        c->trigger_unmatched++;
        camera_trigger_lock_miss(&c->trigger_lock);
    }
    m->header.t_ns = t_ns;
    m->header.t_host_ns = t_host;
    m->header.t_dev = t_dev;
    m->header.sync = (int8_t)sync;
    m->header.t_sigma_ns = (float)sigma;
    m->width = w;
    m->height = h;
    m->stride = (int32_t)(size / (size_t)h);
    const char *pfname = NULL;
    switch (pf) {
    case ARV_PIXEL_FORMAT_MONO_8: pfname = "Mono8"; break;
    case ARV_PIXEL_FORMAT_MONO_10: pfname = "Mono10"; break;
    case ARV_PIXEL_FORMAT_MONO_12: pfname = "Mono12"; break;
    case ARV_PIXEL_FORMAT_MONO_12_PACKED: pfname = "Mono12Packed"; break;
    case ARV_PIXEL_FORMAT_MONO_16: pfname = "Mono16"; break;
    default: pfname = NULL;
    }
    if (pfname)
        snprintf(fr.pfname, sizeof(fr.pfname), "%s", pfname);
    else
        snprintf(fr.pfname, sizeof(fr.pfname), "0x%08x", (unsigned)pf);
    m->pixel_format = fr.pfname;
    m->frame_id = (int64_t)frame_id;
    m->exposure_us = (float)c->exposure_us;
    m->gain_db = (float)c->gain_db;
    if (!ptp_candidate && c->n_pending == 0) {
        cam_publish_frame(c, m, data, size, w, h, pf);
        return 0;
    }
    /* a PTP candidate waits for the next status poll; any frame after one waits too, to keep the order */
    if (c->n_pending == CAM_PENDING_MAX)
        cam_ptp_poll(c);  /* resolves (and empties) the queue now */
    fr.buf = buf;
    fr.w = w;
    fr.h = h;
    fr.pf = pf;
    fr.ptp_candidate = ptp_candidate;
    fr.t_ptp_ns = t_ptp_mid;
    fr.t_host_ns = t_host;
    fr.exposure_ns = exposure_ns;
    c->pending[c->n_pending] = fr;
    c->pending[c->n_pending].m.pixel_format = c->pending[c->n_pending].pfname;
    c->n_pending++;
    return 1;
}

/* ---- health ---- */

static void cam_publish_health(cam_t *c)
{
    totals_read(c);
    rigsync_health_t h;
    memset(&h, 0, sizeof(h));
    int64_t now = rs_time_monotonic_ns();
    double sigma = 0;
    int64_t t_ns;
    int sync = rs_timebase_map(c->timebase, now, &t_ns, &sigma);
    h.header.t_ns = t_ns;
    h.header.t_host_ns = now;
    h.header.t_dev = now;
    h.header.seq = c->health_seq++;
    h.header.sync = (int8_t)sync;
    h.header.t_sigma_ns = (float)sigma;
    h.service = "rigsync-camera";
    h.channel = (char *)c->cfg.channel;
    h.device = c->device_id[0] ? c->device_id : (char *)(c->cfg.camera_id ? c->cfg.camera_id : "(first camera)");
    h.connected = c->stream != NULL;
    h.samples = c->published;
    h.bytes = c->bytes_published;
    h.dropped = c->ids.missing;
    h.reconnects = c->reconnects;
    h.errors = c->incomplete + c->publish_errors;
    h.sync = (int8_t)sync;
    h.clock_skew_ppm = rs_clock_skew_ppm(c->clock);
    h.clock_residual_ns = rs_clock_residual_ns(c->clock);
    if (c->stream)
        snprintf(c->status, sizeof(c->status),
                 "streaming: %lld frames, %lld incomplete, %lld missing; clock from %s; PTP %s%s%s",
                 (long long)c->published, (long long)c->incomplete, (long long)c->ids.missing,
                 c->latch_cmd ? "timestamp latch" : "frames",
                 c->cfg.ptp_mode == CAM_PTP_OFF ? "off" : (c->ptp_status_feature ? (c->ptp_slave ? "slave" : "not slave")
                                                                                  : "none on this camera"),
                 c->ptp_status_feature ? ": " : "", c->ptp_status_feature ? c->ptp_status : "");
    else
        snprintf(c->status, sizeof(c->status), "camera not connected (%lld frames so far)", (long long)c->published);
    h.status = c->status;

    static const char *own[] = {"completed", "failures", "underruns", "missing_packets", "resent_packets",
                                "resend_requests", "missing_frames", "incomplete_dropped", "publish_errors",
                                "reconnects", "png_cpu_ms", "trigger_matched", "trigger_unmatched",
                                "timestamp_latches", "timestamp_latch_errors", "timestamp_latch_rejected",
                                "ptp_slave", "ptp_frames", "ptp_fallback_frames", "ptp_losses", "ptp_poll_errors",
                                "timestamp_latch_t_dev_ns", "timestamp_latch_host_ns", "timestamp_latch_rtt_ns",
                                "ptp_offset_ns"};
    enum { N_OWN = sizeof(own) / sizeof(own[0]) };
    char *names[N_OWN + CAM_MAX_EXTRA];
    int64_t values[N_OWN + CAM_MAX_EXTRA];
    int n = 0;
    values[n] = totals_get(c, "n_completed_buffers"); names[n] = (char *)own[n]; n++;
    values[n] = totals_get(c, "n_failures"); names[n] = (char *)own[n]; n++;
    values[n] = totals_get(c, "n_underruns"); names[n] = (char *)own[n]; n++;
    values[n] = totals_get(c, "n_missing_packets"); names[n] = (char *)own[n]; n++;
    values[n] = totals_get(c, "n_resent_packets"); names[n] = (char *)own[n]; n++;
    values[n] = totals_get(c, "n_resend_requests"); names[n] = (char *)own[n]; n++;
    values[n] = c->ids.missing; names[n] = (char *)own[n]; n++;
    values[n] = c->incomplete; names[n] = (char *)own[n]; n++;
    values[n] = c->publish_errors; names[n] = (char *)own[n]; n++;
    values[n] = c->reconnects; names[n] = (char *)own[n]; n++;
    values[n] = c->png_ns_total / 1000000; names[n] = (char *)own[n]; n++;
    values[n] = c->trigger_matched; names[n] = (char *)own[n]; n++;
    values[n] = c->trigger_unmatched; names[n] = (char *)own[n]; n++;
    values[n] = c->latches; names[n] = (char *)own[n]; n++;
    values[n] = c->latch_errors; names[n] = (char *)own[n]; n++;
    values[n] = c->latch_rejected; names[n] = (char *)own[n]; n++;
    values[n] = c->stream && c->ptp_slave; names[n] = (char *)own[n]; n++;
    values[n] = c->ptp_frames; names[n] = (char *)own[n]; n++;
    values[n] = c->ptp_fallback_frames; names[n] = (char *)own[n]; n++;
    values[n] = c->ptp_losses; names[n] = (char *)own[n]; n++;
    values[n] = c->ptp_poll_errors; names[n] = (char *)own[n]; n++;
    /* one latch pair a second (of the four): t_dev and host time (middle of the command's round trip) */
    values[n] = c->latch_pair_rtt_ns ? c->latch_pair_dev_ns : 0; names[n] = (char *)own[n]; n++;
    values[n] = c->latch_pair_rtt_ns ? c->latch_pair_host_ns : 0; names[n] = (char *)own[n]; n++;
    values[n] = c->latch_pair_rtt_ns; names[n] = (char *)own[n]; n++;
    c->latch_pair_rtt_ns = 0;
    if (c->stream && c->ptp_offset_valid) {  /* only when the camera reports it */
        values[n] = c->ptp_offset_ns; names[n] = (char *)own[n]; n++;
    }
    for (int k = 0; k < c->totals.n; k++) {
        names[n] = c->totals.names[k];
        values[n] = c->totals.base[k] + c->totals.now[k];
        n++;
    }
    h.nextra = n;
    h.extra_names = names;
    h.extra_values = values;
    rigsync_health_t_publish(c->lcm, "HEALTH", &h);
}

/* ---- command line ---- */

static void usage(FILE *f)
{
    fprintf(f,
            "usage: rigsync-camera [--camera ID] [--pixel-format Mono8] [--roi X,Y,W,H] [--exposure-us N|auto]\n"
            "                      [--gain DB] (--fps F | --trigger Line1) [--encoding raw|png] [--lcm URL]\n"
            "                      [--channel CAMERA]\n\n"
            "GigE Vision camera (Aravis) -> image_t frames on LCM; health on HEALTH at 1 Hz.\n\n"
            "  --camera ID          Aravis device id (e.g. Aravis-Fake-RS01, an IP address); default: first found\n"
            "  --pixel-format NAME  Mono8, Mono12, Mono12Packed, ... (default: the camera's)\n"
            "  --roi X,Y,W,H        region of interest, pixels (default: the full sensor)\n"
            "  --exposure-us N|auto exposure time in us, or continuous auto exposure\n"
            "  --gain DB            analog gain, dB\n"
            "  --fps F              free-running frame rate, Hz\n"
            "  --trigger LINE       hardware trigger on LINE (FrameStart, rising edge), e.g. Line1\n"
            "  --encoding raw|png   raw (default, lossless) or PNG (lossless; a full Manta frame of a tag scene\n"
            "                       costs ~70 ms of one core at level 1 and keeps ~53 %% of the bytes)\n"
            "  --png-level N        zlib level for PNG, 0..9 (default 1)\n"
            "  --lcm URL            LCM provider (default %s); big frames need recv_buf_size (systemd/README.md)\n"
            "  --channel NAME       image channel (default CAMERA)\n"
            "  --packet-size N      GVSP packet size, bytes (default: negotiated with the camera)\n"
            "  --bandwidth B        StreamBytesPerSecond where the camera has it (default 115000000)\n"
            "  --buffers N          frame buffers in the pool (default 16)\n"
            "  --trigger-tolerance-us N  max distance frame <-> TRIGGER report for matching (default 5000)\n"
            "  --trigger-wait-ms N  how long a frame waits for its TRIGGER report while reports come (default 50)\n"
            "  --packet-socket      use Aravis' packet-socket receiver (root; less CPU, system timestamps ms late)\n"
            "  --ptp off|auto|require  IEEE 1588: auto (default) turns PTP on where the camera has it (slave) and\n"
            "                       times frames by the camera's PTP clock while it is a slave; require: exit when\n"
            "                       the camera has no PTP; off: never. Needs a master on the rig time base\n"
            "                       (ptp4l + phc2sys on the PPS-disciplined host clock: logger/camera/README.md)\n"
            "  --ptp-timescale tai|gps  the master's timescale: tai (default, PTP's own: GPS = TAI - 19 s, from the\n"
            "                       GPS epoch) or gps (an ARB timescale set to GPS time)\n"
            "  --ptp-poll-ms N      PTP status poll period (default 100); a frame waits for the poll after it (taken\n"
            "                       right away, polls 20 ms apart at least) before it takes its PTP time\n"
            "  --help, --version\n",
            CAM_DEFAULT_LCM);
}

static int parse_double(const char *opt, const char *s, double lo, double hi, double *out)
{
    char *end = NULL;
    double v = strtod(s, &end);
    if (!*s || *end || !(v >= lo && v <= hi)) {
        fprintf(stderr, "rigsync-camera: %s: '%s' is not a number in %g..%g\n", opt, s, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

static int parse_args(cam_config_t *cfg, int argc, char **argv)
{
    enum { O_CAMERA = 1000, O_PF, O_ROI, O_EXP, O_GAIN, O_FPS, O_TRIG, O_ENC, O_PNGL, O_LCM, O_CHAN, O_PKT, O_BW,
           O_BUFS, O_TTOL, O_TWAIT, O_PSOCK, O_PTP, O_PTPTS, O_PTPPOLL, O_HELP, O_VERSION };
    static const struct option opts[] = {
        {"camera", required_argument, NULL, O_CAMERA},     {"pixel-format", required_argument, NULL, O_PF},
        {"roi", required_argument, NULL, O_ROI},           {"exposure-us", required_argument, NULL, O_EXP},
        {"gain", required_argument, NULL, O_GAIN},         {"fps", required_argument, NULL, O_FPS},
        {"trigger", required_argument, NULL, O_TRIG},      {"encoding", required_argument, NULL, O_ENC},
        {"png-level", required_argument, NULL, O_PNGL},    {"lcm", required_argument, NULL, O_LCM},
        {"channel", required_argument, NULL, O_CHAN},      {"packet-size", required_argument, NULL, O_PKT},
        {"bandwidth", required_argument, NULL, O_BW},      {"buffers", required_argument, NULL, O_BUFS},
        {"trigger-tolerance-us", required_argument, NULL, O_TTOL},
        {"trigger-wait-ms", required_argument, NULL, O_TWAIT},
        {"packet-socket", no_argument, NULL, O_PSOCK},
        {"ptp", required_argument, NULL, O_PTP},           {"ptp-timescale", required_argument, NULL, O_PTPTS},
        {"ptp-poll-ms", required_argument, NULL, O_PTPPOLL},
        {"help", no_argument, NULL, O_HELP},               {"version", no_argument, NULL, O_VERSION},
        {NULL, 0, NULL, 0}};
    int ch;
    double v;
    opterr = 0;
    while ((ch = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
        switch (ch) {
        case O_CAMERA: cfg->camera_id = optarg; break;
        case O_PF: cfg->pixel_format = optarg; break;
        case O_ROI:
            if (sscanf(optarg, "%d,%d,%d,%d", &cfg->roi[0], &cfg->roi[1], &cfg->roi[2], &cfg->roi[3]) != 4 ||
                cfg->roi[0] < 0 || cfg->roi[1] < 0 || cfg->roi[2] <= 0 || cfg->roi[3] <= 0) {
                fprintf(stderr, "rigsync-camera: --roi: '%s' is not X,Y,W,H (pixels, W and H > 0)\n", optarg);
                return 2;
            }
            break;
        case O_EXP:
            if (strcmp(optarg, "auto") == 0)
                cfg->exposure_auto = 1;
            else if (parse_double("--exposure-us", optarg, 1, 60e6, &cfg->exposure_us))
                return 2;
            break;
        case O_GAIN:
            if (parse_double("--gain", optarg, -100, 100, &cfg->gain_db))
                return 2;
            break;
        case O_FPS:
            if (parse_double("--fps", optarg, 0.01, 10000, &cfg->fps))
                return 2;
            break;
        case O_TRIG: cfg->trigger = optarg; break;
        case O_ENC:
            if (strcmp(optarg, "raw") == 0)
                cfg->encoding = RIGSYNC_IMAGE_T_ENCODING_RAW;
            else if (strcmp(optarg, "png") == 0)
                cfg->encoding = RIGSYNC_IMAGE_T_ENCODING_PNG;
            else {
                fprintf(stderr, "rigsync-camera: --encoding: '%s' is not raw or png\n", optarg);
                return 2;
            }
            break;
        case O_PNGL:
            if (parse_double("--png-level", optarg, 0, 9, &v))
                return 2;
            cfg->png_level = (int)v;
            break;
        case O_LCM: cfg->lcm_url = optarg; break;
        case O_CHAN:
            if (!*optarg) {
                fprintf(stderr, "rigsync-camera: --channel: empty channel name\n");
                return 2;
            }
            cfg->channel = optarg;
            break;
        case O_PKT:
            if (parse_double("--packet-size", optarg, 576, 65500, &v))
                return 2;
            cfg->packet_size = (int)v;
            break;
        case O_BW:
            if (parse_double("--bandwidth", optarg, 0, 1e10, &v))
                return 2;
            cfg->bandwidth_bytes_s = (int64_t)v;
            break;
        case O_BUFS:
            if (parse_double("--buffers", optarg, 2, 1000, &v))
                return 2;
            cfg->n_buffers = (int)v;
            break;
        case O_TTOL:
            if (parse_double("--trigger-tolerance-us", optarg, 0, 1e6, &v))
                return 2;
            cfg->trigger_tolerance_ns = (int64_t)(v * 1000);
            break;
        case O_TWAIT:
            if (parse_double("--trigger-wait-ms", optarg, 0, 1000, &v))
                return 2;
            cfg->trigger_wait_ns = (int64_t)(v * 1e6);
            break;
        case O_PSOCK: cfg->packet_socket = 1; break;
        case O_PTP:
            if (strcmp(optarg, "off") == 0)
                cfg->ptp_mode = CAM_PTP_OFF;
            else if (strcmp(optarg, "auto") == 0)
                cfg->ptp_mode = CAM_PTP_AUTO;
            else if (strcmp(optarg, "require") == 0)
                cfg->ptp_mode = CAM_PTP_REQUIRE;
            else {
                fprintf(stderr, "rigsync-camera: --ptp: '%s' is not off, auto or require\n", optarg);
                return 2;
            }
            break;
        case O_PTPTS:
            if (strcmp(optarg, "tai") == 0)
                cfg->ptp_timescale = CAMERA_PTP_TAI;
            else if (strcmp(optarg, "gps") == 0)
                cfg->ptp_timescale = CAMERA_PTP_GPS;
            else {
                fprintf(stderr, "rigsync-camera: --ptp-timescale: '%s' is not tai or gps\n", optarg);
                return 2;
            }
            break;
        case O_PTPPOLL:
            if (parse_double("--ptp-poll-ms", optarg, 10, 10000, &v))
                return 2;
            cfg->ptp_poll_ns = (int64_t)(v * 1e6);
            break;
        case 'h':
        case O_HELP: usage(stdout); return 1;
        case O_VERSION: printf("rigsync-camera %s\n", RIGSYNC_VERSION); return 1;
        default:
            fprintf(stderr, "rigsync-camera: unknown or incomplete option '%s' (see --help)\n", argv[optind - 1]);
            return 2;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "rigsync-camera: unexpected argument '%s' (see --help)\n", argv[optind]);
        return 2;
    }
    if (cfg->fps > 0 && cfg->trigger) {
        fprintf(stderr, "rigsync-camera: give --fps or --trigger, not both\n");
        return 2;
    }
    return 0;
}

int main(int argc, char **argv)
{
    static cam_t cam_storage;
    cam_t *c = &cam_storage;
    rs_log_set_name("rigsync-camera");
    c->cfg = (cam_config_t){.exposure_us = -1, .gain_db = NAN, .encoding = RIGSYNC_IMAGE_T_ENCODING_RAW,
                            .png_level = 1, .lcm_url = CAM_DEFAULT_LCM, .channel = "CAMERA",
                            .bandwidth_bytes_s = 115000000, .n_buffers = 16, .trigger_tolerance_ns = 5000000,
                            .trigger_wait_ns = 50000000, .ptp_mode = CAM_PTP_AUTO, .ptp_timescale = CAMERA_PTP_TAI,
                            .ptp_poll_ns = 100000000, .ptp_guard_ns = 100000000};
    int rc = parse_args(&c->cfg, argc, argv);
    if (rc)
        return rc == 1 ? 0 : 2;
    c->exposure_us = 0;
    c->gain_db = 0;

    /* t_dev is in ns of the camera clock: nominal tick 1 ns */
    rs_clock_config_t ccfg = rs_clock_config_default(1);
    c->clock = rs_clock_new(&ccfg);
    c->timebase = rs_timebase_new();
    c->lcm = lcm_create(c->cfg.lcm_url);
    if (!c->lcm) {
        rs_log_error("cannot start LCM on '%s' (is multicast routed? see systemd/README.md)", c->cfg.lcm_url);
        return 1;
    }
    rigsync_pps_t_subscribe(c->lcm, "PPS", on_pps, c);
    rigsync_trigger_t_subscribe(c->lcm, "TRIGGER", on_trigger, c);

    rs_app_handle_signals();

    int orc = cam_open(c, 0);
    if (orc == -2) {
        cam_close(c);
        lcm_destroy(c->lcm);
        return 1;
    }
    if (orc < 0)
        cam_close(c);
    rs_app_notify("READY=1");

    int lcm_fd = lcm_get_fileno(c->lcm);
    int64_t next_health = rs_time_monotonic_ns() + 1000000000LL;
    int64_t next_retry = rs_time_monotonic_ns() + 1000000000LL;
    while (!rs_app_stopping()) {
        struct pollfd pfd = {.fd = lcm_fd, .events = POLLIN};
        if (poll(&pfd, 1, 0) > 0 && (pfd.revents & POLLIN))
            lcm_handle_timeout(c->lcm, 0);
        int64_t now = rs_time_monotonic_ns();
        if (c->stream) {
            if (c->latch_cmd && now >= c->next_latch_ns) {
                cam_latch(c);
                c->next_latch_ns = now + 250000000LL;
            }
            ArvBuffer *buf = arv_stream_timeout_pop_buffer(c->stream, 20000);
            if (buf) {
                if (!cam_handle_buffer(c, buf))
                    arv_stream_push_buffer(c->stream, buf);
            }
            now = rs_time_monotonic_ns();
            /* the PTP poll: periodic, and soon after a frame that waits for it (a few GVCP round trips, between
             * frames: the stream thread keeps receiving meanwhile) */
            if (c->ptp_status_feature &&
                (now >= c->ptp_next_poll_ns || (c->n_pending && now - c->ptp_last_poll_ns >= CAM_PTP_MIN_POLL_NS))) {
                cam_ptp_poll(c);
                c->ptp_next_poll_ns = now + c->cfg.ptp_poll_ns;
            }
            int silent = now - c->last_frame_mono_ns > 3000000000LL && !c->cfg.trigger;
            if (g_atomic_int_get(&c->control_lost) || silent) {
                if (silent && !g_atomic_int_get(&c->control_lost)) {
                    /* no frames for 3 s while free-running: is the camera still there? */
                    GError *err = NULL;
                    guint32 version = 0;  /* bootstrap register 0 (GigE Vision version): never cached */
                    arv_device_read_register(arv_camera_get_device(c->camera), 0x0000, &version, &err);
                    if (!err) {
                        c->last_frame_mono_ns = now;
                        rs_log_warn("camera %s: no frames for 3 s but it answers; waiting", c->device_id);
                        continue;
                    }
                    g_clear_error(&err);
                }
                rs_log_warn("camera %s vanished (%s); waiting for it to come back", c->device_id,
                            g_atomic_int_get(&c->control_lost) ? "control lost" : "no frames, no answer");
                cam_close(c);
                next_retry = now + 1000000000LL;
            }
        } else {
            if (now >= next_retry) {
                int r = cam_open(c, 1);
                if (r < 0)
                    cam_close(c);
                next_retry = rs_time_monotonic_ns() + 1000000000LL;
            } else {
                struct pollfd p2 = {.fd = lcm_fd, .events = POLLIN};
                poll(&p2, 1, 50);
            }
        }
        now = rs_time_monotonic_ns();
        if (rs_app_health_due(&next_health, now))
            cam_publish_health(c);
    }
    rs_app_notify("STOPPING=1");
    if (c->n_pending && c->camera && !g_atomic_int_get(&c->control_lost))
        cam_ptp_poll(c);  /* the frames still waiting for a poll get it, rather than passive times */
    cam_publish_health(c);
    rs_log_info("stopping: %lld frames published, %lld incomplete dropped, %lld missing, %lld reconnects",
                (long long)c->published, (long long)c->incomplete, (long long)c->ids.missing,
                (long long)c->reconnects);
    cam_close(c);
    lcm_destroy(c->lcm);
    rs_clock_free(c->clock);
    rs_timebase_free(c->timebase);
    free(c->png_buf);
    free(c->unpack_buf);
    return 0;
}
