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

void camera_frame_ids_reset(camera_frame_ids_t *f);
/* returns the number of frames missing right before this id (0 normally, -1 for a duplicate/backwards id) */
int64_t camera_frame_ids_update(camera_frame_ids_t *f, uint64_t frame_id);

/* triggers reported by the sync board (TRIGGER channel), kept for matching frames to them */
typedef struct camera_trigger {
    int64_t trigger_seq;
    int64_t t_ns;          /* trigger instant on the rig time base */
    int8_t  sync;
    float   t_sigma_ns;
} camera_trigger_t;

#define CAMERA_TRIGGERS_KEPT 256

typedef struct camera_triggers {
    camera_trigger_t ring[CAMERA_TRIGGERS_KEPT];
    int64_t n;             /* triggers added since start */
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
