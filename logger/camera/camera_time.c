/* camera_time: the choice of a frame's time (trigger board, then PTP, then latched or frame-fed passive sync). */
#include "camera_time.h"

#include <math.h>
#include <string.h>

void camera_time_begin(camera_frame_time_t *f, int64_t t_dev_ns, int64_t t_host_ns, int64_t exposure_ns,
                       rs_clock_t *clock, int clock_from_latch, const rs_timebase_t *tb, int ptp_slave,
                       int ptp_timescale)
{
    memset(f, 0, sizeof(*f));
    f->t_dev_ns = t_dev_ns;
    f->t_host_ns = t_host_ns;
    f->exposure_ns = exposure_ns;
    int64_t t_mid_host;
    if (clock_from_latch) {
        /* the counter is latched a few times a second: map the exposure start with that model */
        t_mid_host = rs_clock_map(clock, t_dev_ns) + exposure_ns / 2;
    } else {
        /* from the frames: the leader leaves the camera after the exposure ends */
        int64_t t_end_host = rs_clock_update(clock, t_dev_ns + exposure_ns, t_host_ns);
        t_mid_host = t_end_host - exposure_ns / 2;
    }
    double sigma = 0;
    f->passive_sync = (int8_t)rs_timebase_map(tb, t_mid_host, &f->t_passive_ns, &sigma);
    f->passive_sigma_ns = sigma;
    /* PTP: the camera's timestamp is the exposure start on the master's timescale */
    f->ptp_candidate = ptp_slave != 0;
    f->t_ptp_ns = camera_ptp_to_gps_ns(t_dev_ns, ptp_timescale) + exposure_ns / 2;
}

int camera_time_match_trigger(camera_frame_time_t *f, const camera_triggers_t *triggers,
                              camera_trigger_lock_t *lock, int64_t tolerance_ns)
{
    if (f->trigger_matched)
        return 1;
    if (triggers->n <= 0)
        return 0;
    /* the board's reports are matched on the passive-sync time, or on the PTP time (both GPS) */
    int64_t t_start_est = f->t_passive_ns - f->exposure_ns / 2;
    int64_t t_start_ptp = f->t_ptp_ns - f->exposure_ns;
    camera_trigger_t trig;
    if (camera_triggers_match_tracked(triggers, lock, t_start_est, tolerance_ns, &trig) ||
        (f->ptp_candidate && camera_triggers_match(triggers, t_start_ptp, tolerance_ns, &trig))) {
        f->trigger = trig;
        f->trigger_matched = 1;
        return 1;
    }
    return 0;
}

int camera_time_match_trigger_by_seq(camera_frame_time_t *f, camera_matcher_t *m, uint64_t frame_id, int final)
{
    if (f->trigger_matched)
        return CAMERA_MATCH_SEQ;
    const camera_triggers_t *t = &m->triggers;
    int reports_gps = t->n > 0 && t->ring[(t->n - 1) % CAMERA_TRIGGERS_KEPT].sync != RS_SYNC_FREE;
    int64_t t_start = f->ptp_candidate && reports_gps ? f->t_ptp_ns - f->exposure_ns / 2
                                                      : f->t_passive_ns - f->exposure_ns / 2;
    int ptp = f->ptp_candidate && reports_gps;
    camera_match_frame_t mf = {.frame_id = frame_id, .t_dev_ns = f->t_dev_ns, .t_est_ns = t_start,
                               .t_est_sync = ptp ? (int8_t)RS_SYNC_LOCKED : f->passive_sync};
    camera_trigger_t trig;
    int r = camera_matcher_frame(m, &mf, final, &trig);
    if (r == CAMERA_MATCH_SEQ || r == CAMERA_MATCH_TIME) {
        f->trigger = trig;
        f->trigger_matched = 1;
    }
    return r;
}

int camera_time_trigger_missed(const camera_frame_time_t *f, const camera_triggers_t *triggers,
                               camera_trigger_lock_t *lock)
{
    if (f->trigger_matched || triggers->n <= 0)
        return 0;
    camera_trigger_lock_miss(lock);
    return 1;
}

int camera_time_trigger_expected(const camera_triggers_t *triggers, int64_t last_report_host_ns, int64_t now_ns)
{
    return triggers->n > 0 && now_ns - last_report_host_ns < CAMERA_TIME_TRIGGER_FRESH_NS;
}

int camera_time_needs_ptp_poll(const camera_frame_time_t *f)
{
    return f->ptp_candidate && !f->trigger_matched;
}

void camera_time_choose(const camera_frame_time_t *f, const camera_ptp_poll_state_t *poll, camera_time_t *out)
{
    out->trigger_seq = -1;
    if (f->trigger_matched) {
        /* the board's time comes first */
        out->t_ns = f->trigger.t_ns + f->exposure_ns / 2;
        out->sync = f->trigger.sync;
        out->t_sigma_ns = f->trigger.t_sigma_ns;
        out->source = CAMERA_TIME_TRIGGER;
        out->trigger_seq = f->trigger.trigger_seq;
        return;
    }
    if (f->ptp_candidate && poll &&
        camera_ptp_frame_in_slave_run(poll->slave_now, poll->slave_since_ns, f->t_host_ns, f->exposure_ns,
                                      poll->guard_ns)) {
        double off = poll->offset_valid ? fabs((double)poll->offset_ns) : 0;
        out->t_ns = f->t_ptp_ns;
        out->sync = RS_SYNC_LOCKED;
        out->t_sigma_ns = (float)(off > CAMERA_TIME_PTP_SIGMA_FLOOR_NS ? off : CAMERA_TIME_PTP_SIGMA_FLOOR_NS);
        out->source = CAMERA_TIME_PTP;
        return;
    }
    out->t_ns = f->t_passive_ns;
    out->sync = f->passive_sync;
    out->t_sigma_ns = (float)f->passive_sigma_ns;
    out->source = CAMERA_TIME_PASSIVE;
}
