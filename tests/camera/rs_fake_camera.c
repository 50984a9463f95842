/* rs_fake_camera: a GigE Vision fake camera (libaravis ArvGvFakeCamera) whose frames and timestamps the tests know. */
/*
 * Every frame carries a counter burnt into its pixels and a camera timestamp
 * this program sets from its own simulated tick clock, and one line per frame
 * goes to the truth file so that tests can check pixels and times exactly:
 *
 *   pixel (x, y) of frame n = (x + 3 * y + 7 * n) & 0xff  (Mono8; other formats: the same bytes)
 *   bytes 0..7 of row 0      = n, little-endian uint64 (overwrites the pattern there)
 *   with --scene FILE.pgm   : the scene's pixels instead (a rendered tag scene), cropped to the ROI
 *
 * --latch adds GevTimestampControlLatch / GevTimestampValue to the fake's GenICam (the GigE Vision
 * bootstrap timestamp registers 0x944, 0x948/0x94C): writing the latch bit copies this program's tick
 * clock into the value registers, as the Manta does, so the service can read the counter directly.
 *
 * --ptp makes it an IEEE 1588 slave camera, its PTP features added to the fake's GenICam at runtime (category
 * PtpControl; registers 0x8000..0x800C of the fake's memory, which nothing else uses), named as --ptp-style says:
 *   sfnc (default): PtpEnable, PtpStatus, PtpDataSetLatch, PtpOffsetFromMaster; PTP on from power-up;
 *   gev:  GevIEEE1588, GevIEEE1588Status, GevIEEE1588DataSetLatch, GevIEEE1588OffsetFromMaster; off at power-up;
 *   avt:  PtpMode (Off/Slave/Master/Auto) and a live PtpStatus (Allied Vision; no latch, no offset); Off.
 * A camera turned on locks 300 ms later (Uncalibrated until then, its clock free-running as without --ptp,
 * then stepped onto its master's time). While it is a slave its clock runs on its master's timescale,
 * TAI: the truth GPS time + (315964800 + 19) s, 1 GHz, so the timestamp of a frame is its true exposure start
 * on TAI. Truth GPS time = host CLOCK_MONOTONIC + (REALTIME - MONOTONIC at start) - 315964800 s + 18 s (a host
 * on GPS time; TAI - UTC = 37 s). --ptp-drop-at S --ptp-drop-for S take the master away S seconds after the
 * first frame: PtpStatus reads Listening and the clock free-runs from where it was at skew_ppm (holdover),
 * then steps back onto TAI when the master returns. PtpDataSetLatch latches the status and offset read
 * afterwards, as SFNC says. --ptp-truth FILE: counter t_exposure_start_gps_ns slave(1/0) per frame.
 *
 * Triggered by the sync board (--trigger-times FILE, the truth the board simulator sb_sim_pty writes: seq,
 * GPS ns, host ns of each trigger edge). With the camera in hardware trigger mode on Line0 (FrameStart,
 * TriggerMode On, TriggerSource Line0: `rigsync-camera --trigger Line0`), Line0 is wired to the board: each
 * trigger edge exposes one frame starting on it, and the camera takes no frame of its own (a thread watches the
 * file and fires the fake's FrameStart through its software trigger, then puts the source back to Line0);
 * --spurious-after SEQ: a glitch on the line 300 ms after trigger SEQ exposes a frame that no trigger reported.
 * Free-running instead: a frame's exposure starts on the newest trigger whose exposure has ended and that no
 * frame took (older ones are missed: triggers without a frame), else it runs on its own.
 * --skip-trigger SEQ: the camera misses that trigger (no frame on it).
 * --drop-frame N: frame N (its counter) is exposed and stamped as usual (its truth line written) but lost in
 * transport: every GVSP packet of its block is dropped, resends too (the host never sees that block id).
 *
 * A moving rig (--scene-list FILE, lines "t_mid_exposure_host_ns path.pgm" that a renderer appends, each view
 * rendered from the camera's pose at that instant, the size of --scene): each free-running frame takes the listed
 * view nearest its natural mid-exposure (within 400 ms), exposes around the view's instant and serves its pixels;
 * without one it shows --scene's pixels (the rig's first view) at its natural time until a view was served, a
 * blank grey frame afterwards (never a view of another instant). Views passed over, frames without a view and
 * views that cannot be read (a blank frame too) are counted.
 *
 * The camera clock (without --ptp): ticks at 1 GHz nominal (the Manta's PTP models), running
 * skew_ppm fast against the host CLOCK_MONOTONIC, from tick_offset at start;
 * the timestamp is latched at the START of exposure like the Manta's, and the
 * exposure ends when the frame has been filled (read out), right before it is sent.
 * Truth line: counter frame_id t_dev_ticks t_exposure_start_mono_ns exposure_us width height
 *
 * Packet loss and resend: Aravis' fake drops packets on request (gvsp-lost-ratio) but ignores
 * PACKETRESEND_CMD. This program interposes glib's g_socket_send_to and g_socket_receive_message
 * (calls from libaravis bind to the executable's definitions first): it keeps the GVSP packets of the
 * last frames, drops each packet (first sends and resends alike) with the probability asked for, and
 * answers resend requests from that cache, as a real camera does.
 */
#define _GNU_SOURCE
#include <arv.h>

#include <dlfcn.h>
#include <pthread.h>

#include <errno.h>
#include <getopt.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef struct fake_state {
    uint64_t counter;         /* frames filled so far */
    uint8_t *scene;           /* --scene: an 8-bit grey image served instead of the pattern (NULL: pattern) */
    int scene_w, scene_h;
    double skew_ppm;          /* camera clock rate error against host, ppm */
    int64_t tick_offset;      /* camera ticks at t0 */
    int64_t t0_mono_ns;       /* host CLOCK_MONOTONIC at start */
    FILE *truth;
    /* --ptp */
    int ptp;
    int64_t tai_minus_mono_ns; /* truth: TAI = host CLOCK_MONOTONIC + this */
    double drop_at_s, drop_for_s;
    int64_t drop_start_ns, drop_end_ns; /* host CLOCK_MONOTONIC; 0 until the first frame sets them */
    int ptp_style;             /* RS_PTP_SFNC, _GEV, _AVT */
    int64_t lock_at_ns;        /* host time the camera locks onto its master, 0 while PTP is off */
    FILE *ptp_truth;
    /* --trigger-times: the sync board simulator's triggers (seq gps_ns host_ns lines), exposures start on them */
    FILE *trig;
    int64_t trig_host_ns[64];
    int trig_n;
    long long skip_trigger;    /* --skip-trigger: this board seq never exposes a frame (the camera missed it) */
    /* --scene-list: views of a moving rig, one per frame at its mid-exposure (host ns) */
    FILE *slist;
    uint8_t *scene0; /* --scene's pixels, kept: a frame without a view shows them */
