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

/* Mono12Packed (GigE Vision: 2 pixels in 3 bytes) -> 16-bit values; returns pixels written */
size_t camera_unpack_mono12packed(const uint8_t *in, size_t in_len, uint16_t *out, size_t npix);

#ifdef __cplusplus
}
#endif
#endif
