/* camera_time: which clock times a camera frame (trigger board, PTP, latched counter, passive sync); pure policy. */
#ifndef CAMERA_TIME_H
#define CAMERA_TIME_H

#include "camera_frames.h"

#include "rs_clock.h"
#include "rs_timebase.h"

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * A frame's t_ns is the MIDDLE of its exposure on the rig time base, taken from the first of these that holds:
 *
 *  1. TRIGGER  the sync board reported the trigger that exposed it (TRIGGER, matched by sequence through
 *              camera_frames' matcher, acquired by time on the frame's passive estimate, or its PTP time):
 *              t_ns = trigger + exposure / 2, with the report's sync and sigma.
 *  2. PTP      the camera was a PTP slave at every status poll from before its exposure up to the first poll
 *              after its arrival (camera_ptp_frame_in_slave_run): t_ns = PTP timestamp on GPS + exposure / 2,
 *              LOCKED, sigma = |offset from master| (CAMERA_TIME_PTP_SIGMA_FLOOR_NS at least).
 *  3. PASSIVE  the camera clock mapped to the host, then host -> GPS by the PPS time base. Where the camera
 *              latches its counter for us (and a latch of this connection is in the model) the exposure start
 *              is mapped by the clock model alone; otherwise the frame itself feeds the model with
 *              (t_dev + exposure, t_host): its leader cannot leave the camera before the exposure ends.
 *
 * The passive time is computed for every frame (it is what a frame falls back to, and what triggers are
 * matched on). Nothing here reads a clock, the network or the camera: the service hands in what it measured.
 */

/* same values as rigsync image_t TIME_PASSIVE, TIME_TRIGGER, TIME_PTP */
enum { CAMERA_TIME_PASSIVE = 0, CAMERA_TIME_TRIGGER = 1, CAMERA_TIME_PTP = 2 };

#define CAMERA_TIME_PTP_SIGMA_FLOOR_NS 500.0 /* stated 1-sigma of a PTP time at least (the master's own PPS discipline) */
#define CAMERA_TIME_TRIGGER_FRESH_NS 2000000000LL /* the board counts as reporting while its last report is this recent */

/* everything known about one frame's time, filled as it becomes known */
typedef struct camera_frame_time {
    int64_t t_dev_ns;          /* camera timestamp: start of exposure, camera clock ns (PTP: master's timescale) */
    int64_t t_host_ns;         /* arrival of its first packet, host CLOCK_MONOTONIC ns */
    int64_t exposure_ns;
    /* 3. passive sync (always set) */
    int64_t t_passive_ns;      /* middle of exposure, rig time base */
    int8_t passive_sync;       /* RS_SYNC_* of the PPS time base at that instant */
    double passive_sigma_ns;
    /* 2. PTP */
    int ptp_candidate;         /* the camera read Slave at the last poll before the frame arrived */
    int64_t t_ptp_ns;          /* middle of exposure from the PTP timestamp, GPS ns */
    /* 1. trigger board */
    int trigger_matched;
    camera_trigger_t trigger;
} camera_frame_time_t;

/* the PTP state at the status poll that resolves a waiting frame */
typedef struct camera_ptp_poll_state {
    int slave_now;             /* this poll read Slave */
    int64_t slave_since_ns;    /* host time of the first Slave reading of the current run, 0: none */
    int64_t guard_ns;          /* exposure must start this long after slave_since_ns */
    int offset_valid;
    int64_t offset_ns;         /* offset from master at this poll, ns */
} camera_ptp_poll_state_t;

/* the chosen time */
typedef struct camera_time {
    int64_t t_ns;              /* middle of exposure, rig time base */
    int8_t sync;               /* RS_SYNC_* */
    float t_sigma_ns;
    int8_t source;             /* CAMERA_TIME_* */
    int64_t trigger_seq;       /* the trigger's sequence, -1 unless source is TRIGGER */
} camera_time_t;

/*
 * Starts a frame's time: fills t_dev/t_host/exposure, the passive time (updating clock when the frame feeds it:
 * clock_from_latch 0) and the PTP candidate time (ptp_slave: the last poll read Slave; timescale CAMERA_PTP_*).
 */
void camera_time_begin(camera_frame_time_t *f, int64_t t_dev_ns, int64_t t_host_ns, int64_t exposure_ns,
                       rs_clock_t *clock, int clock_from_latch, const rs_timebase_t *tb, int ptp_slave,
                       int ptp_timescale);

/*
 * Tries to match the frame to a trigger report: the tracked match on the passive exposure start, else (PTP
 * candidates) the plain match on the PTP exposure start. Returns 1 (and sets f->trigger_matched) on a match.
 * A failed try changes nothing, so it may be retried as reports come in.
 */
int camera_time_match_trigger(camera_frame_time_t *f, const camera_triggers_t *triggers,
                              camera_trigger_lock_t *lock, int64_t tolerance_ns);

/*
 * The frame's step of the sequence matcher (camera_matcher_frame, CAMERA_MATCH_*), acquiring on its PTP exposure
 * start when it is a PTP candidate and the board's latest report is on GPS time (not FREE), else on its passive
 * one. SEQ or TIME set f->trigger_matched. WAIT: call again as reports come in (nothing committed); final: the
 * frame is decided. This is what the service calls; camera_time_match_trigger is the time-only match.
 */
int camera_time_match_trigger_by_seq(camera_frame_time_t *f, camera_matcher_t *m, uint64_t frame_id, int final);

/* a frame that stays unmatched while reports come counts against the lock: returns 1 then (count it), else 0 */
int camera_time_trigger_missed(const camera_frame_time_t *f, const camera_triggers_t *triggers,
                               camera_trigger_lock_t *lock);

/* whether an unmatched frame should wait for its report: the board has reported within the last 2 s */
int camera_time_trigger_expected(const camera_triggers_t *triggers, int64_t last_report_host_ns, int64_t now_ns);

/* whether the frame must wait for the next PTP status poll before its time is final */
int camera_time_needs_ptp_poll(const camera_frame_time_t *f);

/* the choice: trigger, else PTP (poll may be NULL when no poll resolves the frame: then never PTP), else passive */
void camera_time_choose(const camera_frame_time_t *f, const camera_ptp_poll_state_t *poll, camera_time_t *out);

#ifdef __cplusplus
}
#endif
#endif
