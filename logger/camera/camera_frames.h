/* camera_frames: GigE Vision frame-id gap counting and trigger matching for rigsync-camera (no Aravis here). */
#ifndef CAMERA_FRAMES_H
#define CAMERA_FRAMES_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * GigE Vision 1.x block ids are 16 bits, skip 0 and wrap 65535 -> 1; GEV 2.x
 * extended ids are 64 bits. The tracker counts the ids that never arrived.
 */
typedef struct camera_frame_ids {
    int      started;
    uint64_t last_id;
    int64_t  missing;      /* frames never seen, since start */
    int64_t  duplicates;   /* ids seen twice in a row (or going backwards) */
} camera_frame_ids_t;

/* a leap of a 64-bit id beyond this many frames (2^32: over a year at 100 fps) is a restart, not a gap */
#define CAMERA_FRAME_IDS_MAX_GAP ((uint64_t)1 << 32)

void camera_frame_ids_reset(camera_frame_ids_t *f);
/* returns the number of frames missing right before this id (0 normally, -1 for a duplicate/backwards id) */
int64_t camera_frame_ids_update(camera_frame_ids_t *f, uint64_t frame_id);

/* triggers reported by the sync board (TRIGGER channel), kept for matching frames to them */
typedef struct camera_trigger {
    int64_t trigger_seq;
    int64_t t_ns;          /* trigger instant on the rig time base */
    int8_t  sync;
    float   t_sigma_ns;
    int64_t t_dev; /* the board's timer at the edge, ticks (trigger_t header.t_dev; 0: unknown) */
    float rate_hz; /* the board's trigger rate (0: unknown) */
} camera_trigger_t;

#define CAMERA_TRIGGERS_KEPT 256
#define CAMERA_TICK_RATES 9

/*
 * The board's timer rate is learnt from the reports: consecutive triggers are 1 / rate_hz apart on the board's
 * clock, so each pair of consecutive seqs gives ns per tick; the median of the last CAMERA_TICK_RATES (a restart
 * or a rate change between two reports is one pair off) is ns_per_tick, 0 until two pairs agree within 100 ppm.
 */
typedef struct camera_triggers {
    camera_trigger_t ring[CAMERA_TRIGGERS_KEPT];
    int64_t n;             /* triggers added since start */
    double tick_ns[CAMERA_TICK_RATES];
    int n_tick_ns;
    double ns_per_tick; /* the board's timer, ns per tick (0: not known yet) */
} camera_triggers_t;

void camera_triggers_add(camera_triggers_t *t, const camera_trigger_t *trig);
/*
 * The trigger whose instant is nearest to the frame's estimated exposure
 * start (rig time base), if within tolerance_ns. Returns 1 and fills *out
 * when found, else 0.
 */
int camera_triggers_match(const camera_triggers_t *t, int64_t t_exposure_start_ns, int64_t tolerance_ns,
                          camera_trigger_t *out);

/*
 * Matching on a biased estimate. A frame timed by passive sync of its own arrivals carries the transport delay
 * the envelope cannot see (a full 5 MB frame takes ~43 ms over GigE), so its estimated exposure start lies late
 * of its trigger by more than any sane tolerance. The lock learns that bias:
 *  - unlocked (acquiring): the frame takes the latest report at or before its estimate (+ tolerance), if that
 *    report is less than 0.9 of the reports' spacing before it (the delay is never negative and a frame's own
 *    report comes before its estimate); the difference becomes the bias;
 *  - locked: the nearest report within tolerance of (estimate - bias), and the bias follows (gain 1/8).
 * Call camera_trigger_lock_miss once for each frame that stays unmatched while reports come: three in a row
 * and the lock acquires again. Without two reports to give a spacing it matches within tolerance only.
 */
typedef struct camera_trigger_lock {
    int     locked;
    int     misses;
    int64_t bias_ns;       /* frame estimate minus its trigger's instant, ns */
} camera_trigger_lock_t;

void camera_trigger_lock_reset(camera_trigger_lock_t *lk);
int  camera_triggers_match_tracked(const camera_triggers_t *t, camera_trigger_lock_t *lk, int64_t t_est_ns,
                                   int64_t tolerance_ns, camera_trigger_t *out);
void camera_trigger_lock_miss(camera_trigger_lock_t *lk);