#define RS_VIEWS 16
    struct {
        int64_t t_mid;
        char path[512];
    } views[RS_VIEWS]; /* listed views not served yet, oldest first */
    int view_n;
    uint64_t slist_served, slist_skipped, slist_unreadable, slist_missing;
    long long drop_frame;      /* --drop-frame: this counter's block is lost in transport (-1: none) */
    pthread_mutex_t trig_lock; /* the trigger file and ring: the line thread and the fill */
    int line_armed;            /* Line0: an edge fired FrameStart, its frame not filled yet */
    int64_t line_t_start;      /* ... its exposure start (host ns) */
    long long spurious_after;  /* --spurious-after: a glitch 300 ms after this seq (-1: none) */
    int64_t spurious_at_ns;
} fake_state_t;

static void fake_drop_block(uint16_t block_id);
static ArvFakeCamera *rs_camera(void);

/* --scene-list: the listed view nearest this frame's natural mid-exposure (now - exposure / 2, the fill starting
   when the frame is due; a loaded machine wakes the fake late), if within 400 ms: waits for its exposure's end (when it lies ahead), reads its pixels and
   returns 1 with its exposure start (host ns). Else the frame shows --scene's pixels (the rig's first view) at its
   natural time (counted) and 0 is returned */
static int fake_next_view(fake_state_t *st, int64_t exposure_ns, int64_t *t_start)
{
    char line[600], path[512];
    long long t_mid;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int64_t now = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
    while (fgets(line, sizeof(line), st->slist)) {
        if (sscanf(line, "%lld %511s", &t_mid, path) != 2)
            continue;
        if (st->view_n == RS_VIEWS) {
            memmove(st->views, st->views + 1, (RS_VIEWS - 1) * sizeof(st->views[0]));
            st->view_n--;
        }
        st->views[st->view_n].t_mid = t_mid;
        snprintf(st->views[st->view_n].path, sizeof(st->views[0].path), "%s", path);
        st->view_n++;
    }
    clearerr(st->slist);
    int64_t natural = now - exposure_ns / 2;
    int best = -1;
    for (int i = 0; i < st->view_n; i++)
        if (best < 0 || llabs(st->views[i].t_mid - natural) < llabs(st->views[best].t_mid - natural))
            best = i;
    size_t npx = (size_t)st->scene_w * (size_t)st->scene_h;
    if (best < 0 || llabs(st->views[best].t_mid - natural) > 400000000LL) {
        /* before the first view the rig stands still at its first pose (--scene); later no view is a blank frame,
           never a view of another instant */
        if (st->slist_served)
            memset(st->scene, 128, npx);
        else
            memcpy(st->scene, st->scene0, npx);
        st->slist_missing++;
        return 0;
    }
    st->slist_served++;
    int64_t mid = st->views[best].t_mid;
    snprintf(path, sizeof(path), "%s", st->views[best].path);
    st->slist_skipped += (uint64_t)best;
    memmove(st->views, st->views + best + 1, (size_t)(st->view_n - best - 1) * sizeof(st->views[0]));
    st->view_n -= best + 1;
    int64_t t_end = mid + exposure_ns / 2;
    struct timespec wake = {.tv_sec = t_end / 1000000000LL, .tv_nsec = t_end % 1000000000LL};
    if (t_end > now)
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &wake, NULL) == EINTR) {
        }
    FILE *f = fopen(path, "rb");
    int w = 0, h = 0, maxval = 0;
    if (!f || fscanf(f, "P5 %d %d %d", &w, &h, &maxval) != 3 || w != st->scene_w || h != st->scene_h || maxval != 255 ||
        fgetc(f) == EOF || fread(st->scene, 1, npx, f) != npx) {
        memset(st->scene, 128, npx);
        st->slist_unreadable++;
    }
    if (f)
        fclose(f);
    *t_start = mid - exposure_ns / 2;
    return 1;
}

/* the newest trigger whose exposure has ended by t_end (host ns) and that no frame took yet; older ones were
   missed. Returns 1 and its host time; 0 when there is none (the frame is free-running) */
/* the trigger file's new lines into the ring (st->trig_lock held) */
static void fake_read_triggers(fake_state_t *st)
{
    char line[128];
    long long seq, gps, host;
    while (fgets(line, sizeof(line), st->trig)) {
        if (sscanf(line, "%lld %lld %lld", &seq, &gps, &host) != 3 || seq == st->skip_trigger)
            continue;
        if (seq == st->spurious_after)
            st->spurious_at_ns = host + 300000000LL;
        if (st->trig_n == 64) {
            memmove(st->trig_host_ns, st->trig_host_ns + 1, 63 * sizeof(int64_t));
            st->trig_n--;
        }
        st->trig_host_ns[st->trig_n++] = host;
    }
    clearerr(st->trig);
}

static int fake_take_trigger(fake_state_t *st, int64_t t_end, int64_t exposure_ns, int64_t *t_start)
{
    fake_read_triggers(st);
    int best = -1;
    for (int i = 0; i < st->trig_n; i++)
        if (st->trig_host_ns[i] + exposure_ns <= t_end)
            best = i;
    if (best < 0)
        return 0;
    *t_start = st->trig_host_ns[best];
    memmove(st->trig_host_ns, st->trig_host_ns + best + 1, (size_t)(st->trig_n - best - 1) * sizeof(int64_t));
    st->trig_n -= best + 1;
    return 1;
}

#define RS_PTP_REG_ENABLE 0x8000
#define RS_PTP_REG_STATUS 0x8004
#define RS_PTP_REG_LATCH 0x8008
#define RS_PTP_REG_OFFSET 0x800c
enum { RS_PTP_DISABLED = 3, RS_PTP_LISTENING = 4, RS_PTP_UNCALIBRATED = 8, RS_PTP_SLAVE = 9 };
enum { RS_PTP_SFNC = 0, RS_PTP_GEV = 1, RS_PTP_AVT = 2 };
#define RS_PTP_LOCK_DELAY_NS 300000000LL
#define RS_TAI_MINUS_GPS_NS ((315964800LL + 19LL) * 1000000000LL)

static volatile sig_atomic_t fake_stop = 0;

static void on_signal(int sig)
{
    (void)sig;
    fake_stop = 1;
}

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* is the (PTP) camera a slave of its master at this host time? (the master is away during the drop) */
static int fake_ptp_master_away(const fake_state_t *st, int64_t t_mono_ns)
{
    int64_t d0 = __atomic_load_n(&st->drop_start_ns, __ATOMIC_ACQUIRE);
    int64_t d1 = __atomic_load_n(&st->drop_end_ns, __ATOMIC_ACQUIRE);
    return d0 > 0 && t_mono_ns >= d0 && t_mono_ns < d1;
}

