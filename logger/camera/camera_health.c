/* camera_health: rigsync-camera's health_t on HEALTH: counters, status text and the camera's own extras. */
#include "camera_service.h"

#include "rs_time.h"

#include "rigsync_health_t.h"

#include <stdio.h>
#include <string.h>

/* one named extra of HEALTH */
typedef struct cam_extra {
    const char *name;
    int64_t value;
} cam_extra_t;

/* the camera's own extras in a fixed order (the stream's counters of every connection follow them) */
static int cam_health_extras(cam_t *c, cam_extra_t *x)
{
    int n = 0;
    const cam_latch_t *l = &c->latch;
    const cam_ptp_t *p = &c->ptp;
    x[n++] = (cam_extra_t){"completed", cam_totals_get(c, "n_completed_buffers")};
    x[n++] = (cam_extra_t){"failures", cam_totals_get(c, "n_failures")};
    x[n++] = (cam_extra_t){"underruns", cam_totals_get(c, "n_underruns")};
    x[n++] = (cam_extra_t){"missing_packets", cam_totals_get(c, "n_missing_packets")};
    x[n++] = (cam_extra_t){"resent_packets", cam_totals_get(c, "n_resent_packets")};
    x[n++] = (cam_extra_t){"resend_requests", cam_totals_get(c, "n_resend_requests")};
    x[n++] = (cam_extra_t){"missing_frames", c->ids.missing};
    x[n++] = (cam_extra_t){"incomplete_dropped", c->count.incomplete};
    x[n++] = (cam_extra_t){"publish_errors", c->count.publish_errors};
    x[n++] = (cam_extra_t){"reconnects", c->dev.reconnects};
    x[n++] = (cam_extra_t){"png_cpu_ms", c->count.png_ns_total / 1000000};
    x[n++] = (cam_extra_t){"trigger_matched", c->count.trigger_matched};
    x[n++] = (cam_extra_t){"trigger_unmatched", c->count.trigger_unmatched};
    x[n++] = (cam_extra_t){"frames_without_trigger", c->trigger_match.frames_without_trigger};
    x[n++] = (cam_extra_t){"triggers_without_frame", c->trigger_match.triggers_without_frame};
    x[n++] = (cam_extra_t){"timestamp_latches", l->latches};
    x[n++] = (cam_extra_t){"timestamp_latch_errors", l->errors};
    x[n++] = (cam_extra_t){"timestamp_latch_rejected", l->rejected};
    x[n++] = (cam_extra_t){"ptp_slave", c->dev.stream && p->slave};
    x[n++] = (cam_extra_t){"ptp_frames", p->frames};
    x[n++] = (cam_extra_t){"ptp_fallback_frames", p->fallback_frames};
    x[n++] = (cam_extra_t){"ptp_losses", p->losses};
    x[n++] = (cam_extra_t){"ptp_poll_errors", p->poll_errors};
    /* one latch pair a second (of the four): t_dev and host time (middle of the command's round trip) */
    x[n++] = (cam_extra_t){"timestamp_latch_t_dev_ns", l->pair_rtt_ns ? l->pair_dev_ns : 0};
    x[n++] = (cam_extra_t){"timestamp_latch_host_ns", l->pair_rtt_ns ? l->pair_host_ns : 0};
    x[n++] = (cam_extra_t){"timestamp_latch_rtt_ns", l->pair_rtt_ns};
    c->latch.pair_rtt_ns = 0;
    if (c->dev.stream && p->offset_valid)  /* only when the camera reports it */
        x[n++] = (cam_extra_t){"ptp_offset_ns", p->offset_ns};
    return n;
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

void cam_health_publish(cam_t *c)
{
    enum { N_OWN_MAX = 32 };
    cam_totals_read(c);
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
    h.device = c->dev.device_id[0] ? c->dev.device_id
                                   : (char *)(c->cfg.camera_id ? c->cfg.camera_id : "(first camera)");
    h.connected = c->dev.stream != NULL;
    h.samples = c->count.published;
    h.bytes = c->count.bytes_published;
    h.dropped = c->ids.missing;
    h.reconnects = c->dev.reconnects;
    h.errors = c->count.incomplete + c->count.publish_errors;
    h.sync = (int8_t)sync;
    h.clock_skew_ppm = rs_clock_skew_ppm(c->clock);
    h.clock_residual_ns = rs_clock_residual_ns(c->clock);
    cam_health_status(c, c->status, sizeof(c->status));
    h.status = c->status;

    cam_extra_t own[N_OWN_MAX];
    int n_own = cam_health_extras(c, own);
    char *names[N_OWN_MAX + CAM_MAX_EXTRA];
    int64_t values[N_OWN_MAX + CAM_MAX_EXTRA];
    int n = 0;
    for (int k = 0; k < n_own; k++, n++) {
        names[n] = (char *)own[k].name;
        values[n] = own[k].value;
    }
    const cam_totals_t *t = &c->dev.totals;
    for (int k = 0; k < t->n; k++, n++) {
        names[n] = (char *)t->names[k];
        values[n] = t->base[k] + t->now[k];
    }
    h.nextra = n;
    h.extra_names = names;
    h.extra_values = values;
    rigsync_health_t_publish(c->lcm, "HEALTH", &h);
}
