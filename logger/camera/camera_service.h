/* camera_service: rigsync-camera's state, split by job, and the functions its files share (internal header). */
#ifndef CAMERA_SERVICE_H
#define CAMERA_SERVICE_H

#include "camera_frames.h"
#include "camera_png.h"
#include "camera_time.h"

#include "rs_clock.h"
#include "rs_service.h"
#include "rs_timebase.h"

#include "rigsync_image_t.h"

#include <arv.h>
#include <lcm/lcm.h>

#include <stdint.h>

#define CAM_MAX_EXTRA 32
#define CAM_PENDING_MAX 8
#define CAM_BURST_FRAMES 2              /* frames final together leave this many at a time ... */
#define CAM_BURST_GAP_NS 100000000LL    /* ... this far apart (camera_stream.c) */
#define CAM_PTP_MIN_POLL_NS 20000000LL  /* a waiting frame gets a poll right away, but polls are 20 ms apart at least */
#define CAM_LATCH_PERIOD_NS 250000000LL /* the timestamp counter is latched four times a second */
#define CAM_SILENT_NS 3000000000LL       /* free-running and no frame this long: is the camera still there? */
#define CAM_REOPEN_AFTER_LOSS_NS 1000000000LL /* a lost camera is looked for again this long after the loss */

enum { CAM_PTP_OFF = 0, CAM_PTP_AUTO = 1, CAM_PTP_REQUIRE = 2 };

/* the camera's own options (camera_options.c); --lcm and --channel are the core's */
typedef struct cam_config {
    const char *camera_id;     /* NULL: first camera found */
    const char *pixel_format;  /* NULL: leave as is */
    int roi[4];                /* x, y, w, h; w == 0: full sensor */
    double exposure_us;        /* < 0: leave; NAN with exposure_auto */
    int exposure_auto;
    double gain_db;            /* NAN: leave */
    double fps;                /* > 0 free-running at this rate */
    const char *trigger;       /* e.g. Line1 */
    int encoding;              /* RIGSYNC_IMAGE_T_ENCODING_RAW / _PNG */
    int png_level;             /* zlib level for PNG */
    int packet_size;           /* 0: negotiate */
    int64_t bandwidth_bytes_s; /* StreamBytesPerSecond where the camera has it; 0: leave */
    int n_buffers;
    int64_t trigger_tolerance_ns;
    int64_t trigger_wait_ns;   /* how long a frame waits for its trigger report */
    int64_t trigger_hold_ns;   /* while acquiring: how long a frame without trigger waits to be tied back */
    int packet_socket;         /* use Aravis' packet-socket receiver (less CPU, later system timestamps) */
    int ptp_mode;              /* CAM_PTP_OFF, _AUTO, _REQUIRE */
    int ptp_timescale;         /* CAMERA_PTP_TAI (PTP's own) or CAMERA_PTP_GPS (a master on an ARB GPS timescale) */
    int64_t ptp_poll_ns;       /* period of the PTP status poll */
    int64_t ptp_guard_ns;      /* a frame's exposure must start this long after the first Slave reading */
} cam_config_t;

/* stream counters of earlier connections (Aravis' restart with each stream) */
typedef struct cam_totals {
    char names[CAM_MAX_EXTRA][40];
    int64_t base[CAM_MAX_EXTRA];
    int64_t now[CAM_MAX_EXTRA];
    int n;
} cam_totals_t;

/* one connection to the camera (camera_device.c) */
typedef struct cam_device {
    ArvCamera *camera;
    ArvStream *stream;         /* NULL: not connected */
    int event_fd;              /* eventfd: Aravis' stream thread says "new buffer" or "control lost" here */
    volatile gint control_lost;
    char device_id[128];
    int ever_opened;
    int64_t last_frame_mono_ns;
    double exposure_us;
    double gain_db;
    int exposure_is_auto;
    double tick_hz;            /* camera timestamp ticks per second */
    cam_totals_t totals;
} cam_device_t;