/* has the camera locked onto its master by this host time (PTP on, 300 ms before)? */
static int fake_ptp_locked(const fake_state_t *st, int64_t t_mono_ns)
{
    int64_t lock_at = __atomic_load_n(&st->lock_at_ns, __ATOMIC_ACQUIRE);
    return lock_at > 0 && t_mono_ns >= lock_at;
}

static int fake_ptp_slave(const fake_state_t *st, int64_t t_mono_ns)
{
    return fake_ptp_locked(st, t_mono_ns) && !fake_ptp_master_away(st, t_mono_ns);
}

static int64_t fake_ticks_at(const fake_state_t *st, int64_t t_mono_ns)
{
    if (st->ptp && fake_ptp_locked(st, t_mono_ns)) {
        /* on TAI while a slave; free-running at skew_ppm from where it was while the master is away */
        if (!fake_ptp_master_away(st, t_mono_ns))
            return t_mono_ns + st->tai_minus_mono_ns;
        int64_t d0 = __atomic_load_n(&st->drop_start_ns, __ATOMIC_ACQUIRE);
        return d0 + st->tai_minus_mono_ns + (int64_t)((double)(t_mono_ns - d0) * (1.0 + st->skew_ppm * 1e-6));
    }
    double dt = (double)(t_mono_ns - st->t0_mono_ns);
    return st->tick_offset + (int64_t)(dt * (1.0 + st->skew_ppm * 1e-6));
}

static void fake_fill(ArvBuffer *buffer, void *data, guint32 exposure_time_us, guint32 gain, ArvPixelFormat pixel_format)
{
    fake_state_t *st = data;
    (void)gain;
    int64_t t_view = 0;
    int have_view = st->slist && st->scene && fake_next_view(st, (int64_t)exposure_time_us * 1000, &t_view);
    uint64_t n = st->counter++;
    size_t size = 0;
    /* the size Aravis reports is what was received so far (0 here): the buffer holds the whole payload */
    uint8_t *p = (uint8_t *)arv_buffer_get_data(buffer, &size);
    gint width = arv_buffer_get_image_width(buffer);
    gint height = arv_buffer_get_image_height(buffer);
    if (!p || width <= 0 || height <= 0)
        return;
    size_t stride = ((size_t)width * ARV_PIXEL_FORMAT_BIT_PER_PIXEL(pixel_format) + 7) / 8;
    size = stride * (size_t)height;
    if (st->scene && ARV_PIXEL_FORMAT_BIT_PER_PIXEL(pixel_format) == 8) {
        /* the scene, cropped to the region of interest */
        /* a row at a time (a per-pixel loop took 2-3 ms of CPU a 5 MB frame): the scene's part, zeros
           past its edge */
        gint x0 = arv_buffer_get_image_x(buffer), y0 = arv_buffer_get_image_y(buffer);
        size_t inside = x0 < st->scene_w ? (size_t)(st->scene_w - x0) : 0;
        if (inside > stride)
            inside = stride;
        for (gint y = 0; y < height; y++) {
            uint8_t *row = p + (size_t)y * stride;
            gint sy = y0 + y;
            size_t n_in = sy < st->scene_h ? inside : 0;
            if (n_in)
                memcpy(row, st->scene + (size_t)sy * st->scene_w + x0, n_in);
            memset(row + n_in, 0, stride - n_in);
        }
    } else {
        for (gint y = 0; y < height; y++) {
            uint8_t *row = p + (size_t)y * stride;
            uint8_t base = (uint8_t)(3 * y + 7 * n);
            for (size_t x = 0; x < stride; x++)
                row[x] = (uint8_t)(base + x);
        }
    }
    if (size >= 8)
        for (int i = 0; i < 8; i++)
            p[i] = (uint8_t)(n >> (8 * i));
    /* the readout (filling) is done: the exposure ends now and the leader leaves right after */
    int64_t t_end = mono_ns();
    if (st->ptp && n == 0 && st->drop_for_s > 0) {
        int64_t d0 = t_end + (int64_t)(st->drop_at_s * 1e9);
        __atomic_store_n(&st->drop_end_ns, d0 + (int64_t)(st->drop_for_s * 1e9), __ATOMIC_RELEASE);
        __atomic_store_n(&st->drop_start_ns, d0, __ATOMIC_RELEASE);
    }
    int64_t t_start = t_end - (int64_t)exposure_time_us * 1000;
    if (st->trig) {
        pthread_mutex_lock(&st->trig_lock);
        if (st->line_armed) {
            /* fired by an edge on Line0: the exposure started on it; the source is Line0 again */
            t_start = st->line_t_start;
            st->line_armed = 0;
            arv_fake_camera_write_register(rs_camera(), ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOURCE, 0);
        } else {
            fake_take_trigger(st, t_end, (int64_t)exposure_time_us * 1000, &t_start);
        }
        pthread_mutex_unlock(&st->trig_lock);
    }
    if (have_view)
        t_start = t_view;
    int64_t ticks = fake_ticks_at(st, t_start);
    arv_buffer_set_timestamp(buffer, (guint64)ticks);
    if ((long long)n == st->drop_frame)
        fake_drop_block((uint16_t)arv_buffer_get_frame_id(buffer));
    if (st->truth) {
        fprintf(st->truth, "%llu %llu %lld %lld %u %d %d\n", (unsigned long long)n,
                (unsigned long long)arv_buffer_get_frame_id(buffer), (long long)ticks, (long long)t_start,
                exposure_time_us, width, height);
        fflush(st->truth);
    }
    if (st->ptp_truth) {
        fprintf(st->ptp_truth, "%llu %lld %d\n", (unsigned long long)n,
                (long long)(t_start + st->tai_minus_mono_ns - RS_TAI_MINUS_GPS_NS),
                fake_ptp_slave(st, t_start));
        fflush(st->ptp_truth);
    }
}


/* ---- GVSP loss and resend (see the top of the file) ---- */

#define RESEND_FRAMES 4
#define RESEND_MAX_PACKETS 65536
#define RS_GVBS_TIMESTAMP_CONTROL 0x0944     /* bit 1: latch, bit 0: reset */
#define RS_GVBS_TIMESTAMP_VALUE_HIGH 0x0948
#define RS_GVBS_TIMESTAMP_VALUE_LOW 0x094c
#define RS_GVBS_SCP0_PORT 0x0d00   /* GigE Vision bootstrap: stream channel 0 host port (low 16 bits) */ 

typedef struct resend_frame {
    int used;
    uint16_t block_id;
    uint8_t *bytes;
    size_t len, cap;
    uint32_t *off;   /* RESEND_MAX_PACKETS entries: offset+1 of each packet in bytes, 0 = not kept */
    uint16_t *plen;
} resend_frame_t;

