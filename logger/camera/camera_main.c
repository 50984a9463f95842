/* rigsync-camera: GigE Vision camera (Aravis 0.8) -> image_t on CAMERA, health_t on HEALTH; reconnects by itself. */
/*
 * Not a byte-stream sensor, so this service has its own main loop (the
 * core's rs_service drives serial/UDP/TCP drivers) but uses the same core
 * pieces: rs_log, rs_time, rs_clock (passive sync), rs_timebase (PPS).
 * The loop sleeps in poll() on the LCM fd and an eventfd that Aravis' stream
 * thread signals for every new buffer; it wakes for the latch, the PTP poll
 * and the trigger deadlines of the frames waiting in the queue.
 * The jobs live in their own files: camera_options.c (command line),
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
#include "camera_service.h"

#include "rs_app.h"
#include "rs_log.h"
#include "rs_time.h"

#include "rigsync_pps_t.h"
#include "rigsync_trigger_t.h"

#include <poll.h>
#include <stdlib.h>
#include <unistd.h>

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
    camera_matcher_add_trigger(&c->trigger_match, &t);
    c->last_trigger_rx_ns = rs_time_monotonic_ns();
    cam_frames_on_trigger(c);
}

/* the periodic work while streaming: the latch, the PTP poll, the frames whose wait is over, the connection */
static void cam_tick(cam_t *c, int64_t now, int64_t *next_retry)
{
    if (c->latch.cmd && now >= c->latch.next_ns) {
        cam_latch_take(c);
        c->latch.next_ns = now + CAM_LATCH_PERIOD_NS;
    }
    /* the PTP poll: periodic, and soon after a frame that waits for it (a few GVCP round trips, between
     * frames: the stream thread keeps receiving meanwhile) */
    if (cam_ptp_poll_due(c, now)) {
        cam_ptp_poll(c);
        c->ptp.next_poll_ns = now + c->cfg.ptp_poll_ns;
    }
    cam_frames_release(c, now, 0);
    if (cam_device_lost(c, now)) {
        cam_device_close(c);
        *next_retry = now + 1000000000LL;
    }
}

/* when the loop must wake next, host monotonic ns */
static int64_t cam_next_wake(const cam_t *c, int64_t now, int64_t next_health, int64_t next_retry)
{
    int64_t t = next_health;
    if (!c->dev.stream)
        return next_retry < t ? next_retry : t;
    int64_t cand[4] = {now + 100000000LL /* the connection check */, cam_ptp_next_due(c),
                       cam_frames_next_deadline(c), c->latch.cmd ? c->latch.next_ns : INT64_MAX};
    for (int i = 0; i < 4; i++)
        if (cand[i] < t)
            t = cand[i];
    return t;
}

int main(int argc, char **argv)
{
    static cam_t cam_storage;
    cam_t *c = &cam_storage;
    rs_log_set_name("rigsync-camera");
    cam_config_defaults(&c->cfg);
    int rc = cam_config_parse(&c->cfg, argc, argv);
    if (rc)
        return rc == 1 ? 0 : 2;

    /* t_dev is in ns of the camera clock: nominal tick 1 ns */
    rs_clock_config_t ccfg = rs_clock_config_default(1);
    c->clock = rs_clock_new(&ccfg);
    c->timebase = rs_timebase_new();
    camera_matcher_init(&c->trigger_match, c->cfg.trigger_tolerance_ns);
    c->lcm = lcm_create(c->cfg.lcm_url);
    if (!c->lcm) {
        rs_log_error("cannot start LCM on '%s' (is multicast routed? see systemd/README.md)", c->cfg.lcm_url);
        return 1;
    }
    rigsync_pps_t_subscribe(c->lcm, "PPS", on_pps, c);
    rigsync_trigger_t_subscribe(c->lcm, "TRIGGER", on_trigger, c);

    if (cam_device_init(c) != 0)
        return 1;
    rs_app_handle_signals();

    int orc = cam_device_open(c, 0);
    if (orc == -2) {
        cam_device_close(c);
        lcm_destroy(c->lcm);
        return 1;
    }
    if (orc < 0)
        cam_device_close(c);
    rs_app_notify("READY=1");

    int lcm_fd = lcm_get_fileno(c->lcm);
    int64_t next_health = rs_time_monotonic_ns() + 1000000000LL;
    int64_t next_retry = rs_time_monotonic_ns() + 1000000000LL;
    while (!rs_app_stopping()) {
        int64_t now = rs_time_monotonic_ns();
        int64_t wait_ns = cam_next_wake(c, now, next_health, next_retry) - now;
        int timeout_ms = wait_ns <= 0 ? 0 : (int)((wait_ns + 999999) / 1000000);
        struct pollfd pfd[2] = {{.fd = lcm_fd, .events = POLLIN}, {.fd = c->dev.event_fd, .events = POLLIN}};
        int pr = poll(pfd, 2, timeout_ms);
        if (pr > 0 && (pfd[0].revents & POLLIN))
            lcm_handle_timeout(c->lcm, 0);
        if (pr > 0 && (pfd[1].revents & POLLIN))
            cam_frames_take(c);
        now = rs_time_monotonic_ns();
        if (c->dev.stream) {
            cam_tick(c, now, &next_retry);
        } else if (now >= next_retry) {
            if (cam_device_open(c, 1) < 0)
                cam_device_close(c);
            next_retry = rs_time_monotonic_ns() + 1000000000LL;
        }
        now = rs_time_monotonic_ns();
        if (rs_app_health_due(&next_health, now))
            cam_health_publish(c);
    }
    rs_app_notify("STOPPING=1");
    if (cam_frames_wait_for_poll(c) && c->dev.camera && !g_atomic_int_get(&c->dev.control_lost))
        cam_ptp_poll(c);  /* the frames still waiting for a poll get it, rather than passive times */
    cam_health_publish(c);
    rs_log_info("stopping: %lld frames published, %lld incomplete dropped, %lld missing, %lld reconnects",
                (long long)c->count.published, (long long)c->count.incomplete, (long long)c->ids.missing,
                (long long)c->dev.reconnects);
    cam_device_close(c);
    lcm_destroy(c->lcm);
    rs_clock_free(c->clock);
    rs_timebase_free(c->timebase);
    camera_png_free(&c->png);
    close(c->dev.event_fd);
    return 0;
}