/* the camera's timestamp latch, feeding the passive sync (camera_latch.c) */
typedef struct cam_latch {
    const char *cmd;           /* latch command feature, NULL when the camera has none */
    const char *value;
    int64_t next_ns;
    int64_t latches;
    int64_t errors;
    int64_t rejected;          /* latches dropped for a slow round trip */
    int since_open;            /* the clock model holds a latch of this connection */
    int64_t min_rtt_ns;
    int64_t pair_dev_ns;       /* the accepted latch with the shortest round trip since the last HEALTH, */
    int64_t pair_host_ns;      /* logged in HEALTH (timestamp_latch_*) for the offline re-fit of the clock */
    int64_t pair_rtt_ns;       /* 0: none since the last HEALTH */
} cam_latch_t;

/* IEEE 1588 on the camera (camera_ptp.c): feature names on this camera, NULL where it has none */
typedef struct cam_ptp {
    const char *status_feature;
    const char *latch_feature;
    const char *offset_feature;
    int slave;                 /* the last poll read Slave */
    int64_t slave_since_ns;    /* host time of the first Slave reading of the current run, 0: not a slave */
    int64_t next_poll_ns;      /* 0 until the poll at connect is done */
    int64_t last_poll_ns;      /* host time the last poll started */
    int64_t offset_ns;         /* last PtpOffsetFromMaster, ns */
    int offset_valid;
    char status[32];           /* last status read, "" before any */
    int64_t frames;            /* frames stamped with their PTP time */
    int64_t fallback_frames;   /* frames stamped by passive sync while PTP is on but the camera no slave */
    int64_t losses;            /* Slave -> not Slave transitions */
    int64_t poll_errors;
} cam_ptp_t;

/*
 * A frame whose time is not final yet (it holds its Aravis buffer): it waits for its TRIGGER report until a
 * deadline, and a PTP candidate for the first status poll after its arrival. Frames go through the trigger
 * matcher in order and leave the queue in order.
 */
typedef struct cam_pending {
    ArvBuffer *buf;
    rigsync_image_t m;         /* complete but for its times and seq */
    camera_frame_time_t time;
    char pfname[32];
    int64_t trigger_deadline_ns; /* waits for its report until then (host monotonic); 0: does not wait */
    int trigger_decided;       /* the matcher has decided its trigger (or that it has none) */
    int acquiring;             /* decided without a trigger while the matcher was acquiring */
    int held;                  /* ... and held until hold_until_ns for a later acquisition to tie it back */
    int64_t hold_until_ns;
    int polled;                /* poll holds the first PTP status poll after its arrival */
    camera_ptp_poll_state_t poll;
} cam_pending_t;

/* what happened to the frames (camera_stream.c) */
typedef struct cam_counters {
    int64_t published;
    int64_t incomplete;        /* buffers that arrived with a status other than SUCCESS: dropped */
    int64_t publish_errors;
    int64_t png_ns_total;      /* CPU time spent encoding PNG, ns */
    int64_t bytes_published;
    int64_t largest_bytes;     /* the largest frame message published, bytes */
    int64_t trigger_matched;   /* frames timed by the sync board's trigger report */
    int64_t trigger_unmatched; /* frames that found none while triggers were coming */
    int64_t trigger_unmatched_acquiring; /* ... of which while the matcher was acquiring (start, relock) */
    int64_t trigger_tied_back;           /* frames held while acquiring and tied to their trigger by a later frame */
    int64_t triggered_before_reports;    /* --trigger: frames published before any TRIGGER report came */
} cam_counters_t;