static struct {
    pthread_mutex_t lock;
    double loss;                 /* probability a GVSP packet is dropped */
    uint64_t rng;
    int stream_port;             /* GVSP destination port (from the SCP register) */
    ArvFakeCamera *camera;
    fake_state_t *state;
    uint64_t latches;
    GSocket *gvsp_socket;
    GSocketAddress *stream_address;
    resend_frame_t frames[RESEND_FRAMES];
    int next;
    uint64_t dropped, resent, resend_requests;
    uint64_t ptp_latches;
    int drop_block; /* --drop-frame: the 16-bit block id whose packets are all lost (-1: none) */
    uint64_t frames_dropped;
} rs = {.lock = PTHREAD_MUTEX_INITIALIZER, .rng = 0x9E3779B97F4A7C15ULL, .drop_block = -1};

static ArvFakeCamera *rs_camera(void)
{
    return rs.camera;
}

/*
 * Line0 wired to the board (see the top of the file): while the camera is in hardware trigger mode on Line0, each
 * trigger edge that has happened (its truth line, its host time past) fires FrameStart once, through the fake's
 * software trigger (its source Software until the fill puts Line0 back); a glitch (--spurious-after) likewise.
 */
static void *fake_line_thread(void *arg)
{
    fake_state_t *st = arg;
    while (!fake_stop) {
        usleep(1000);
        ArvFakeCamera *cam = rs_camera();
        if (!cam)
            continue;
        guint32 mode = 0, source = 0;
        arv_fake_camera_read_register(cam, ARV_FAKE_CAMERA_REGISTER_TRIGGER_MODE, &mode);
        arv_fake_camera_read_register(cam, ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOURCE, &source);
        pthread_mutex_lock(&st->trig_lock);
        if (mode == 1 && source == 0 && !st->line_armed) {
            fake_read_triggers(st);
            int64_t now = mono_ns(), t = -1;
            if (st->trig_n > 0 && st->trig_host_ns[0] <= now) {
                t = st->trig_host_ns[0];
                memmove(st->trig_host_ns, st->trig_host_ns + 1, (size_t)(st->trig_n - 1) * sizeof(int64_t));
                st->trig_n--;
            } else if (st->spurious_at_ns > 0 && st->spurious_at_ns <= now) {
                t = st->spurious_at_ns;
                st->spurious_at_ns = 0;
            }
            if (t >= 0) {
                st->line_armed = 1;
                st->line_t_start = t;
                arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOURCE, 1);
                arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOFTWARE, 1);
            }
        }
        pthread_mutex_unlock(&st->trig_lock);
    }
    return NULL;
}

static void fake_drop_block(uint16_t block_id)
{
    pthread_mutex_lock(&rs.lock);
    rs.drop_block = block_id;
    rs.frames_dropped++;
    pthread_mutex_unlock(&rs.lock);
}

static int gvsp_block_dropped(const uint8_t *pkt)
{
    return rs.drop_block >= 0 && ((pkt[2] << 8) | pkt[3]) == rs.drop_block;
}

typedef gssize (*send_to_fn)(GSocket *, GSocketAddress *, const gchar *, gsize, GCancellable *, GError **);
typedef gssize (*recv_msg_fn)(GSocket *, GSocketAddress **, GInputVector *, gint, GSocketControlMessage ***, gint *,
                              gint *, GCancellable *, GError **);

