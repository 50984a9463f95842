/* camera_health: rigsync-camera's part of the core's HEALTH: status text, counters and the camera's extras. */
#include "camera_service.h"

#include "rs_app.h"
#include "rs_log.h"
#include "rs_time.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/*
 * Full frames over LCM need receive buffers that hold them: a receiver whose socket buffer is smaller than about
 * two frames loses nearly all of them (the recorder kept 1 of 70 with the stock 208 KB while this HEALTH said
 * dropped 0). No receiver can get more than net.core.rmem_max: when that is too small for the frames published,
 * HEALTH says so (rx_buffers_short, the status) and the log warns once. RIGSYNC_PROC_SYS names another /proc/sys
 * (the tests).
 */
static int64_t cam_rmem_max(void)
{
    const char *root = getenv("RIGSYNC_PROC_SYS");
    char path[512];
    snprintf(path, sizeof(path), "%s/net/core/rmem_max", root && *root ? root : "/proc/sys");
    FILE *f = fopen(path, "r");
    long long v = -1;
    if (f) {
        if (fscanf(f, "%lld", &v) != 1)
            v = -1;
        fclose(f);
    }
    return v;
}

static int cam_rx_buffers_short(cam_t *c, int64_t rmem_max)
{
    int64_t need = 2 * c->count.largest_bytes + 65536;
    int short_now = c->count.largest_bytes > 0 && rmem_max >= 0 && rmem_max < need;
    if (short_now && !c->rx_short_warned) {
        c->rx_short_warned = 1;
        rs_log_warn("camera frames of %lld bytes, but no receiver can hold two of them: net.core.rmem_max is %lld "
                    "(%lld needed): the recorder and the tag front-end will lose frames; apply "
                    "systemd/rigsync-lcm.conf (sysctl -p)",
                    (long long)c->count.largest_bytes, (long long)rmem_max, (long long)need);
    }
    return short_now;
}

/* the camera's own extras (the stream's counters of every connection follow them) */
static void cam_health_extras(cam_t *c)
{
    const cam_latch_t *l = &c->latch;
    const cam_ptp_t *p = &c->ptp;
    rs_service_t *svc = c->svc;
    rs_service_health_extra(svc, "completed", cam_totals_get(c, "n_completed_buffers"));
    rs_service_health_extra(svc, "failures", cam_totals_get(c, "n_failures"));
    rs_service_health_extra(svc, "underruns", cam_totals_get(c, "n_underruns"));
    rs_service_health_extra(svc, "missing_packets", cam_totals_get(c, "n_missing_packets"));
    rs_service_health_extra(svc, "resent_packets", cam_totals_get(c, "n_resent_packets"));
    rs_service_health_extra(svc, "resend_requests", cam_totals_get(c, "n_resend_requests"));
    rs_service_health_extra(svc, "missing_frames", c->ids.missing);
    rs_service_health_extra(svc, "incomplete_dropped", c->count.incomplete);
    rs_service_health_extra(svc, "publish_errors", c->count.publish_errors);
    rs_service_health_extra(svc, "reconnects", rs_service_counters(c->svc)->reconnects);
    rs_service_health_extra(svc, "png_cpu_ms", c->count.png_ns_total / 1000000);
    rs_service_health_extra(svc, "largest_frame_bytes", c->count.largest_bytes);
    rs_service_health_extra(svc, "trigger_matched", c->count.trigger_matched);
    rs_service_health_extra(svc, "trigger_unmatched", c->count.trigger_unmatched);
    rs_service_health_extra(svc, "trigger_unmatched_acquiring", c->count.trigger_unmatched_acquiring);
    rs_service_health_extra(svc, "trigger_tied_back", c->count.trigger_tied_back);
    rs_service_health_extra(svc, "triggered_before_reports", c->count.triggered_before_reports);
    rs_service_health_extra(svc, "frames_without_trigger", c->trigger_match.frames_without_trigger);
    rs_service_health_extra(svc, "triggers_without_frame", c->trigger_match.triggers_without_frame);
    rs_service_health_extra(svc, "triggers_rejected", c->trigger_match.triggers_rejected);
    rs_service_health_extra(svc, "frames_rejected", c->trigger_match.frames_rejected);
    rs_service_health_extra(svc, "timestamp_latches", l->latches);
    rs_service_health_extra(svc, "timestamp_latch_errors", l->errors);
    rs_service_health_extra(svc, "timestamp_latch_rejected", l->rejected);
    rs_service_health_extra(svc, "ptp_slave", c->dev.stream && p->slave);
    rs_service_health_extra(svc, "ptp_frames", p->frames);
    rs_service_health_extra(svc, "ptp_fallback_frames", p->fallback_frames);
    rs_service_health_extra(svc, "ptp_losses", p->losses);
    rs_service_health_extra(svc, "ptp_poll_errors", p->poll_errors);
    /* one latch pair a second (of the four): t_dev and host time (middle of the command's round trip) */
    rs_service_health_extra(svc, "timestamp_latch_t_dev_ns", l->pair_rtt_ns ? l->pair_dev_ns : 0);
    rs_service_health_extra(svc, "timestamp_latch_host_ns", l->pair_rtt_ns ? l->pair_host_ns : 0);
    rs_service_health_extra(svc, "timestamp_latch_rtt_ns", l->pair_rtt_ns);
    c->latch.pair_rtt_ns = 0;
    if (c->dev.stream && p->offset_valid)  /* only when the camera reports it */
        rs_service_health_extra(svc, "ptp_offset_ns", p->offset_ns);
    const cam_totals_t *t = &c->dev.totals;
    for (int k = 0; k < t->n; k++)
        rs_service_health_extra(svc, t->names[k], t->base[k] + t->now[k]);
}

/* the status text: streaming or not, where the clock comes from, the PTP state */
static void cam_health_status(cam_t *c, char *out, size_t len)
{
    const cam_ptp_t *p = &c->ptp;
    if (!c->dev.stream) {
        snprintf(out, len, "camera not connected (%lld frames so far)", (long long)c->count.published);
        return;
    }
    const char *ptp = c->cfg.ptp_mode == CAM_PTP_OFF
                          ? "off"
                          : (p->status_feature ? (p->slave ? "slave" : "not slave") : "none on this camera");
    snprintf(out, len, "streaming: %lld frames, %lld incomplete, %lld missing; clock from %s; PTP %s%s%s",
             (long long)c->count.published, (long long)c->count.incomplete, (long long)c->ids.missing,
             c->latch.cmd ? "timestamp latch" : "frames", ptp, p->status_feature ? ": " : "",
             p->status_feature ? p->status : "");
}

void cam_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    cam_t *c = state;
    (void)svc;
    if (rs_app_stopping()) {
        /* the final HEALTH: the frames still waiting get their reports (those on their way, within their wait)
         * and their PTP poll now, and go out before it, so that it counts them */
        cam_frames_finish(c);
    }
    cam_totals_read(c);
    rs_service_set_device(c->svc, c->dev.device_id[0] ? c->dev.device_id
                                                      : (c->cfg.camera_id ? c->cfg.camera_id : "(first camera)"));
    cam_health_status(c, status, len);
    cam_health_extras(c);
    int64_t rmem_max = cam_rmem_max();
    int rx_short = cam_rx_buffers_short(c, rmem_max);
    rs_service_health_extra(svc, "net_rmem_max", rmem_max);
    rs_service_health_extra(svc, "rx_buffers_short", rx_short);
    if (rx_short) {
        size_t n = strlen(status);
        snprintf(status + n, len - n, "; RECEIVERS LOSE FRAMES: rmem_max %lld < 2 frames", (long long)rmem_max);
    }
}
