/* camera_frames: frame-id gap counting, trigger matching, PTP time and Mono12Packed unpacking for rigsync-camera. */
#include "camera_frames.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

void camera_frame_ids_reset(camera_frame_ids_t *f)
{
    f->started = 0;
    f->last_id = 0;
}

int64_t camera_frame_ids_update(camera_frame_ids_t *f, uint64_t frame_id)
{
    if (!f->started) {
        f->started = 1;
        f->last_id = frame_id;
        return 0;
    }
    uint64_t last = f->last_id;
    int64_t gap;
    if (last >= 1 && last <= 65535 && frame_id >= 1 && frame_id <= 65535) {
        /* 16-bit ids in 1..65535: steps are taken modulo 65535 */
        int64_t step = ((int64_t)frame_id - (int64_t)last + 65535) % 65535;
        if (step == 0 || step > 32767) {
            f->duplicates++;
            if (step > 32767)   /* well behind: treat as a restart of the sequence */
                f->last_id = frame_id;
            return -1;
        }
        gap = step - 1;
    } else {
        /* a 64-bit id that goes back, or leaps by more than CAMERA_FRAME_IDS_MAX_GAP (years of frames): a restart
         * or a corrupt id, not billions of frames lost */
        if (frame_id <= last || frame_id - last - 1 > CAMERA_FRAME_IDS_MAX_GAP) {
            f->duplicates++;
            f->last_id = frame_id;
            return -1;
        }
        gap = (int64_t)(frame_id - last - 1);
    }
    f->last_id = frame_id;
    f->missing += gap;
    return gap;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

void camera_triggers_add(camera_triggers_t *t, const camera_trigger_t *trig)
{
    if (t->n > 0) {
        const camera_trigger_t *p = &t->ring[(t->n - 1) % CAMERA_TRIGGERS_KEPT];
        int64_t dticks = trig->t_dev - p->t_dev;
        if (trig->trigger_seq == p->trigger_seq + 1 && p->t_dev != 0 && dticks > 0 && trig->rate_hz > 0 &&
            trig->rate_hz == p->rate_hz) {
            if (t->n_tick_ns == CAMERA_TICK_RATES) {
                memmove(t->tick_ns, t->tick_ns + 1, sizeof(t->tick_ns[0]) * (CAMERA_TICK_RATES - 1));
                t->n_tick_ns--;
            }
            t->tick_ns[t->n_tick_ns++] = 1e9 / (double)trig->rate_hz / (double)dticks;
            double s[CAMERA_TICK_RATES];
            memcpy(s, t->tick_ns, sizeof(s[0]) * (size_t)t->n_tick_ns);
            qsort(s, (size_t)t->n_tick_ns, sizeof(s[0]), cmp_double);
            double med = s[t->n_tick_ns / 2];
            int agree = 0;
            for (int i = 0; i < t->n_tick_ns; i++)
                agree += fabs(s[i] / med - 1.0) < 1e-4;
            /* two pairs that agree (a re-phase of the board's grid, at its first PPS lock, is one pair off) */
            t->ns_per_tick = agree >= 2 ? med : 0.0;
        }
    }
    t->ring[t->n % CAMERA_TRIGGERS_KEPT] = *trig;
    t->n++;
}

int camera_triggers_match(const camera_triggers_t *t, int64_t t_exposure_start_ns, int64_t tolerance_ns,
                          camera_trigger_t *out)
{
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    int64_t best_err = -1;
    for (int64_t i = 0; i < kept; i++) {
        const camera_trigger_t *c = &t->ring[i];
        int64_t err = c->t_ns - t_exposure_start_ns;
        if (err < 0)
            err = -err;
        if (err <= tolerance_ns && (best_err < 0 || err < best_err)) {
            best_err = err;
            *out = *c;
        }
    }
    return best_err >= 0;
}

void camera_trigger_lock_reset(camera_trigger_lock_t *lk)
{
    lk->locked = 0;
    lk->misses = 0;
    lk->bias_ns = 0;
}

/* the smallest positive interval between consecutive kept reports, or 0 with fewer than two */
static int64_t triggers_spacing_ns(const camera_triggers_t *t)
{
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    int64_t best = 0;
    for (int64_t k = t->n - kept + 1; k < t->n; k++) {
        int64_t d = t->ring[k % CAMERA_TRIGGERS_KEPT].t_ns - t->ring[(k - 1) % CAMERA_TRIGGERS_KEPT].t_ns;
        if (d > 0 && (best == 0 || d < best))
            best = d;
    }
    return best;
}

int camera_triggers_match_tracked(const camera_triggers_t *t, camera_trigger_lock_t *lk, int64_t t_est_ns,
                                  int64_t tolerance_ns, camera_trigger_t *out)
{
    if (lk->locked) {
        if (!camera_triggers_match(t, t_est_ns - lk->bias_ns, tolerance_ns, out))
            return 0;
        lk->bias_ns += (t_est_ns - out->t_ns - lk->bias_ns) / 8;
        lk->misses = 0;
        return 1;
    }
    int64_t spacing = triggers_spacing_ns(t);
    if (spacing <= 0)
        return camera_triggers_match(t, t_est_ns, tolerance_ns, out);
    int64_t kept = t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
    const camera_trigger_t *best = NULL;
    for (int64_t i = 0; i < kept; i++) {
        const camera_trigger_t *c = &t->ring[i];
        if (c->t_ns <= t_est_ns + tolerance_ns && (!best || c->t_ns > best->t_ns))
            best = c;
    }
    if (!best || (double)(t_est_ns - best->t_ns) >= 0.9 * (double)spacing)
        return 0;
    *out = *best;
    lk->locked = 1;
    lk->misses = 0;
    lk->bias_ns = t_est_ns - best->t_ns;
    return 1;
}

void camera_trigger_lock_miss(camera_trigger_lock_t *lk)
{
    if (lk->locked && ++lk->misses >= 3)
        camera_trigger_lock_reset(lk);
}

size_t camera_unpack_mono12packed(const uint8_t *in, size_t in_len, uint16_t *out, size_t npix)
{
    size_t n = 0;
    for (size_t i = 0; i + 2 < in_len && n + 1 < npix + 1; i += 3) {
        uint8_t b0 = in[i], b1 = in[i + 1], b2 = in[i + 2];
        if (n < npix)
            out[n++] = (uint16_t)((b0 << 4) | (b1 & 0x0f));
        if (n < npix)
            out[n++] = (uint16_t)((b2 << 4) | (b1 >> 4));
    }
    return n;
}

int64_t camera_ptp_to_gps_ns(int64_t t_ptp_ns, int timescale)
{
    /* in unsigned arithmetic: a corrupt camera timestamp wraps (and is refused later) instead of overflowing */
    return timescale == CAMERA_PTP_GPS ? t_ptp_ns
                                       : (int64_t)((uint64_t)t_ptp_ns - (uint64_t)CAMERA_PTP_TAI_MINUS_GPS_NS);
}

int camera_ptp_status_is_slave(const char *status)
{
    return status && strcasecmp(status, "Slave") == 0;
}

int camera_ptp_frame_in_slave_run(int slave_now, int64_t slave_since_ns, int64_t t_arrival_host_ns,
                                  int64_t exposure_ns, int64_t guard_ns)
{
    if (!slave_now || slave_since_ns <= 0)
        return 0;
    return t_arrival_host_ns - exposure_ns - guard_ns >= slave_since_ns;
}

/* ---- matching by sequence (see camera_frames.h) ---- */

void camera_matcher_init(camera_matcher_t *m, int64_t tolerance_ns)
{
    memset(m, 0, sizeof(*m));
    m->tolerance_ns = tolerance_ns;
    m->seq_floor = -1;
    m->last_claimed_seq = -1;
}

void camera_matcher_unlock(camera_matcher_t *m)
{
    m->locked = 0;
    m->misses = 0;
    m->have_prev = 0;
    m->n_resid = 0;
    m->have_frame = 0;   /* the block ids may have started over too */
    m->clock_stepped = 0;
    m->n_held = 0;
    m->n_resolved = 0;
}

void camera_matcher_clock_stepped(camera_matcher_t *m)
{
    m->clock_stepped = 1;
    m->have_prev = 0;   /* an unmatched frame's camera time is on the old clock too */
    m->n_resid = 0;
    m->n_held = 0;
}

static int on_gps(int sync) { return sync != 0; }   /* LOCKED or HOLDOVER: GPS time; FREE: host */

/* times and seqs a report or a frame may carry: within +-2^61 (73 years of ns) every difference of two and every
 * difference of such differences the matcher takes fits in 64 bits; anything beyond is a corrupt message */
#define CAMERA_MATCH_MAX ((int64_t)1 << 61)

static int plausible(int64_t v, int64_t lo)
{
    return v >= lo && v <= CAMERA_MATCH_MAX;
}

void camera_matcher_add_trigger(camera_matcher_t *m, const camera_trigger_t *trig)
{
    if (!plausible(trig->t_ns, 0) || !plausible(trig->trigger_seq, 0)) {
        m->triggers_rejected++;
        return;
    }
    if (m->triggers.n > 0 &&
        on_gps(m->triggers.ring[(m->triggers.n - 1) % CAMERA_TRIGGERS_KEPT].sync) != on_gps(trig->sync))
        m->anchor_stale = 1;
    camera_triggers_add(&m->triggers, trig);
}

static int64_t kept_triggers(const camera_triggers_t *t)
{
    return t->n < CAMERA_TRIGGERS_KEPT ? t->n : CAMERA_TRIGGERS_KEPT;
}

static const camera_trigger_t *trigger_by_seq(const camera_triggers_t *t, int64_t seq)
{
    int64_t kept = kept_triggers(t);
    for (int64_t k = t->n - 1; k >= t->n - kept; k--) {
        const camera_trigger_t *c = &t->ring[k % CAMERA_TRIGGERS_KEPT];
        if (c->trigger_seq == seq)
            return c;
    }
    return NULL;
}

static const camera_trigger_t *trigger_newest(const camera_triggers_t *t)
{
    int64_t kept = kept_triggers(t);
    const camera_trigger_t *best = NULL;
    for (int64_t k = t->n - kept; k < t->n; k++) {
        const camera_trigger_t *c = &t->ring[k % CAMERA_TRIGGERS_KEPT];
        if (!best || c->trigger_seq > best->trigger_seq)
            best = c;
    }
    return best;
}

static int cmp_i64(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

static int cmp_seq(const void *a, const void *b)
{
    int64_t x = ((const camera_trigger_t *)a)->trigger_seq, y = ((const camera_trigger_t *)b)->trigger_seq;
    return (x > y) - (x < y);
}

/* the median interval between kept reports of consecutive seqs (in whatever order they came), 0 without a pair */
static int64_t triggers_median_spacing_ns(const camera_triggers_t *t)
{
    camera_trigger_t by_seq[CAMERA_TRIGGERS_KEPT];
    int64_t d[CAMERA_TRIGGERS_KEPT];
    size_t nk = 0, nd = 0;
    int64_t kept = kept_triggers(t);
    for (int64_t k = t->n - kept; k < t->n; k++)
        by_seq[nk++] = t->ring[k % CAMERA_TRIGGERS_KEPT];
    qsort(by_seq, nk, sizeof(by_seq[0]), cmp_seq);
    for (size_t i = 1; i < nk; i++)
        if (by_seq[i].trigger_seq == by_seq[i - 1].trigger_seq + 1 && by_seq[i].t_ns > by_seq[i - 1].t_ns)
            d[nd++] = by_seq[i].t_ns - by_seq[i - 1].t_ns;
    if (nd == 0)
        return 0;
    qsort(d, nd, sizeof(d[0]), cmp_i64);
    return d[nd / 2];
}

/* camera clock vs board clock over an interval: 100 us of latency jitter + 200 ppm of both crystals */
static int64_t interval_tolerance_ns(int64_t dt_ns)
{
    if (dt_ns < 0)
        dt_ns = -dt_ns;
    return 100000 + dt_ns / 5000;
}

/*
 * Whether the camera's interval ddev fits the board's from trigger a to trigger b: from their times where both are
 * on GPS; where one is on the host base (FREE, its time carrying the host's scheduling) from the board's timer
 * when its rate is known (both within tol), else from their times within tol_free. *err: the misfit, ns.
 */
static int tie_fits(const camera_triggers_t *t, const camera_trigger_t *a, const camera_trigger_t *b, int64_t ddev,
                    int64_t tol, int64_t tol_free, int64_t *err)
{
    int64_t e;
    int64_t lim = tol;
    if (a->sync && b->sync)
        e = llabs((b->t_ns - a->t_ns) - ddev);
    else if (t->ns_per_tick > 0 && a->t_dev != 0 && b->t_dev != 0)
        e = llabs((int64_t)llround((double)(b->t_dev - a->t_dev) * t->ns_per_tick) - ddev);
    else {
        e = llabs((b->t_ns - a->t_ns) - ddev);
        lim = tol_free;
    }
    if (err)
        *err = e;
    return e <= lim;
}

#define MATCH_LATE_SEQS 8             /* FREE reports this near in seq tell how late a report's host stamp is */
#define MATCH_LATE_MAX_NS 100000000LL /* ... by less than this (more: another run of the board's timer) */

/*
 * The instant of report c for comparing with a frame's estimate. A report on GPS time (LOCKED, HOLDOVER) is the
 * board's own; one on the host base (FREE) was stamped by the host when rigsync-trigger read the telegram, late by
 * the host's scheduling (ms under load, never early). Where the board's timer rate is known its ticks tell by how
 * much: against each kept FREE report k within MATCH_LATE_SEQS seqs, c is late by (t_c - t_k) - (ticks_c -
 * ticks_k) * ns_per_tick; the most of these (0 at least, below MATCH_LATE_MAX_NS) comes off. The frame's time
 * is still the report's t_ns: this only keeps a late stamp from refusing a frame its trigger.
 */
static int64_t trigger_instant_ns(const camera_triggers_t *t, const camera_trigger_t *c)
{
    if (c->sync || t->ns_per_tick <= 0 || c->t_dev == 0)
        return c->t_ns;
    int64_t late = 0, kept = kept_triggers(t);
    for (int64_t k = t->n - kept; k < t->n; k++) {
        const camera_trigger_t *o = &t->ring[k % CAMERA_TRIGGERS_KEPT];
        if (o->sync || o->t_dev == 0 || llabs(o->trigger_seq - c->trigger_seq) > MATCH_LATE_SEQS)
            continue;
        /* in double: the ticks are the board's, anything a corrupt report says */
        double d = (double)(c->t_ns - o->t_ns) - ((double)c->t_dev - (double)o->t_dev) * t->ns_per_tick;
        if (d > (double)late && d < (double)MATCH_LATE_MAX_NS)
            late = (int64_t)d;
    }
    return c->t_ns - late;
}

#define MATCH_MAX_INTERVAL_NS 10000000000LL   /* beyond this the camera clock is not trusted to tell seqs apart */

/*
 * The trigger of a frame (camera time dev, frame count n) from a known frame (known_dev, known_n) and its
 * trigger: the seq the frame counts give, if the camera clock's interval agrees with the board's (or the camera
 * clock cannot tell), else the trigger on the same side whose interval fits best. NULL when none fits.
 */
static const camera_trigger_t *trigger_tie(const camera_triggers_t *t, const camera_trigger_t *known, int64_t known_dev,
                                           int64_t known_n, int64_t dev, int64_t n, int64_t free_tol_ns)
{
    int64_t ddev = dev - known_dev, dn = n - known_n;
    int clock_ok = ddev != 0 && (ddev > 0) == (dn > 0) && llabs(ddev) < MATCH_MAX_INTERVAL_NS;
    const camera_trigger_t *by_count = trigger_by_seq(t, known->trigger_seq + dn);
    if (!clock_ok)
        return by_count;
    int64_t tol = interval_tolerance_ns(ddev);
    int64_t tol_free = tol > free_tol_ns ? tol : free_tol_ns;
    if (by_count && tie_fits(t, known, by_count, ddev, tol, tol_free, NULL))
        return by_count;
    const camera_trigger_t *best = NULL;
    int64_t best_err = 0;
    int64_t kept = kept_triggers(t);
    for (int64_t k = t->n - kept; k < t->n; k++) {
        const camera_trigger_t *c = &t->ring[k % CAMERA_TRIGGERS_KEPT];
        if ((dn > 0 && c->trigger_seq <= known->trigger_seq) || (dn < 0 && c->trigger_seq >= known->trigger_seq))
            continue;
        int64_t err = 0;
        if (tie_fits(t, known, c, ddev, tol, tol_free, &err) && (!best || err < best_err)) {
            best = c;
            best_err = err;
        }
    }
    return best;
}

/* the frame count of f after the last frame (16-bit GigE Vision ids step modulo 65535, 64-bit ids as they are) */
static int64_t matcher_frame_n(const camera_matcher_t *m, uint64_t id)
{
    if (!m->have_frame)
        return m->frame_n + 1;
    uint64_t last = m->last_frame_id;
    int64_t step;
    if (last >= 1 && last <= 65535 && id >= 1 && id <= 65535)
        step = ((int64_t)id - (int64_t)last + 65535) % 65535;
    else
        step = id > last ? (int64_t)(id - last) : 0;
    if (step <= 0 || step > 32767)
        step = 1;   /* a duplicate or a restart: the camera clock decides */
    return m->frame_n + step;
}

static void matcher_commit_frame(camera_matcher_t *m, const camera_match_frame_t *f, int64_t n)
{
    m->have_frame = 1;
    m->last_frame_id = f->frame_id;
    m->frame_n = n;
}

static void matcher_anchor(camera_matcher_t *m, const camera_match_frame_t *f, int64_t n, const camera_trigger_t *tr)
{
    m->a_n = n;
    m->a_t_dev_ns = f->t_dev_ns;
    m->a_seq = tr->trigger_seq;
    m->a_t_ns = tr->t_ns;
    m->a_sync = tr->sync;
    m->a_board_t_dev = tr->t_dev;
    m->unmatched_since_anchor = 0;
    m->unknown_since_anchor = 0;
    m->seq_floor = tr->trigger_seq;
    m->last_claimed_seq = tr->trigger_seq;
    m->misses = 0;
    m->have_prev = 0;
    m->clock_stepped = 0;
    m->anchor_stale = 0;
    matcher_commit_frame(m, f, n);
}

/*
 * The triggers passed over between seq lo and seq hi, claimed by two frames with `unknown` frames between them
 * that may have been one of those triggers' (left unmatched when the report their count gave had not come): a
 * frame whose report was there and did not fit its camera clock is no trigger's, so the trigger its count gave
 * had no frame (the camera missed it and took a frame of its own, or that frame was lost).
 */
static int64_t triggers_passed_over(int64_t lo, int64_t hi, int64_t unknown)
{
    int64_t n = hi - lo - 1 - unknown;
    return n > 0 ? n : 0;
}

static void matcher_hold(camera_matcher_t *m, const camera_match_frame_t *f, int64_t n)
{
    if (m->n_held == CAMERA_MATCH_HELD) {
        memmove(m->held, m->held + 1, sizeof(m->held[0]) * (CAMERA_MATCH_HELD - 1));
        memmove(m->held_n, m->held_n + 1, sizeof(m->held_n[0]) * (CAMERA_MATCH_HELD - 1));
        m->n_held--;
    }
    m->held[m->n_held] = *f;
    m->held_n[m->n_held] = n;
    m->n_held++;
}

/*
 * Frame f (count n) has just acquired the lock on trigger best: the held frames, newest first, tied back from it
 * by count and camera clock, each to a lower seq than the frame after it, their estimates checked as at
 * acquisition. The triggers passed over along that chain are counted.
 */
static void matcher_resolve_held(camera_matcher_t *m, const camera_match_frame_t *f, int64_t n,
                                 const camera_trigger_t *best)
{
    const camera_triggers_t *t = &m->triggers;
    int64_t tol = m->tolerance_ns, spacing = triggers_median_spacing_ns(t);
    camera_match_resolved_t found[CAMERA_MATCH_HELD];
    int nf = 0;
    int64_t upper = best->trigger_seq, unmatched = 0;
    for (int i = m->n_held - 1; i >= 0; i--) {
        const camera_match_frame_t *h = &m->held[i];
        const camera_trigger_t *p = trigger_tie(t, best, f->t_dev_ns, n, h->t_dev_ns, m->held_n[i], tol);
        int ok = p && p->trigger_seq < upper && p->trigger_seq > m->seq_floor;
        if (ok && on_gps(p->sync) == on_gps(h->t_est_sync)) {
            int64_t r = h->t_est_ns - trigger_instant_ns(t, p);
            ok = r >= -tol && (spacing <= 0 || (double)r < 0.9 * (double)spacing);
        }
        if (!ok) {
            unmatched++;
            continue;
        }
        m->triggers_without_frame += triggers_passed_over(p->trigger_seq, upper, unmatched);
        unmatched = 0;
        upper = p->trigger_seq;
        found[nf].frame_id = h->frame_id;
        found[nf].trigger = *p;
        nf++;
        m->matched_back++;
    }
    m->n_resolved = 0;
    for (int i = nf - 1; i >= 0; i--)
        m->resolved[m->n_resolved++] = found[i];
    m->n_held = 0;
}

int camera_matcher_holds(const camera_matcher_t *m, uint64_t frame_id)
{
    for (int i = 0; i < m->n_held; i++)
        if (m->held[i].frame_id == frame_id)
            return 1;
    return 0;
}

int camera_matcher_take_resolved(camera_matcher_t *m, camera_match_resolved_t *out, int max)
{
    int n = m->n_resolved < max ? m->n_resolved : max;
    memcpy(out, m->resolved, sizeof(out[0]) * (size_t)n);
    m->n_resolved = 0;
    return n;
}

static void matcher_push_residual(camera_matcher_t *m, int64_t r_ns)
{
    if (m->n_resid == CAMERA_MATCH_RESIDUALS) {
        memmove(m->resid_ns, m->resid_ns + 1, sizeof(m->resid_ns[0]) * (CAMERA_MATCH_RESIDUALS - 1));
        m->n_resid--;
    }
    m->resid_ns[m->n_resid++] = r_ns;
}

static int matcher_acquire(camera_matcher_t *m, const camera_match_frame_t *f, int64_t n, int final,
                           camera_trigger_t *out)
{
    const camera_triggers_t *t = &m->triggers;
    int64_t tol = m->tolerance_ns;
    int64_t spacing = triggers_median_spacing_ns(t);
    const camera_trigger_t *newest = trigger_newest(t);
    int same_base = newest && on_gps(newest->sync) == on_gps(f->t_est_sync) &&
                    on_gps(m->prev.t_est_sync) == on_gps(f->t_est_sync);
    if (newest && spacing > 0 && m->have_prev && same_base) {
        const camera_trigger_t *best = NULL;
        int64_t kept = kept_triggers(t);
        for (int64_t k = t->n - kept; k < t->n; k++) {
            const camera_trigger_t *c = &t->ring[k % CAMERA_TRIGGERS_KEPT];
            int64_t r_f = f->t_est_ns - trigger_instant_ns(t, c);
            if (c->trigger_seq <= m->seq_floor || r_f < -tol || (best && c->trigger_seq <= best->trigger_seq) ||
                on_gps(c->sync) != on_gps(f->t_est_sync))
                continue;
            const camera_trigger_t *p = trigger_tie(t, c, f->t_dev_ns, n, m->prev.t_dev_ns, m->prev_n, tol);
            if (!p || p->trigger_seq <= m->seq_floor || p->trigger_seq >= c->trigger_seq)
                continue;
            int64_t r_p = m->prev.t_est_ns - trigger_instant_ns(t, p);
            int64_t r_min = r_p < r_f ? r_p : r_f;
            if (r_p < -tol || (double)r_min >= 0.9 * (double)spacing)
                continue;
            best = c;
        }
        if (best) {
            *out = *best;
            m->locked = 1;
            m->n_resid = 0;
            matcher_push_residual(m, f->t_est_ns - trigger_instant_ns(t, best));
            matcher_resolve_held(m, f, n, best);
            matcher_anchor(m, f, n, best);
            m->matched_by_time++;
            return CAMERA_MATCH_TIME;
        }
    }
    /* the frame's own report may be on its way: no spacing known yet, or the newest is more than 0.9 spacing
     * before its estimate */
    if (!final && newest && m->have_prev && same_base &&
        (spacing <= 0 || (double)(f->t_est_ns - newest->t_ns) >= 0.9 * (double)spacing))
        return CAMERA_MATCH_WAIT;
    m->prev = *f;
    m->prev_n = n;
    m->have_prev = 1;
    matcher_hold(m, f, n);
    matcher_commit_frame(m, f, n);
    return CAMERA_MATCH_NONE;
}

int camera_matcher_frame(camera_matcher_t *m, const camera_match_frame_t *f, int final, camera_trigger_t *out)
{
    if (!plausible(f->t_est_ns, 0) || !plausible(f->t_dev_ns, -CAMERA_MATCH_MAX)) {
        m->frames_rejected++;
        return CAMERA_MATCH_NONE;
    }
    int64_t n = matcher_frame_n(m, f->frame_id);
    if (!m->locked || m->triggers.n == 0)
        return matcher_acquire(m, f, n, final, out);
    const camera_triggers_t *t = &m->triggers;
    camera_trigger_t anchor = {
        .trigger_seq = m->a_seq, .t_ns = m->a_t_ns, .sync = m->a_sync, .t_dev = m->a_board_t_dev};
    /* after a step of the camera clock the count alone ties the frame (an anchor time equal to the frame's: none) */
    int count_only = m->clock_stepped || m->anchor_stale;
    const camera_trigger_t *tr = trigger_tie(t, &anchor, count_only ? f->t_dev_ns : m->a_t_dev_ns, m->a_n,
                                             f->t_dev_ns, n, m->tolerance_ns);
    if (tr && tr->trigger_seq <= m->a_seq)
        tr = NULL;
    if (!tr) {
        /* the fitting report may be on its way: the newest is older than where this frame's trigger should be */
        const camera_trigger_t *newest = trigger_newest(t);
        int64_t ddev = count_only ? 0 : f->t_dev_ns - m->a_t_dev_ns;
        int64_t due_ns = ddev > 0 ? m->a_t_ns + ddev - interval_tolerance_ns(ddev) : m->a_t_ns;
        int64_t due_seq = m->a_seq + (n - m->a_n);
        if (!final && newest && (newest->t_ns < due_ns || !trigger_by_seq(t, due_seq)))
            return CAMERA_MATCH_WAIT;
        m->frames_without_trigger++;
        m->unmatched_since_anchor++;
        if (!trigger_by_seq(t, due_seq))
            m->unknown_since_anchor++; /* its report had not come: it may have been that trigger's frame */
        matcher_commit_frame(m, f, n);
        if (++m->misses >= 3) {
            m->locked = 0;
            m->relocks++;
            m->have_prev = 0;
        }
        return CAMERA_MATCH_NONE;
    }
    int64_t r = f->t_est_ns - trigger_instant_ns(t, tr);
    int comparable = on_gps(tr->sync) == on_gps(f->t_est_sync);
    int late = comparable && r < -m->tolerance_ns;
    int early = 0;
    if (comparable && !late && m->n_resid == CAMERA_MATCH_RESIDUALS - 1) {
        /* this frame would make eight in a row all 0.9 spacing or more after their triggers */
        int64_t spacing = triggers_median_spacing_ns(t), r_min = r;
        for (int i = 0; i < m->n_resid; i++)
            if (m->resid_ns[i] < r_min)
                r_min = m->resid_ns[i];
        early = spacing > 0 && (double)r_min >= 0.9 * (double)spacing;
    }
    if (late || early) {
        /* the lock is a trigger off: acquire again by time (the seqs given since may have been too high) */
        m->locked = 0;
        m->relocks++;
        m->have_prev = 0;
        m->n_resid = 0;
        if (late)
            m->seq_floor = -1;
        return matcher_acquire(m, f, n, final, out);
    }
    m->triggers_without_frame += triggers_passed_over(m->a_seq, tr->trigger_seq, m->unknown_since_anchor);
    *out = *tr;
    if (comparable)
        matcher_push_residual(m, r);
    else
        m->n_resid = 0;
    matcher_anchor(m, f, n, tr);
    m->matched_by_seq++;
    return CAMERA_MATCH_SEQ;
}