static double rs_uniform(void)
{
    rs.rng ^= rs.rng >> 12;
    rs.rng ^= rs.rng << 25;
    rs.rng ^= rs.rng >> 27;
    return (double)((rs.rng * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}

static send_to_fn real_send_to(void)
{
    static send_to_fn fn;
    if (!fn)
        fn = (send_to_fn)dlsym(RTLD_NEXT, "g_socket_send_to");
    return fn;
}

static resend_frame_t *resend_frame_for(uint16_t block_id, int create)
{
    for (int i = 0; i < RESEND_FRAMES; i++)
        if (rs.frames[i].used && rs.frames[i].block_id == block_id)
            return &rs.frames[i];
    if (!create)
        return NULL;
    resend_frame_t *f = &rs.frames[rs.next];
    rs.next = (rs.next + 1) % RESEND_FRAMES;
    if (!f->off) {
        f->off = calloc(RESEND_MAX_PACKETS, sizeof(*f->off));
        f->plen = calloc(RESEND_MAX_PACKETS, sizeof(*f->plen));
    } else {
        memset(f->off, 0, RESEND_MAX_PACKETS * sizeof(*f->off));
    }
    f->used = 1;
    f->block_id = block_id;
    f->len = 0;
    return f;
}

static void resend_keep(const uint8_t *pkt, size_t len)
{
    uint16_t block_id = (uint16_t)((pkt[2] << 8) | pkt[3]);
    uint32_t packet_id = ((uint32_t)pkt[5] << 16) | ((uint32_t)pkt[6] << 8) | pkt[7];
    if (packet_id >= RESEND_MAX_PACKETS || len > 65535)
        return;
    resend_frame_t *f = resend_frame_for(block_id, 1);
    if (!f->off || !f->plen)
        return;
    if (f->len + len > f->cap) {
        size_t cap = f->cap ? f->cap * 2 : (size_t)8 << 20;
        while (cap < f->len + len)
            cap *= 2;
        uint8_t *nb = realloc(f->bytes, cap);
        if (!nb)
            return;
        f->bytes = nb;
        f->cap = cap;
    }
    memcpy(f->bytes + f->len, pkt, len);
    f->off[packet_id] = (uint32_t)(f->len + 1);
    f->plen[packet_id] = (uint16_t)len;
    f->len += len;
}

static int is_gvsp_to_stream(GSocketAddress *address, const gchar *buffer, gsize size)
{
    if (!rs.camera || size < 8 || !G_IS_INET_SOCKET_ADDRESS(address))
        return 0;
    guint32 port = 0;
    arv_fake_camera_read_register(rs.camera, RS_GVBS_SCP0_PORT, &port);
    rs.stream_port = (int)(port & 0xffff);
    if (g_inet_socket_address_get_port(G_INET_SOCKET_ADDRESS(address)) != rs.stream_port)
        return 0;
    uint8_t content = (uint8_t)buffer[4] & 0x7f;
    return content >= 1 && content <= 3;
}

gssize g_socket_send_to(GSocket *socket, GSocketAddress *address, const gchar *buffer, gsize size,
                        GCancellable *cancellable, GError **error)
{
    if (is_gvsp_to_stream(address, buffer, size)) {
        pthread_mutex_lock(&rs.lock);
        if (rs.gvsp_socket != socket) {
            rs.gvsp_socket = socket;
            if (rs.stream_address)
                g_object_unref(rs.stream_address);
            rs.stream_address = g_object_ref(address);
        }
        resend_keep((const uint8_t *)buffer, size);
        int drop = gvsp_block_dropped((const uint8_t *)buffer) || (rs.loss > 0 && rs_uniform() < rs.loss);
        if (drop)
            rs.dropped++;
        pthread_mutex_unlock(&rs.lock);
        if (drop)
            return (gssize)size;  /* lost on the wire */
    }
    return real_send_to()(socket, address, buffer, size, cancellable, error);
}

/* a GVCP PACKETRESEND_CMD: key 0x42, command 0x0040; block id, first and last packet id */
static void handle_resend(const uint8_t *p, gssize n)
{
    if (n < 20 || p[0] != 0x42 || ((p[2] << 8) | p[3]) != 0x0040)
        return;
    uint16_t block_id = (uint16_t)((p[10] << 8) | p[11]);
    uint32_t first = ((uint32_t)p[13] << 16) | ((uint32_t)p[14] << 8) | p[15];
    uint32_t last = ((uint32_t)p[17] << 16) | ((uint32_t)p[18] << 8) | p[19];
    pthread_mutex_lock(&rs.lock);
    rs.resend_requests++;
    resend_frame_t *f = rs.drop_block == (int)block_id ? NULL : resend_frame_for(block_id, 0);
    GSocket *sock = rs.gvsp_socket;
    GSocketAddress *addr = rs.stream_address;
    for (uint32_t id = first; f && sock && addr && id <= last && id < RESEND_MAX_PACKETS; id++) {
        if (!f->off[id])
            continue;
        if (rs.loss > 0 && rs_uniform() < rs.loss) {
            rs.dropped++;
            continue;
        }
        real_send_to()(sock, addr, (const gchar *)(f->bytes + f->off[id] - 1), f->plen[id], NULL, NULL);
        rs.resent++;
    }
    pthread_mutex_unlock(&rs.lock);
}

/* a GVCP WRITEREG_CMD (0x0082) setting the latch bit of the timestamp control register: latch the clock now,
 * before the fake itself processes the write, so that the following reads return the latched value */
static void handle_latch(const uint8_t *p, gssize n)
{
    if (n < 16 || p[0] != 0x42 || ((p[2] << 8) | p[3]) != 0x0082 || !rs.state || !rs.camera)
        return;
    for (gssize i = 8; i + 8 <= n; i += 8) {
        uint32_t addr = ((uint32_t)p[i] << 24) | ((uint32_t)p[i + 1] << 16) | ((uint32_t)p[i + 2] << 8) | p[i + 3];
        uint32_t value = ((uint32_t)p[i + 4] << 24) | ((uint32_t)p[i + 5] << 16) | ((uint32_t)p[i + 6] << 8) | p[i + 7];
        if (addr == RS_GVBS_TIMESTAMP_CONTROL && (value & 2)) {
            uint64_t ticks = (uint64_t)fake_ticks_at(rs.state, mono_ns());
            arv_fake_camera_write_register(rs.camera, RS_GVBS_TIMESTAMP_VALUE_HIGH, (guint32)(ticks >> 32));
            arv_fake_camera_write_register(rs.camera, RS_GVBS_TIMESTAMP_VALUE_LOW, (guint32)ticks);
            rs.latches++;
        }
    }
}

/* the PTP data set the service reads (after the latch command where the camera has one): status as of now */
static void fake_ptp_latch(void)
{
    if (!rs.state || !rs.state->ptp || !rs.camera)
        return;
    int64_t now = mono_ns();
    guint32 status = __atomic_load_n(&rs.state->lock_at_ns, __ATOMIC_ACQUIRE) == 0 ? RS_PTP_DISABLED
                     : !fake_ptp_locked(rs.state, now)                            ? RS_PTP_UNCALIBRATED
                     : fake_ptp_master_away(rs.state, now)                        ? RS_PTP_LISTENING
                                                                                  : RS_PTP_SLAVE;
    /* a locked slave's offset from its master wanders by a few tens of ns */
    int32_t offset = status == RS_PTP_SLAVE ? (int32_t)(rs_uniform() * 80.0) - 40 : 0;
    arv_fake_camera_write_register(rs.camera, RS_PTP_REG_STATUS, status);
    arv_fake_camera_write_register(rs.camera, RS_PTP_REG_OFFSET, (guint32)offset);
    rs.ptp_latches++;
}

/*
 * GVCP commands to the PTP registers, seen before the fake processes them: a WRITEREG_CMD (0x0082) of the latch
 * command latches the data set; one of the enable register (PtpEnable, GevIEEE1588 true; PtpMode Slave or Auto)
 * turns PTP on: the camera locks RS_PTP_LOCK_DELAY_NS later. Without a latch command (avt) the status is live:
 * every command refreshes it.
 */
static void handle_ptp_command(const uint8_t *p, gssize n)
{
    if (!rs.state || !rs.state->ptp || n < 8 || p[0] != 0x42)
        return;
    pthread_mutex_lock(&rs.lock);
    if (((p[2] << 8) | p[3]) == 0x0082) {
        for (gssize i = 8; i + 8 <= n; i += 8) {
            uint32_t addr = ((uint32_t)p[i] << 24) | ((uint32_t)p[i + 1] << 16) | ((uint32_t)p[i + 2] << 8) | p[i + 3];
            uint32_t v = ((uint32_t)p[i + 4] << 24) | ((uint32_t)p[i + 5] << 16) | ((uint32_t)p[i + 6] << 8) | p[i + 7];
            int on = rs.state->ptp_style == RS_PTP_AVT ? (v == 1 || v == 3) : v != 0;
            if (addr == RS_PTP_REG_ENABLE && on && __atomic_load_n(&rs.state->lock_at_ns, __ATOMIC_ACQUIRE) == 0)
                __atomic_store_n(&rs.state->lock_at_ns, mono_ns() + RS_PTP_LOCK_DELAY_NS, __ATOMIC_RELEASE);
            if (addr == RS_PTP_REG_LATCH)
                fake_ptp_latch();
        }
    }
    if (rs.state->ptp_style == RS_PTP_AVT)
        fake_ptp_latch();
    pthread_mutex_unlock(&rs.lock);
}

gssize g_socket_receive_message(GSocket *socket, GSocketAddress **address, GInputVector *vectors, gint num_vectors,
                                GSocketControlMessage ***messages, gint *num_messages, gint *flags,
                                GCancellable *cancellable, GError **error)
{
    static recv_msg_fn fn;
    if (!fn)
        fn = (recv_msg_fn)dlsym(RTLD_NEXT, "g_socket_receive_message");
    gssize n = fn(socket, address, vectors, num_vectors, messages, num_messages, flags, cancellable, error);
    if (n > 0 && num_vectors > 0 && vectors[0].size >= (gsize)n) {
        handle_resend(vectors[0].buffer, n);
        handle_latch(vectors[0].buffer, n);
        handle_ptp_command(vectors[0].buffer, n);
    }
    return n;
}

/* a binary PGM (P5, maxval 255): the scene our fake serves; returns 0 ok */
static int load_pgm(const char *path, fake_state_t *st)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "rs_fake_camera: cannot read scene %s: %s\n", path, strerror(errno));
        return -1;
    }
    int w = 0, h = 0, maxval = 0;
    if (fscanf(f, "P5 %d %d %d", &w, &h, &maxval) != 3 || w < 8 || h < 8 || w > 16384 || h > 16384 ||
        maxval != 255 || fgetc(f) == EOF) {
        fprintf(stderr, "rs_fake_camera: scene %s is not an 8-bit binary PGM (P5, maxval 255)\n", path);
        fclose(f);
        return -1;
    }
    st->scene = malloc((size_t)w * (size_t)h);
    if (!st->scene || fread(st->scene, 1, (size_t)w * (size_t)h, f) != (size_t)w * (size_t)h) {
        fprintf(stderr, "rs_fake_camera: scene %s is shorter than %dx%d pixels\n", path, w, h);
        fclose(f);
        return -1;
    }
    fclose(f);
    st->scene_w = w;
    st->scene_h = h;
    return 0;
}

