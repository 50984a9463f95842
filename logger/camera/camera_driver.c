/* rigsync-camera: the driver of a GigE Vision camera (Aravis 0.8) -> image_t on CAMERA, on the core's loop. */
/*
 * A driver on rs_service (core/rs_service.h): the core owns the command
 * line (its common options + cam_options), the loop, reopening the camera
 * with back-off, HEALTH, sd_notify and signals. The camera registers:
 *   - an eventfd that Aravis' stream thread signals for every new buffer
 *     (and its heartbeat thread on control lost): the frames are taken there;
 *   - a timer latching the camera's counter four times a second;
 *   - a one-shot timer for whatever comes first: the next PTP status poll
 *     (periodic, and 20 ms after the last one for a frame waiting for it),
 *     the earliest deadline of a frame waiting for its TRIGGER report, and
 *     3 s after the last frame while free-running (is the camera still there?).
 * It subscribes to TRIGGER; PPS reaches the core's time base.
 * The jobs live in their own files: camera_options.c (the camera's options),
 * camera_device.c (Aravis), camera_latch.c, camera_ptp.c, camera_stream.c
 * (frames out, in order), camera_time.c (which time a frame takes: pure,
 * unit-tested), camera_png.c, camera_health.c.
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
 *                 to the frame by sequence, camera_matcher; it gets its trigger_seq),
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
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include "rigsync_trigger_t.h"

#include <stdio.h>
#include <string.h>
#include <unistd.h>

static void cam_arm(cam_t *c);

/* ---- LCM: the sync board's triggers ---- */

static void on_trigger(const lcm_recv_buf_t *rbuf, const char *channel, const rigsync_trigger_t *msg, void *user)
{
    cam_t *c = user;
    (void)rbuf;
    rs_service_rx(c->svc, channel, msg->header.seq);
    camera_trigger_t t = {.trigger_seq = msg->trigger_seq,
                          .t_ns = msg->header.t_ns,
                          .sync = msg->header.sync,
                          .t_sigma_ns = msg->header.t_sigma_ns,
                          .t_dev = msg->header.t_dev,
                          .rate_hz = msg->rate_hz};
    camera_matcher_add_trigger(&c->trigger_match, &t);
    c->last_trigger_rx_ns = rs_time_monotonic_ns();
    cam_frames_on_trigger(c);
    cam_arm(c);
}

/* ---- the fd and the timers ---- */

/* the event fd: new buffers (or control lost) */
static void on_event(rs_service_t *svc, int fd, short revents, void *user)
{
    cam_t *c = user;
    (void)fd;
    (void)revents;
    cam_frames_take(c);
    if (c->dev.stream && g_atomic_int_get(&c->dev.control_lost)) {
        char why[200];
        snprintf(why, sizeof(why), "camera %s vanished (control lost)", c->dev.device_id);
        c->lost_at_ns = rs_time_monotonic_ns();
        rs_service_device_lost(svc, why);
        return;
    }
    cam_arm(c);
}

static void on_latch(rs_service_t *svc, int64_t now_ns, void *user)
{
    cam_t *c = user;
    (void)svc;
    (void)now_ns;
    if (c->dev.stream)
        cam_latch_take(c);
}

/* the one-shot: the connection check, a PTP poll when due, then the frames whose wait is over */
static void on_wake(rs_service_t *svc, int64_t now_ns, void *user)
{
    cam_t *c = user;
    rs_service_remove_timer(svc, c->wake_timer);
    c->wake_timer = -1;
    if (!c->dev.stream)
        return;
    char why[200];
    if (cam_device_lost(c, now_ns, why, sizeof(why))) {
        c->lost_at_ns = now_ns;
        rs_service_device_lost(svc, why);
        return;
    }
    /* the PTP poll: periodic, and soon after a frame that waits for it (a few GVCP round trips, between
     * frames: the stream thread keeps receiving meanwhile) */
    if (cam_ptp_poll_due(c, now_ns)) {
        cam_ptp_poll(c);
        c->ptp.next_poll_ns = now_ns + c->cfg.ptp_poll_ns;
    }
    cam_frames_release(c, rs_time_monotonic_ns(), 0);
    cam_arm(c);
}

/* (re)arms the one-shot for the next PTP poll, trigger deadline or connection check, whichever comes first */
static void cam_arm(cam_t *c)
{
    int64_t t = INT64_MAX;
    if (c->dev.stream) {
        int64_t poll = cam_ptp_next_due(c), deadline = cam_frames_next_deadline(c);
        int64_t silent = c->cfg.trigger ? INT64_MAX : c->dev.last_frame_mono_ns + CAM_SILENT_NS + 1;
        t = poll < deadline ? poll : deadline;
        t = silent < t ? silent : t;
    }
    if (c->wake_timer >= 0 && c->wake_at_ns == t)
        return;
    if (c->wake_timer >= 0)
        rs_service_remove_timer(c->svc, c->wake_timer);
    c->wake_timer = -1;
    if (t == INT64_MAX)
        return;
    int64_t in_ns = t - rs_time_monotonic_ns();
    c->wake_timer = rs_service_add_timer(c->svc, in_ns > 0 ? in_ns : 1, on_wake, c);
    c->wake_at_ns = t;
}