/*
 * Matching by sequence (the camera service's matcher). Time alone is fragile: a frame's estimated exposure start
 * carries its transport and scheduling delay, which on a loaded box varies by more than the triggers' spacing, so
 * the nearest report can be another trigger's. Sequence is not: once one frame is tied to its trigger, the next
 * frame's trigger is the previous one's seq + the frames counted between them (GigE block ids, unwrapped), checked
 * by the camera's own clock: the interval between the two frames' camera timestamps (t_dev) must equal the
 * interval between the two triggers' board times within 100 us + 200 ppm (neither clock sees the host's load).
 * Reports on the host base (FREE) carry the host's scheduling in their t_ns (ms under load, while the service's
 * envelope forms): where one is FREE the board's interval is taken from its timer (the reports' t_dev, at the
 * learnt ns_per_tick), within the same 100 us + 200 ppm; only without that, within the matching tolerance.
 * Likewise where a frame's estimate is checked against a FREE report (acquiring, tying back, the lock's checks)
 * the report's host stamp is first taken back by how late the board's ticks show it against the reports near it.
 * If it does not, the trigger whose interval fits is taken (the camera missed a trigger, or a report was lost).
 *
 * Acquiring (and re-acquiring) is by time, on two frames: the newest frame and the one before it, tied to two
 * triggers by that same interval check, must both have estimates at or after their triggers (- tolerance: a
 * delay is never negative) and the quicker of the two less than 0.9 of the reports' median spacing after its
 * trigger; of the candidates that pass, the latest trigger wins. Seqs only ever increase from frame to frame.
 * While locked the lock checks itself: an estimate before its trigger by more than the tolerance means the lock
 * is late (it re-acquires at once, that frame unmatched); eight matched frames all 0.9 spacing or more after
 * their triggers mean it is early (re-acquires); three frames in a row without their trigger and it re-acquires.
 *
 * Times on different bases are never compared: a report on GPS time (LOCKED, HOLDOVER) and an estimate on the
 * host base (FREE) neither acquire nor check the lock; when the reports change base the next frame is tied by
 * its count alone.
 *
 * Flags: a frame that ends without a trigger while reports come and the matcher is locked (frames_without_trigger),
 * and every trigger passed over between two matched frames (triggers_without_frame: the camera missed it or its
 * frame was lost), but for one per unmatched frame between them whose report had not come when it was decided
 * (that frame may have been the trigger's: its report came late or was lost); an unmatched frame whose report was
 * there but did not fit the camera clock is no trigger's (the camera took it on its own).
 *
 * Acquiring costs the frames it is acquired on nothing: the matcher keeps the last CAMERA_MATCH_HELD frames
 * that stayed unmatched while acquiring, and when a frame acquires the lock, each of them is tied back from it
 * by count and camera clock (trigger_tie, towards lower seqs; its estimate checked as at acquisition: not before
 * its trigger by more than the tolerance, less than 0.9 spacing after it). The caller that held those frames
 * back (camera_matcher_holds) takes their triggers with camera_matcher_take_resolved.
 */
enum { CAMERA_MATCH_NONE = 0, CAMERA_MATCH_SEQ = 1, CAMERA_MATCH_TIME = 2, CAMERA_MATCH_WAIT = 3 };

#define CAMERA_MATCH_RESIDUALS 8
#define CAMERA_MATCH_HELD 4

/* an earlier frame's trigger found when a later frame acquired the lock */
typedef struct camera_match_resolved {
    uint64_t frame_id;
    camera_trigger_t trigger;
} camera_match_resolved_t;

typedef struct camera_match_frame {
    uint64_t frame_id;     /* GVSP block id as sent (16-bit ids wrap 65535 -> 1) */
    int64_t  t_dev_ns;     /* camera timestamp of the exposure start, ns of the camera clock */
    int64_t  t_est_ns;     /* estimated exposure start on the rig time base (passive sync or PTP) */
    int8_t   t_est_sync;   /* its sync state (FREE: host base; LOCKED/HOLDOVER: GPS), compared with the reports' */
} camera_match_frame_t;

typedef struct camera_matcher {
    camera_triggers_t triggers;
    int64_t tolerance_ns;
    int     locked;
    int     misses;                  /* frames in a row without their trigger while locked */
    int     have_frame;              /* a frame has been seen: frame_n counts on from last_frame_id */
    int     clock_stepped;           /* the anchor's camera time is on the camera clock before a step */
    int     anchor_stale;            /* the reports changed time base (FREE <-> GPS): the anchor's time is on the old */
    uint64_t last_frame_id;
    int64_t frame_n;                 /* unwrapped frame count of the last frame */
    int     have_prev;               /* acquisition: the last unmatched frame */
    camera_match_frame_t prev;
    int64_t prev_n;
    int64_t a_n, a_t_dev_ns, a_seq, a_t_ns;   /* anchor: the last matched frame and its trigger */
    int64_t a_board_t_dev;                    /* the anchor trigger's board timer ticks */
    int8_t  a_sync;                  /* the anchor trigger's sync */
    int64_t unmatched_since_anchor;  /* frames that arrived unmatched after the anchor */
    int64_t unknown_since_anchor;    /* ... of which the report their count gave had not come */
    int64_t seq_floor;               /* a frame takes a seq above this (-1: any) */
    int64_t last_claimed_seq;        /* for counting triggers without a frame (-1: none yet) */
    int64_t resid_ns[CAMERA_MATCH_RESIDUALS]; /* estimate - trigger time of the last matched frames */
    int     n_resid;
    camera_match_frame_t held[CAMERA_MATCH_HELD]; /* frames left unmatched while acquiring, oldest first */
    int64_t held_n[CAMERA_MATCH_HELD];
    int n_held;
    camera_match_resolved_t resolved[CAMERA_MATCH_HELD]; /* held frames tied back at the last acquisition */
    int n_resolved;
    /* counters since start */
    int64_t matched_by_seq, matched_by_time, matched_back, frames_without_trigger, triggers_without_frame, relocks;
    /* reports and frames refused for times or seqs beyond +-2^61 (corrupt messages: never matched) */
    int64_t triggers_rejected, frames_rejected;
} camera_matcher_t;