/* the PTP features for --ptp, named by style (see the top of the file); registers: see RS_PTP_REG_* */
static void fake_xml_ptp(FILE *f, int style)
{
    const char *enable = style == RS_PTP_GEV ? "GevIEEE1588" : style == RS_PTP_AVT ? "PtpMode" : "PtpEnable";
    const char *status = style == RS_PTP_GEV ? "GevIEEE1588Status" : "PtpStatus";
    const char *latch = style == RS_PTP_GEV ? "GevIEEE1588DataSetLatch" : style == RS_PTP_AVT ? NULL : "PtpDataSetLatch";
    const char *offset = style == RS_PTP_GEV ? "GevIEEE1588OffsetFromMaster"
                         : style == RS_PTP_AVT ? NULL : "PtpOffsetFromMaster";
    static const char *const states[] = {NULL, "Initializing", "Faulty", "Disabled", "Listening", "PreMaster",
                                         "Master", "Passive", "Uncalibrated", "Slave"};
    fprintf(f, "\t<Category Name=\"PtpControl\" NameSpace=\"Standard\">\n");
    fprintf(f, "\t\t<pFeature>%s</pFeature>\n\t\t<pFeature>%s</pFeature>\n", enable, status);
    if (latch)
        fprintf(f, "\t\t<pFeature>%s</pFeature>\n", latch);
    if (offset)
        fprintf(f, "\t\t<pFeature>%s</pFeature>\n", offset);
    fprintf(f, "\t</Category>\n");
    if (style == RS_PTP_AVT) {
        static const char *const modes[] = {"Off", "Slave", "Master", "Auto"};
        fprintf(f, "\t<Enumeration Name=\"%s\" NameSpace=\"Custom\">\n", enable);
        for (int i = 0; i < 4; i++)
            fprintf(f, "\t\t<EnumEntry Name=\"%s\"><Value>%d</Value></EnumEntry>\n", modes[i], i);
        fprintf(f, "\t\t<pValue>RsPtpEnableRegister</pValue>\n\t</Enumeration>\n");
    } else {
        fprintf(f, "\t<Boolean Name=\"%s\" NameSpace=\"Standard\">\n\t\t<pValue>RsPtpEnableRegister</pValue>\n"
                   "\t\t<OnValue>1</OnValue>\n\t\t<OffValue>0</OffValue>\n\t</Boolean>\n", enable);
    }
    fprintf(f, "\t<Enumeration Name=\"%s\" NameSpace=\"Standard\">\n", status);
    for (int i = 1; i <= RS_PTP_SLAVE; i++)
        fprintf(f, "\t\t<EnumEntry Name=\"%s\"><Value>%d</Value></EnumEntry>\n", states[i], i);
    fprintf(f, "\t\t<pValue>RsPtpStatusRegister</pValue>\n\t</Enumeration>\n");
    if (latch)
        fprintf(f, "\t<Command Name=\"%s\" NameSpace=\"Standard\">\n\t\t<pValue>RsPtpLatchRegister</pValue>\n"
                   "\t\t<CommandValue>1</CommandValue>\n\t</Command>\n", latch);
    if (offset)
        fprintf(f, "\t<Integer Name=\"%s\" NameSpace=\"Standard\">\n\t\t<pValue>RsPtpOffsetRegister</pValue>\n"
                   "\t</Integer>\n", offset);
}

/* one 4-byte big-endian register of the fake's memory, uncached (the camera changes it) */
static void fake_xml_register(FILE *f, const char *name, unsigned address, const char *access, const char *sign)
{
    fprintf(f,
            "\t<IntReg Name=\"%s\" NameSpace=\"Custom\">\n\t\t<Address>0x%x</Address>\n\t\t<Length>4</Length>\n"
            "\t\t<AccessMode>%s</AccessMode>\n\t\t<pPort>Device</pPort>\n\t\t<Cachable>NoCache</Cachable>\n"
            "\t\t<Sign>%s</Sign>\n\t\t<Endianess>BigEndian</Endianess>\n\t</IntReg>\n",
            name, address, access, sign);
}

/* where a string first occurs in the first n bytes of text, or NULL */
static const char *find_in(const char *text, size_t n, const char *what)
{
    size_t k = strlen(what);
    for (size_t i = 0; text && i + k <= n; i++)
        if (memcmp(text + i, what, k) == 0)
            return text + i;
    return NULL;
}

/*
 * The fake's own GenICam with our features added (--latch: the timestamp latch, Manta names; --ptp: the PTP
 * features, and their category in Root), written to a temp file; returns its path, NULL on failure.
 */