/* the driver's state: the core allocates it zeroed */
typedef struct cam {
    cam_config_t cfg;
    int cfg_ready;             /* cfg holds the defaults (set at the first option, or at init) */
    rs_service_t *svc;
    lcm_t *lcm;                /* the core's */
    rs_clock_t *clock;         /* the core's: camera clock (ns) -> host CLOCK_MONOTONIC */
    const rs_timebase_t *timebase; /* the core's: host -> GPS from PPS */
    char *open_err;            /* while open runs: where a failure is said (the core logs it) */
    size_t open_errlen;
    int latch_timer, wake_timer; /* the core's timer ids, -1: none */
    int64_t wake_at_ns;        /* when wake_timer fires */
    int64_t lost_at_ns;        /* when the camera was last lost, 0: never */
    cam_device_t dev;
    cam_latch_t latch;
    cam_ptp_t ptp;
    camera_png_t png;
    camera_frame_ids_t ids;
    camera_matcher_t trigger_match;     /* the board's reports, and which frame took which (by sequence) */
    int64_t last_trigger_rx_ns;
    cam_pending_t pending[CAM_PENDING_MAX];
    int n_pending;
    int64_t release_resume_ns; /* a burst of final frames goes on from then (host monotonic) */
    cam_counters_t count;
    int rx_short_warned; /* the receivers' buffers were found too small for a frame (warned once) */
} cam_t;

/* camera_options.c: the option table for the core's command line, each option's value, the final check */
extern const rs_option_t cam_options[];
void cam_config_defaults(cam_config_t *cfg);
int  cam_config_option(cam_config_t *cfg, const char *name, const char *value); /* 0, or -1 said on stderr */
int  cam_config_check(const cam_config_t *cfg);                                 /* 0, or -1 said on stderr */

/* camera_device.c: the event fd (once, at init: 0, or -1 said); opens and configures the camera: RS_OPEN_OK
 * streaming, RS_OPEN_RETRY later, RS_OPEN_FATAL a configuration error (c->open_err says which) */
int  cam_device_init(cam_t *c);
int  cam_device_open(cam_t *c);
void cam_device_close(cam_t *c);
void cam_device_read_exposure_gain(cam_t *c);
/* whether the connection is gone (control lost, or no frames for 3 s while free-running and no answer): 1 with
 * why filled */
int  cam_device_lost(cam_t *c, int64_t now_ns, char *why, size_t len);
/* a failed step of open: says what and where into c->open_err */
void cam_open_fail(cam_t *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
void cam_totals_read(cam_t *c);
int64_t cam_totals_get(const cam_t *c, const char *name);

/* camera_latch.c: finds the latch features at connect; latches the counter into the passive sync */
void cam_latch_find(cam_t *c);
void cam_latch_take(cam_t *c);

/* camera_ptp.c: finds and turns on PTP at connect (0 ok, -2 --ptp require unmet); polls its state */
int  cam_ptp_setup(cam_t *c);
void cam_ptp_poll(cam_t *c);
/* whether a poll is due: periodic, and soon after a frame that waits for it; when the next one is due */
int  cam_ptp_poll_due(const cam_t *c, int64_t now_ns);
int64_t cam_ptp_next_due(const cam_t *c);

/* camera_stream.c: the buffers the stream has ready (on the event fd); each becomes a frame, published in order */
void cam_frames_take(cam_t *c);
/* a PTP status poll happened: the waiting candidates that arrived before it take its state */
void cam_frames_on_poll(cam_t *c, const camera_ptp_poll_state_t *poll);
/* a TRIGGER report came in: the frames waiting for theirs try again */
void cam_frames_on_trigger(cam_t *c);
/* publishes the frames whose time is final (force: all of them, the waits given up) */
void cam_frames_release(cam_t *c, int64_t now_ns, int force);
/* the service stops: the waiting frames get the reports that come within their wait and their PTP poll, then
 * all go out */
void cam_frames_finish(cam_t *c);
/* the earliest trigger deadline in the queue, INT64_MAX when none */
int64_t cam_frames_next_deadline(const cam_t *c);
/* whether a frame in the queue waits for a PTP poll */
int  cam_frames_wait_for_poll(const cam_t *c);

/* camera_health.c: the driver's part of HEALTH (status, counters, extras by name) */
void cam_health(rs_service_t *svc, void *state, char *status, size_t len);

#endif