void camera_matcher_init(camera_matcher_t *m, int64_t tolerance_ns);
/* the camera's block ids (and clock) may have started over (a reconnect): acquire again by time */
void camera_matcher_unlock(camera_matcher_t *m);
/* the camera clock stepped but its block ids go on (PTP relock): the next frame is tied by its count alone */
void camera_matcher_clock_stepped(camera_matcher_t *m);
void camera_matcher_add_trigger(camera_matcher_t *m, const camera_trigger_t *trig);
/*
 * The trigger of frame f. Returns CAMERA_MATCH_SEQ or CAMERA_MATCH_TIME with *out filled, CAMERA_MATCH_WAIT when
 * the frame's report may still come (call again, with the same frame, after more reports; nothing is committed),
 * or CAMERA_MATCH_NONE. With final set, WAIT is never returned: the frame is decided (NONE counts it in
 * frames_without_trigger when there are reports). Call it for every frame, in order.
 */
int camera_matcher_frame(camera_matcher_t *m, const camera_match_frame_t *f, int final, camera_trigger_t *out);
/* whether an unmatched frame may still be tied back by a later acquisition (it is among the held ones) */
int camera_matcher_holds(const camera_matcher_t *m, uint64_t frame_id);
/* the held frames tied back at the last acquisition (up to max of them, oldest first); forgets them */
int camera_matcher_take_resolved(camera_matcher_t *m, camera_match_resolved_t *out, int max);

/*
 * PTP (IEEE 1588). A PTP slave camera stamps its frames on its master's
 * timescale. PTP's own timescale is TAI, counted from the PTP epoch
 * (1970-01-01 00:00:00 TAI), and GPS time runs 19 s behind TAI, counted from
 * the GPS epoch (1980-01-06 00:00:00 UTC = 315964800 s of Unix time, when
 * TAI - UTC was 19 s). So GPS ns = PTP ns - (315964800 + 19) s. A master run
 * on an arbitrary (ARB) timescale set to GPS time needs no conversion.
 */
enum { CAMERA_PTP_TAI = 0, CAMERA_PTP_GPS = 1 };
#define CAMERA_PTP_TAI_MINUS_GPS_NS ((315964800LL + 19LL) * 1000000000LL)

/* camera timestamp in ns on the master's timescale -> GPS ns since the GPS epoch */
int64_t camera_ptp_to_gps_ns(int64_t t_ptp_ns, int timescale);

/*
 * Classifies a PTP status as the camera reports it (SFNC PtpStatus,
 * GevIEEE1588Status, Allied Vision PtpStatus; case-insensitive): 1 for a
 * locked slave ("Slave"), 0 for anything else (Master, Listening,
 * Uncalibrated, Passive, PreMaster, Disabled, Off, Initializing, Faulty,
 * Error, unknown, NULL).
 */
int camera_ptp_status_is_slave(const char *status);

/*
 * Whether a frame may take its PTP time: the camera was a slave at every
 * status poll since slave_since_ns (host time of the first poll of the
 * current run of Slave readings, 0 when the last poll was not Slave) and at
 * the poll that follows the frame's arrival (slave_now). A frame counts as
 * exposed inside the run when its first packet arrived (t_arrival_host_ns) at
 * least exposure_ns + guard_ns after the run's first Slave reading. 1: PTP.
 */
int camera_ptp_frame_in_slave_run(int slave_now, int64_t slave_since_ns, int64_t t_arrival_host_ns,
                                  int64_t exposure_ns, int64_t guard_ns);

/* Mono12Packed (GigE Vision: 2 pixels in 3 bytes) -> 16-bit values; returns pixels written */
size_t camera_unpack_mono12packed(const uint8_t *in, size_t in_len, uint16_t *out, size_t npix);

#ifdef __cplusplus
}
#endif
#endif