static char *fake_genicam(int latch, int ptp, int ptp_style)
{
    static const char latch_nodes[] =
        "\t<Command Name=\"GevTimestampControlLatch\" NameSpace=\"Standard\">\n"
        "\t\t<pValue>RsTimestampControlRegister</pValue>\n\t\t<CommandValue>2</CommandValue>\n\t</Command>\n"
        "\t<IntReg Name=\"RsTimestampControlRegister\" NameSpace=\"Custom\">\n"
        "\t\t<Address>0x944</Address>\n\t\t<Length>4</Length>\n\t\t<AccessMode>RW</AccessMode>\n"
        "\t\t<pPort>Device</pPort>\n\t\t<Cachable>NoCache</Cachable>\n\t\t<Sign>Unsigned</Sign>\n"
        "\t\t<Endianess>BigEndian</Endianess>\n\t</IntReg>\n"
        "\t<IntReg Name=\"RsTimestampValueHigh\" NameSpace=\"Custom\">\n"
        "\t\t<Address>0x948</Address>\n\t\t<Length>4</Length>\n\t\t<AccessMode>RO</AccessMode>\n"
        "\t\t<pPort>Device</pPort>\n\t\t<Cachable>NoCache</Cachable>\n\t\t<Sign>Unsigned</Sign>\n"
        "\t\t<Endianess>BigEndian</Endianess>\n\t</IntReg>\n"
        "\t<IntReg Name=\"RsTimestampValueLow\" NameSpace=\"Custom\">\n"
        "\t\t<Address>0x94C</Address>\n\t\t<Length>4</Length>\n\t\t<AccessMode>RO</AccessMode>\n"
        "\t\t<pPort>Device</pPort>\n\t\t<Cachable>NoCache</Cachable>\n\t\t<Sign>Unsigned</Sign>\n"
        "\t\t<Endianess>BigEndian</Endianess>\n\t</IntReg>\n"
        "\t<IntSwissKnife Name=\"GevTimestampValue\" NameSpace=\"Standard\">\n"
        "\t\t<pVariable Name=\"HIGH\">RsTimestampValueHigh</pVariable>\n"
        "\t\t<pVariable Name=\"LOW\">RsTimestampValueLow</pVariable>\n"
        "\t\t<Formula>(HIGH &lt;&lt; 32) | LOW</Formula>\n\t</IntSwissKnife>\n";
    ArvFakeCamera *tmp = arv_fake_camera_new("RSXML");
    size_t size = 0;
    const char *xml = tmp ? arv_fake_camera_get_genicam_xml(tmp, &size) : NULL;
    /* the end of the description, and (for the PTP category) the end of the Root category's opening tag */
    const char *end = NULL;
    for (size_t i = size >= 22 ? size - 22 : 0; xml && i-- > 0;)
        if (memcmp(xml + i, "</RegisterDescription>", 22) == 0) {
            end = xml + i;
            break;
        }
    const char *root = find_in(xml, size, "<Category Name=\"Root\"");
    const char *root_open_end = root ? memchr(root, '>', size - (size_t)(root - xml)) : NULL;
    char *path = NULL;
    if (end && root_open_end && root_open_end < end) {
        char tmpl[] = "/tmp/rs_fake_camera_XXXXXX.xml";
        int fd = mkstemps(tmpl, 4);
        FILE *f = fd >= 0 ? fdopen(fd, "w") : NULL;
        if (f) {
            const char *cut = root_open_end + 1;
            fwrite(xml, 1, (size_t)(cut - xml), f);
            if (ptp)
                fputs("\n\t\t<pFeature>PtpControl</pFeature>", f);
            fwrite(cut, 1, (size_t)(end - cut), f);
            if (latch)
                fputs(latch_nodes, f);
            if (ptp) {
                fake_xml_ptp(f, ptp_style);
                fake_xml_register(f, "RsPtpEnableRegister", RS_PTP_REG_ENABLE, "RW", "Unsigned");
                fake_xml_register(f, "RsPtpStatusRegister", RS_PTP_REG_STATUS, "RO", "Unsigned");
                fake_xml_register(f, "RsPtpLatchRegister", RS_PTP_REG_LATCH, "RW", "Unsigned");
                fake_xml_register(f, "RsPtpOffsetRegister", RS_PTP_REG_OFFSET, "RO", "Signed");
            }
            fwrite(end, 1, size - (size_t)(end - xml), f);
            int bad = ferror(f);
            if (fclose(f) == 0 && !bad)
                path = strdup(tmpl);
            else
                unlink(tmpl);
        }
    }
    if (tmp)
        g_object_unref(tmp);
    if (!path)
        fprintf(stderr, "rs_fake_camera: cannot add our features (latch %d, PTP %d) to the fake's GenICam\n", latch,
                ptp);
    return path;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: rs_fake_camera [--interface ADDR] [--serial S] [--sensor WxH] [--loss-permille N]\n"
               "                      [--skew-ppm P] [--tick-offset T] [--truth FILE] [--scene FILE.pgm] [--latch]\n"
               "                      [--ptp [--ptp-style sfnc|gev|avt] [--ptp-drop-at S --ptp-drop-for S]\n"
               "                      [--ptp-truth FILE]] [--trigger-times FILE [--skip-trigger SEQ]]\n"
               "                      [--scene FILE.pgm --scene-list FILE]\n"
               "                      [--spurious-after SEQ] [--drop-frame N]\n"
               "A GigE Vision fake camera (Aravis-Fake-<serial>) serving counter frames with known timestamps.\n");
}