static void cam_remove_timers(cam_t *c)
{
    int *ids[] = {&c->latch_timer, &c->wake_timer};
    for (size_t i = 0; i < sizeof(ids) / sizeof(ids[0]); i++) {
        if (*ids[i] >= 0)
            rs_service_remove_timer(c->svc, *ids[i]);
        *ids[i] = -1;
    }
}

/* ---- the driver ---- */

static cam_config_t *cam_cfg(cam_t *c)
{
    if (!c->cfg_ready) {
        cam_config_defaults(&c->cfg);
        c->cfg_ready = 1;
    }
    return &c->cfg;
}

static int cam_option(rs_service_t *svc, void *state, const char *name, const char *value)
{
    (void)svc;
    return cam_config_option(cam_cfg(state), name, value);
}

static int cam_init(rs_service_t *svc, void *state)
{
    cam_t *c = state;
    if (cam_config_check(cam_cfg(c)) != 0)
        return 2;
    c->svc = svc;
    c->lcm = rs_service_lcm(svc);
    c->clock = rs_service_clock(svc);
    c->timebase = rs_service_timebase(svc);
    c->latch_timer = c->wake_timer = -1;
    camera_matcher_init(&c->trigger_match, c->cfg.trigger_tolerance_ns);
    if (cam_device_init(c) != 0 || rs_service_add_fd(svc, c->dev.event_fd, on_event, c) != 0)
        return 1;
    rigsync_trigger_t_subscription_set_queue_capacity(rigsync_trigger_t_subscribe(c->lcm, "TRIGGER", on_trigger, c),
                                                      RS_LCM_QUEUE);
    rs_service_set_device(svc, c->cfg.camera_id ? c->cfg.camera_id : "(first camera)");
    return 0;
}

static int cam_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    cam_t *c = state;
    /* a camera just lost (rebooting, or taken over) is given a second before it is looked for again: the
     * outage shows in HEALTH, and a camera coming up is not caught half-way */
    int64_t since_loss = rs_time_monotonic_ns() - c->lost_at_ns;
    if (c->lost_at_ns && since_loss < CAM_REOPEN_AFTER_LOSS_NS) {
        snprintf(err, errlen, "camera %s lost %.2f s ago: not looked for yet", c->dev.device_id, since_loss / 1e9);
        return RS_OPEN_RETRY;
    }
    c->open_err = err;
    c->open_errlen = errlen;
    int rc = cam_device_open(c);
    c->open_err = NULL;
    if (rc != RS_OPEN_OK)
        return rc;
    rs_service_set_device(svc, c->dev.device_id);
    if (c->latch.cmd) {
        cam_latch_take(c);  /* the first latch right away, then four a second */
        c->latch_timer = rs_service_add_timer(svc, CAM_LATCH_PERIOD_NS, on_latch, c);
    }
    cam_frames_take(c);
    cam_arm(c);
    return RS_OPEN_OK;
}

static void cam_close(rs_service_t *svc, void *state)
{
    cam_t *c = state;
    (void)svc;
    cam_remove_timers(c);
    cam_device_close(c);
}

static void cam_fini(rs_service_t *svc, void *state)
{
    cam_t *c = state;
    rs_log_info("%lld frames published, %lld incomplete dropped, %lld missing", (long long)c->count.published,
                (long long)c->count.incomplete, (long long)c->ids.missing);
    if (c->dev.event_fd >= 0) {
        rs_service_remove_fd(svc, c->dev.event_fd);
        close(c->dev.event_fd);
    }
    camera_png_free(&c->png);
}

const rs_driver_t camera_driver = {
    .name = "camera",
    .summary = "GigE Vision camera (Aravis) -> image_t frames on LCM, timed by the trigger board, PTP or passive\n"
               "sync; health on HEALTH at 1 Hz. Big frames need recv_buf_size in the --lcm URL (systemd/README.md).",
    .default_channel = "CAMERA",
    .tick_ns = 1, /* t_dev is in ns of the camera clock */
    .options = cam_options,
    .state_size = sizeof(cam_t),
    .option = cam_option,
    .init = cam_init,
    .open = cam_open,
    .close = cam_close,
    .health = cam_health,
    .fini = cam_fini,
};
