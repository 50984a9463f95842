/* camera_ptp: turns the camera's IEEE 1588 (PTP) on as a slave and polls its state off the frame path. */
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include <stdio.h>

static const char *cam_first_feature(cam_t *c, const char *const *names, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (arv_camera_is_feature_available(c->dev.camera, names[i], NULL))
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
int cam_ptp_setup(cam_t *c)
{
    static const char *const status_names[] = {"PtpStatus", "GevIEEE1588Status"};
    static const char *const latch_names[] = {"PtpDataSetLatch", "GevIEEE1588DataSetLatch"};
    static const char *const offset_names[] = {"PtpOffsetFromMaster", "GevIEEE1588OffsetFromMaster"};
    cam_ptp_t *p = &c->ptp;
    const char *dev = c->dev.device_id;
    ArvCamera *cam = c->dev.camera;
    p->status_feature = p->latch_feature = p->offset_feature = NULL;
    p->slave = 0;
    p->slave_since_ns = 0;
    p->offset_valid = 0;
    p->status[0] = 0;
    p->next_poll_ns = 0;
    if (c->cfg.ptp_mode == CAM_PTP_OFF)
        return 0;
    const char *status = cam_first_feature(c, status_names, 2);
    if (!status) {
        if (c->cfg.ptp_mode == CAM_PTP_REQUIRE) {
            cam_open_fail(c, "camera %s: --ptp require: the camera has no PTP features (PtpStatus, GevIEEE1588Status)",
                          dev);
            return -2;
        }
        rs_log_info("camera %s has no PTP features: frames are timed by passive sync", dev);
        return 0;
    }
    GError *err = NULL;
    const char *how = NULL;
    if (arv_camera_is_feature_available(cam, "PtpMode", NULL)) {
        /* Allied Vision: slave only, the camera must never become the rig's master */
        arv_camera_set_string(cam, "PtpMode", "Slave", &err);
        how = "PtpMode=Slave";
    } else if (arv_camera_is_feature_available(cam, "PtpEnable", NULL)) {
        arv_camera_set_boolean(cam, "PtpEnable", TRUE, &err);
        how = "PtpEnable=true";
    } else if (arv_camera_is_feature_available(cam, "GevIEEE1588", NULL)) {
        arv_camera_set_boolean(cam, "GevIEEE1588", TRUE, &err);
        how = "GevIEEE1588=true";
    }
    if (err || !how) {
        const char *why = err ? err->message : "no PtpMode, PtpEnable or GevIEEE1588 feature";
        if (c->cfg.ptp_mode == CAM_PTP_REQUIRE) {
            cam_open_fail(c, "camera %s: --ptp require: cannot turn PTP on: %s", dev, why);
            g_clear_error(&err);
            return -2;
        }
        rs_log_warn("camera %s: cannot turn PTP on (%s); using it if the camera is a slave anyway", dev, why);
        g_clear_error(&err);
    }
    p->status_feature = status;
    p->latch_feature = cam_first_feature(c, latch_names, 2);
    p->offset_feature = cam_first_feature(c, offset_names, 2);
    rs_log_info("camera %s: PTP on (%s), status from %s%s%s, polled every %lld ms; frames take the PTP time (%s -> GPS)"
                " while it is a slave", dev, how ? how : "as the camera was", status,
                p->latch_feature ? " after " : "", p->latch_feature ? p->latch_feature : "",
                (long long)(c->cfg.ptp_poll_ns / 1000000), c->cfg.ptp_timescale == CAMERA_PTP_GPS ? "GPS" : "TAI");
    return 0;
}

int cam_ptp_poll_due(const cam_t *c, int64_t now_ns)
{
    const cam_ptp_t *p = &c->ptp;
    return p->status_feature && now_ns >= cam_ptp_next_due(c);
}

int64_t cam_ptp_next_due(const cam_t *c)
{
    const cam_ptp_t *p = &c->ptp;
    if (!p->status_feature)
        return INT64_MAX;
    int64_t soon = p->last_poll_ns + CAM_PTP_MIN_POLL_NS;
    return cam_frames_wait_for_poll(c) && soon < p->next_poll_ns ? soon : p->next_poll_ns;
}

/*
 * Reads the PTP status (and offset from master) now, off the frame path. Every frame waiting for this poll
 * arrived before it started: it is resolved to PTP or passive time here.
 */
void cam_ptp_poll(cam_t *c)
{
    cam_ptp_t *p = &c->ptp;
    ArvCamera *cam = c->dev.camera;
    const char *dev = c->dev.device_id;
    if (!cam || !p->status_feature)
        return;
    GError *err = NULL;
    p->last_poll_ns = rs_time_monotonic_ns();
    if (p->latch_feature)  /* SFNC: status and offset are read from the data set latched by this command */
        arv_camera_execute_command(cam, p->latch_feature, &err);
    const char *st = err ? NULL : arv_camera_get_string(cam, p->status_feature, &err);
    int slave = !err && camera_ptp_status_is_slave(st);
    if (!err)
        snprintf(p->status, sizeof(p->status), "%s", st ? st : "?");
    int64_t t_read = rs_time_monotonic_ns();
    if (err) {
        if (p->poll_errors++ == 0 || p->slave)
            rs_log_warn("camera %s: reading %s: %s (counted as no PTP slave)", dev, p->status_feature, err->message);
        snprintf(p->status, sizeof(p->status), "unreadable");
        g_clear_error(&err);
    } else if (p->offset_feature) {
        gint64 off = arv_camera_get_integer(cam, p->offset_feature, &err);
        p->offset_valid = !err;
        if (!err)
            p->offset_ns = off;
        g_clear_error(&err);
    }
    if (slave && !p->slave) {
        p->slave_since_ns = t_read;
        if (p->next_poll_ns != 0) {
            /* (re)locking may have stepped the camera clock onto the master's time: the passive sync, which
             * the frames fall back to, starts over (from the next latch, or from the frames until then) */
            rs_clock_reset(c->clock);
            camera_matcher_clock_stepped(&c->trigger_match);
            c->latch.since_open = 0;
        }
        if (p->offset_valid)
            rs_log_info("camera %s: PTP slave (offset from master %lld ns): frames take the camera's PTP time", dev,
                        (long long)p->offset_ns);
        else
            rs_log_info("camera %s: PTP slave: frames take the camera's PTP time", dev);
    } else if (!slave && p->slave) {
        p->losses++;
        p->slave_since_ns = 0;
        rs_log_warn("camera %s: no longer a PTP slave (%s %s): frames fall back to passive sync until it is again",
                    dev, p->status_feature, p->status);
    } else if (!slave && p->next_poll_ns == 0) {  /* the poll at connect */
        rs_log_info("camera %s: PTP status %s, not a slave (yet): frames are timed by passive sync", dev, p->status);
    }
    if (!slave)
        p->slave_since_ns = 0;
    p->slave = slave;
    camera_ptp_poll_state_t st_now = {.slave_now = slave, .slave_since_ns = p->slave_since_ns,
                                      .guard_ns = c->cfg.ptp_guard_ns, .offset_valid = p->offset_valid,
                                      .offset_ns = p->offset_ns};
    cam_frames_on_poll(c, &st_now);
}