int main(int argc, char **argv)
{
    const char *iface = "127.0.0.1", *serial = "RS01", *truth_path = NULL, *ptp_truth_path = NULL;
    int sensor_w = 2452, sensor_h = 2056;
    double loss = 0.0;
    int latch = 0;
    fake_state_t st = {.skew_ppm = 40.0,
                       .tick_offset = 1000000000000LL,
                       .skip_trigger = -1,
                       .drop_frame = -1,
                       .trig_lock = PTHREAD_MUTEX_INITIALIZER,
                       .spurious_after = -1};
    static const struct option opts[] = {{"interface", required_argument, NULL, 'i'},
                                         {"serial", required_argument, NULL, 's'},
                                         {"sensor", required_argument, NULL, 'S'},
                                         {"loss-permille", required_argument, NULL, 'r'},
                                         {"skew-ppm", required_argument, NULL, 'k'},
                                         {"tick-offset", required_argument, NULL, 'o'},
                                         {"truth", required_argument, NULL, 't'},
                                         {"help", no_argument, NULL, 'h'},
                                         {"scene", required_argument, NULL, 'P'},
                                         {"latch", no_argument, NULL, 'L'},
                                         {"ptp", no_argument, NULL, 'T'},
                                         {"ptp-drop-at", required_argument, NULL, 'D'},
                                         {"ptp-drop-for", required_argument, NULL, 'F'},
                                         {"ptp-truth", required_argument, NULL, 'R'},
                                         {"ptp-style", required_argument, NULL, 'Y'},
                                         {"trigger-times", required_argument, NULL, 'G'},
                                         {"skip-trigger", required_argument, NULL, 'K'},
                                         {"scene-list", required_argument, NULL, 'Q'},
                                         {"drop-frame", required_argument, NULL, 'X'},
                                         {"spurious-after", required_argument, NULL, 'U'},
                                         {NULL, 0, NULL, 0}};
    int c;
    while ((c = getopt_long(argc, argv, "i:s:r:h", opts, NULL)) != -1) {
        switch (c) {
        case 'i': iface = optarg; break;
        case 's': serial = optarg; break;
        case 'S':
            if (sscanf(optarg, "%dx%d", &sensor_w, &sensor_h) != 2 || sensor_w < 8 || sensor_h < 8) {
                fprintf(stderr, "rs_fake_camera: --sensor: '%s' is not WxH\n", optarg);
                return 2;
            }
            break;
        case 'r': loss = atof(optarg); break;
        case 'k': st.skew_ppm = atof(optarg); break;
        case 'o': st.tick_offset = atoll(optarg); break;
        case 't': truth_path = optarg; break;
        case 'L': latch = 1; break;
        case 'T': st.ptp = 1; break;
        case 'D': st.drop_at_s = atof(optarg); break;
        case 'F': st.drop_for_s = atof(optarg); break;
        case 'R': ptp_truth_path = optarg; break;
        case 'G':
            st.trig = fopen(optarg, "r");
            if (!st.trig) {
                fprintf(stderr, "rs_fake_camera: --trigger-times %s: %s\n", optarg, strerror(errno));
                return 2;
            }
            break;
        case 'K': st.skip_trigger = atoll(optarg); break;
        case 'Q':
            st.slist = fopen(optarg, "r");
            if (!st.slist) {
                fprintf(stderr, "rs_fake_camera: --scene-list %s: %s\n", optarg, strerror(errno));
                return 2;
            }
            break;
        case 'X':
            st.drop_frame = atoll(optarg);
            break;
        case 'U':
            st.spurious_after = atoll(optarg);
            break;
        case 'Y':
            if (strcmp(optarg, "sfnc") == 0)
                st.ptp_style = RS_PTP_SFNC;
            else if (strcmp(optarg, "gev") == 0)
                st.ptp_style = RS_PTP_GEV;
            else if (strcmp(optarg, "avt") == 0)
                st.ptp_style = RS_PTP_AVT;
            else {
                fprintf(stderr, "rs_fake_camera: --ptp-style: '%s' is not sfnc, gev or avt\n", optarg);
                return 2;
            }
            break;
        case 'P':
            if (load_pgm(optarg, &st) != 0)
                return 2;
            sensor_w = st.scene_w;
            sensor_h = st.scene_h;
            break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 2;
        }
    }
    if (truth_path) {
        st.truth = fopen(truth_path, "w");
        if (!st.truth) {
            fprintf(stderr, "rs_fake_camera: cannot write truth file %s: %s\n", truth_path, strerror(errno));
            return 1;
        }
    }
    if (ptp_truth_path) {
        st.ptp_truth = fopen(ptp_truth_path, "w");
        if (!st.ptp_truth) {
            fprintf(stderr, "rs_fake_camera: cannot write PTP truth file %s: %s\n", ptp_truth_path, strerror(errno));
            return 1;
        }
    }
    if (st.slist && (!st.scene || st.trig)) {
        fprintf(stderr, "rs_fake_camera: --scene-list needs --scene (the views' size) and no --trigger-times\n");
        return 2;
    }
    if (st.slist) {
        size_t npx = (size_t)st.scene_w * (size_t)st.scene_h;
        st.scene0 = malloc(npx);
        if (!st.scene0)
            return 1;
        memcpy(st.scene0, st.scene, npx);
    }
    if ((st.drop_at_s < 0 || st.drop_for_s < 0) || (!st.ptp && (st.drop_for_s > 0 || ptp_truth_path))) {
        fprintf(stderr, "rs_fake_camera: --ptp-drop-at/--ptp-drop-for (seconds >= 0) and --ptp-truth need --ptp\n");
        return 2;
    }
    st.t0_mono_ns = mono_ns();
    {
        struct timespec rt;
        clock_gettime(CLOCK_REALTIME, &rt);
        int64_t rt_ns = (int64_t)rt.tv_sec * 1000000000LL + rt.tv_nsec;
        st.tai_minus_mono_ns = rt_ns - mono_ns() + 37LL * 1000000000LL;  /* TAI - UTC = 37 s */
    }

    char *genicam = (latch || st.ptp) ? fake_genicam(latch, st.ptp, st.ptp_style) : NULL;
    if ((latch || st.ptp) && !genicam)
        return 1;
    ArvGvFakeCamera *gv = genicam ? arv_gv_fake_camera_new_full(iface, serial, genicam)
                                  : arv_gv_fake_camera_new(iface, serial);
    if (genicam) {  /* read (mapped) by now: nothing left behind if this process is killed */
        unlink(genicam);
        free(genicam);
        genicam = NULL;
    }
    if (!gv || !arv_gv_fake_camera_is_running(gv)) {
        fprintf(stderr, "rs_fake_camera: cannot start the fake camera on %s (address in use, or no such interface?)\n", iface);
        return 1;
    }
    ArvFakeCamera *cam = arv_gv_fake_camera_get_fake_camera(gv);
    pthread_mutex_lock(&rs.lock);
    rs.camera = cam;
    rs.state = &st;
    rs.loss = loss / 1000.0;
    pthread_mutex_unlock(&rs.lock);
    /* the Manta G-504B sensor, full frame by default */
    arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_SENSOR_WIDTH, (guint32)sensor_w);
    arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_SENSOR_HEIGHT, (guint32)sensor_h);
    arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_WIDTH, (guint32)sensor_w);
    arv_fake_camera_write_register(cam, ARV_FAKE_CAMERA_REGISTER_HEIGHT, (guint32)sensor_h);
    arv_fake_camera_set_fill_pattern(cam, fake_fill, &st);
    pthread_t line_thread;
    int line_started = 0;
    if (st.trig) {
        /* a FrameStart on Line0 is looked for every 2 ms (the fake's trigger period) */
        arv_fake_camera_set_trigger_frequency(cam, 500.0);
        line_started = pthread_create(&line_thread, NULL, fake_line_thread, &st) == 0;
    }
    if (st.ptp) {  /* sfnc: PTP on from power-up, a slave of a master that is there; gev, avt: PTP off */
        if (st.ptp_style == RS_PTP_SFNC) {
            arv_fake_camera_write_register(cam, RS_PTP_REG_ENABLE, 1);
            __atomic_store_n(&st.lock_at_ns, st.t0_mono_ns, __ATOMIC_RELEASE);
        }
        pthread_mutex_lock(&rs.lock);
        fake_ptp_latch();
        pthread_mutex_unlock(&rs.lock);
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    printf("rs_fake_camera: Aravis-Fake-%s on %s, sensor %dx%d, loss %.1f/1000, skew %.1f ppm\n", serial, iface,
           sensor_w, sensor_h, loss, st.skew_ppm);
    fflush(stdout);
    while (!fake_stop)
        usleep(50000);
    printf("rs_fake_camera: %llu frames (%llu lost in transport on purpose), %llu packets dropped, %llu resend "
           "requests, %llu packets resent, %llu timestamp latches, %llu PTP data set latches\n",
           (unsigned long long)st.counter, (unsigned long long)rs.frames_dropped, (unsigned long long)rs.dropped,
           (unsigned long long)rs.resend_requests, (unsigned long long)rs.resent, (unsigned long long)rs.latches,
           (unsigned long long)rs.ptp_latches);
    if (st.slist)
        printf("rs_fake_camera: scene list: %llu views passed over, %llu frames without a view, %llu unreadable\n",
               (unsigned long long)st.slist_skipped, (unsigned long long)st.slist_missing,
               (unsigned long long)st.slist_unreadable);
    if (line_started)
        pthread_join(line_thread, NULL);
    g_object_unref(gv);
    if (st.truth)
        fclose(st.truth);
    if (st.ptp_truth)
        fclose(st.ptp_truth);
    return 0;
}
