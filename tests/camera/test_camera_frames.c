/* test_camera_frames: frame-id gap counting (16-bit, skips 0, wraps), trigger matching (by time and by sequence), PTP time, Mono12Packed unpacking. */
#include "camera_frames.h"
#include "rs_test.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static void frame_ids_count_no_gap_in_sequence(void)
{
    camera_frame_ids_t f = {0};
    RS_CHECK(camera_frame_ids_update(&f, 10) == 0);
    for (uint64_t id = 11; id < 100; id++)
        RS_CHECK(camera_frame_ids_update(&f, id) == 0);
    RS_CHECK(f.missing == 0);
}

static void frame_ids_wrap_from_65535_to_1_skipping_0(void)
{
    camera_frame_ids_t f = {0};
    camera_frame_ids_update(&f, 65534);
    RS_CHECK(camera_frame_ids_update(&f, 65535) == 0);
    RS_CHECK(camera_frame_ids_update(&f, 1) == 0);
    RS_CHECK(camera_frame_ids_update(&f, 2) == 0);
    RS_CHECK(f.missing == 0);
}

static void frame_ids_count_gaps_across_the_wrap(void)
{
    camera_frame_ids_t f = {0};
    camera_frame_ids_update(&f, 65533);
    RS_CHECK(camera_frame_ids_update(&f, 2) == 3);  /* 65534, 65535, 1 missing */
    RS_CHECK(camera_frame_ids_update(&f, 5) == 2);
    RS_CHECK(f.missing == 5);
}

static void frame_ids_flag_duplicates_without_counting_missing(void)
{
    camera_frame_ids_t f = {0};
    camera_frame_ids_update(&f, 7);
    RS_CHECK(camera_frame_ids_update(&f, 7) == -1);
    RS_CHECK(f.missing == 0 && f.duplicates == 1);
    RS_CHECK(camera_frame_ids_update(&f, 8) == 0);
}

static void frame_ids_64bit_extended_ids_count_gaps(void)
{
    camera_frame_ids_t f = {0};
    camera_frame_ids_update(&f, 100000);
    RS_CHECK(camera_frame_ids_update(&f, 100001) == 0);
    RS_CHECK(camera_frame_ids_update(&f, 100005) == 3);
}

static void triggers_match_the_nearest_within_tolerance(void)
{
    camera_triggers_t t;
    memset(&t, 0, sizeof(t));
    for (int i = 0; i < 300; i++) {
        camera_trigger_t tr = {.trigger_seq = i, .t_ns = 1000000000LL + i * 100000000LL, .sync = 1};
        camera_triggers_add(&t, &tr);
    }
    camera_trigger_t out;
    RS_CHECK(camera_triggers_match(&t, 1000000000LL + 250 * 100000000LL + 1200000, 5000000, &out) == 1);
    RS_CHECK(out.trigger_seq == 250);
    RS_CHECK(camera_triggers_match(&t, 1000000000LL + 250 * 100000000LL + 30000000, 5000000, &out) == 0);
    /* older than the ring: gone */
    RS_CHECK(camera_triggers_match(&t, 1000000000LL + 10 * 100000000LL, 5000000, &out) == 0);
}

/* frames whose estimate lies 43 ms late of their trigger (a full frame's transfer), +-2 ms, triggers at 10 Hz */
static void tracked_match_learns_the_frames_transport_delay(void)
{
    static camera_triggers_t t;
    memset(&t, 0, sizeof(t));
    camera_trigger_lock_t lk;
    camera_trigger_lock_reset(&lk);
    const int64_t t0 = 5000000000LL, period = 100000000LL, tol = 5000000LL;
    camera_trigger_t out;
    int right = 0, plain = 0;
    rs_rng_seed(11);
    for (int i = 0; i < 200; i++) {
        camera_trigger_t tr = {.trigger_seq = 1000 + i, .t_ns = t0 + i * period, .sync = 1};
        int64_t est = tr.t_ns + 43000000LL + (int64_t)(2e6 * (2.0 * rs_rng_uniform() - 1.0));
        if (i > 0) {
            /* the frame's own report is not in yet: acquiring must not take the previous one */
            camera_trigger_lock_t probe = lk;
            if (camera_triggers_match_tracked(&t, &probe, est, tol, &out))
                RS_CHECK_MSG(out.trigger_seq == tr.trigger_seq, "frame %d took trigger %lld before its own came", i,
                             (long long)out.trigger_seq);
        }
        camera_triggers_add(&t, &tr);
        plain += camera_triggers_match(&t, est, tol, &out);
        if (camera_triggers_match_tracked(&t, &lk, est, tol, &out) && out.trigger_seq == tr.trigger_seq)
            right++;
        else
            camera_trigger_lock_miss(&lk);
    }
    RS_CHECK_MSG(plain == 0, "the plain match took %d frames 43 ms off", plain);
    /* the first frame has no spacing to acquire with; every later one matches its own trigger */
    RS_CHECK_MSG(right == 199, "%d of 200 matched their own trigger", right);
    RS_CHECK(lk.locked && llabs(lk.bias_ns - 43000000LL) < 2000000LL);
}

static void tracked_match_reacquires_after_a_step(void)
{
    static camera_triggers_t t;
    memset(&t, 0, sizeof(t));
    camera_trigger_lock_t lk;
    camera_trigger_lock_reset(&lk);
    const int64_t t0 = 5000000000LL, period = 200000000LL, tol = 5000000LL;
    camera_trigger_t out;
    int right_after = 0;
    for (int i = 0; i < 60; i++) {
        camera_trigger_t tr = {.trigger_seq = i, .t_ns = t0 + i * period, .sync = 1};
        camera_triggers_add(&t, &tr);
        /* the frames' delay steps from 3 ms to 60 ms at frame 30 (a re-learnt passive sync) */
        int64_t est = tr.t_ns + (i < 30 ? 3000000LL : 60000000LL);
        int ok = camera_triggers_match_tracked(&t, &lk, est, tol, &out);
        RS_CHECK_MSG(!ok || out.trigger_seq == i, "frame %d matched trigger %lld", i, (long long)out.trigger_seq);
        if (!ok)
            camera_trigger_lock_miss(&lk);
        else if (i >= 30)
            right_after++;
    }
    /* three misses, then acquired again */
    RS_CHECK_MSG(right_after == 27, "%d of 30 matched after the step", right_after);
}

static void mono12packed_unpacks_two_pixels_from_three_bytes(void)
{
    /* p0 = 0xABC, p1 = 0x123: B0 = 0xAB, B1 = (0x3 << 4) | 0xC, B2 = 0x12 */
    uint8_t in[3] = {0xAB, 0x3C, 0x12};
    uint16_t out[2] = {0, 0};
    RS_CHECK(camera_unpack_mono12packed(in, 3, out, 2) == 2);
    RS_CHECK(out[0] == 0xABC);
    RS_CHECK(out[1] == 0x123);
    RS_CHECK(camera_unpack_mono12packed(in, 2, out, 2) == 0);  /* short input: nothing, no overrun */
}

static void ptp_tai_to_gps_shifts_by_the_epochs_and_19_s(void)
{
    /* the GPS epoch itself: 1980-01-06 00:00:00 UTC = Unix 315964800, TAI 19 s ahead of UTC then */
    RS_CHECK(camera_ptp_to_gps_ns(315964819LL * 1000000000LL, CAMERA_PTP_TAI) == 0);
    /* 2026-12-13 00:00:00 UTC (Unix 1797120000): TAI - UTC = 37 s, GPS - UTC = 18 s */
    int64_t unix_ns = 1797120000LL * 1000000000LL + 123456789LL;
    int64_t tai_ns = unix_ns + 37LL * 1000000000LL;
    int64_t gps_ns = unix_ns - 315964800LL * 1000000000LL + 18LL * 1000000000LL;
    RS_CHECK(camera_ptp_to_gps_ns(tai_ns, CAMERA_PTP_TAI) == gps_ns);
    RS_CHECK(camera_ptp_to_gps_ns(gps_ns, CAMERA_PTP_GPS) == gps_ns);
}

static void ptp_only_slave_is_locked(void)
{
    RS_CHECK(camera_ptp_status_is_slave("Slave"));
    RS_CHECK(camera_ptp_status_is_slave("slave"));
    static const char *others[] = {"Master", "Listening", "Uncalibrated", "Passive", "PreMaster", "Disabled",
                                   "Off", "Initializing", "Faulty", "Error", "", "Slave2"};
    for (size_t i = 0; i < sizeof(others) / sizeof(others[0]); i++)
        RS_CHECK(!camera_ptp_status_is_slave(others[i]));
    RS_CHECK(!camera_ptp_status_is_slave(NULL));
}

static void ptp_frame_needs_the_whole_exposure_inside_the_slave_run(void)
{
    int64_t since = 10000000000LL, exp = 20000000LL, guard = 100000000LL;
    RS_CHECK(camera_ptp_frame_in_slave_run(1, since, since + exp + guard, exp, guard));
    RS_CHECK(!camera_ptp_frame_in_slave_run(1, since, since + exp + guard - 1, exp, guard));
    RS_CHECK(!camera_ptp_frame_in_slave_run(0, since, since + 5000000000LL, exp, guard));  /* lost at the next poll */
    RS_CHECK(!camera_ptp_frame_in_slave_run(1, 0, since, exp, guard));                     /* never a slave */
}

/* ---- matching by sequence ---- */

/*
 * A loaded box, simulated: triggers at 5 Hz whose spacing wanders +-60 ms (the test board is a thread of a busy
 * process), reports that come 2 ms after their trigger or, one time in five, up to 280 ms late; frames whose
 * estimated exposure start lies 3-5 ms after their trigger or, one time in seven, 20-450 ms late (the first one
 * 260 ms: the passive sync has only itself), each waiting up to 300 ms for its report; the camera clock 40 ppm
 * fast. Frames are handled one after the other, as the service does.
 */
typedef struct load_sim {
    int n;
    int64_t T[400], rep_at[400], est[400], proc[400], dev[400];
} load_sim_t;

static void load_sim_make(load_sim_t *s, unsigned long long seed)
{
    rs_rng_seed(seed);
    s->n = 400;
    int64_t T = 7000000000LL;
    for (int i = 0; i < s->n; i++) {
        if (i > 0)
            T += 200000000LL + (int64_t)(60e6 * (2.0 * rs_rng_uniform() - 1.0));
        s->T[i] = T;
        s->rep_at[i] = T + 2000000LL + (rs_rng_uniform() < 0.2 ? (int64_t)(280e6 * rs_rng_uniform()) : 0);
        int64_t d = 3000000LL + (int64_t)(2e6 * rs_rng_uniform());
        if (rs_rng_uniform() < 1.0 / 7)
            d = 20000000LL + (int64_t)(430e6 * rs_rng_uniform());
        if (i == 0)
            d = 260000000LL;
        s->est[i] = T + d;
        s->proc[i] = T + 20000000LL + d;
        s->dev[i] = 123456789LL + (int64_t)((double)(T - s->T[0]) * (1.0 + 40e-6));
    }
}

typedef struct load_result {
    int matched, wrong, repeated;
} load_result_t;

/* runs the simulation through the matcher (use_matcher) or through the time-only tracked match */
static load_result_t load_sim_run(const load_sim_t *s, int use_matcher)
{
    static camera_matcher_t m;
    static camera_triggers_t t;
    camera_matcher_init(&m, 5000000LL);
    memset(&t, 0, sizeof(t));
    camera_trigger_lock_t lk;
    camera_trigger_lock_reset(&lk);
    load_result_t res = {0, 0, 0};
    int next_rep = 0;
    int64_t now = 0, last_seq = -1;
    const int64_t wait_ns = 300000000LL;
    /* reports in order of arrival */
    int order[400];
    for (int i = 0; i < s->n; i++)
        order[i] = i;
    for (int i = 1; i < s->n; i++)
        for (int j = i; j > 0 && s->rep_at[order[j]] < s->rep_at[order[j - 1]]; j--) {
            int x = order[j];
            order[j] = order[j - 1];
            order[j - 1] = x;
        }
#define DELIVER_UNTIL(tt)                                                                                   \
    while (next_rep < s->n && s->rep_at[order[next_rep]] <= (tt)) {                                         \
        int k_ = order[next_rep++];                                                                         \
        camera_trigger_t tr_ = {.trigger_seq = 1000 + k_, .t_ns = s->T[k_], .sync = 1};                     \
        if (use_matcher)                                                                                    \
            camera_matcher_add_trigger(&m, &tr_);                                                           \
        else                                                                                                \
            camera_triggers_add(&t, &tr_);                                                                  \
    }
    for (int i = 0; i < s->n; i++) {
        now = now > s->proc[i] ? now : s->proc[i];
        int64_t deadline = now + wait_ns;
        DELIVER_UNTIL(now);
        camera_trigger_t out;
        int ok;
        if (use_matcher) {
            camera_match_frame_t f = {.frame_id = (uint64_t)(i % 65535) + 1, .t_dev_ns = s->dev[i], .t_est_sync = 1, .t_est_ns = s->est[i]};
            int r = camera_matcher_frame(&m, &f, 0, &out);
            while (r == CAMERA_MATCH_WAIT) {
                int64_t nxt = next_rep < s->n ? s->rep_at[order[next_rep]] : deadline + 1;
                if (nxt > deadline) {
                    now = deadline;
                    r = camera_matcher_frame(&m, &f, 1, &out);
                } else {
                    now = nxt;
                    DELIVER_UNTIL(now);
                    r = camera_matcher_frame(&m, &f, 0, &out);
                }
            }
            ok = r == CAMERA_MATCH_SEQ || r == CAMERA_MATCH_TIME;
        } else {
            ok = t.n > 0 && camera_triggers_match_tracked(&t, &lk, s->est[i], 5000000LL, &out);
            while (!ok && t.n > 0) {
                int64_t nxt = next_rep < s->n ? s->rep_at[order[next_rep]] : deadline + 1;
                if (nxt > deadline) {
                    now = deadline;
                    break;
                }
                now = nxt;
                DELIVER_UNTIL(now);
                ok = camera_triggers_match_tracked(&t, &lk, s->est[i], 5000000LL, &out);
            }
            if (!ok && t.n > 0)
                camera_trigger_lock_miss(&lk);
        }
        if (ok) {
            res.matched++;
            if (out.trigger_seq != 1000 + i)
                res.wrong++;
            if (out.trigger_seq <= last_seq)
                res.repeated++;
            last_seq = out.trigger_seq;
        }
    }
#undef DELIVER_UNTIL
    return res;
}

static void matcher_on_a_loaded_box_gives_every_frame_its_own_trigger(void)
{
    load_sim_t *s = calloc(1, sizeof(*s));
    int old_wrong = 0;
    for (unsigned long long seed = 1; seed <= 20; seed++) {
        load_sim_make(s, seed);
        load_result_t old = load_sim_run(s, 0), now = load_sim_run(s, 1);
        old_wrong += old.wrong;
        RS_CHECK_MSG(now.wrong == 0 && now.repeated == 0, "seed %llu: %d of %d matched frames took another trigger",
                     seed, now.wrong, now.matched);
        RS_CHECK_MSG(now.matched >= s->n - 3, "seed %llu: only %d of %d frames matched", seed, now.matched, s->n);
        if (seed == 1)
            printf("  loaded box, seed 1: by sequence %d/%d matched, %d wrong; by time only %d matched, %d wrong\n",
                   now.matched, s->n, now.wrong, old.matched, old.wrong);
    }
    /* the simulation reproduces the fault: the time-only match takes other triggers in it */
    RS_CHECK_MSG(old_wrong > 0, "the time-only match made no wrong match: the simulation is too kind");
    free(s);
}

/* a regular 10 Hz board, frames 3 ms late, camera clock 30 ppm slow */
static void feed_regular(camera_matcher_t *m, int i, int64_t *T)
{
    *T = 5000000000LL + i * 100000000LL;
    camera_trigger_t tr = {.trigger_seq = 500 + i, .t_ns = *T, .sync = 1};
    camera_matcher_add_trigger(m, &tr);
}

static int64_t dev_of(int64_t T) { return 42 + (int64_t)((double)(T - 5000000000LL) * (1.0 - 30e-6)); }

static void matcher_counts_a_lost_frame_as_a_trigger_without_frame(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T;
    for (int i = 0; i < 40; i++) {
        feed_regular(&m, i, &T);
        if (i == 20)
            continue;   /* the frame of trigger 520 never arrives (block id 21 missing) */
        camera_match_frame_t f = {.frame_id = (uint64_t)i + 1, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 1)
            RS_CHECK_MSG((r == CAMERA_MATCH_SEQ || r == CAMERA_MATCH_TIME) && out.trigger_seq == 500 + i,
                         "frame %d: %d seq %lld", i, r, (long long)out.trigger_seq);
    }
    RS_CHECK(m.triggers_without_frame == 1 && m.frames_without_trigger == 0);
    RS_CHECK(m.matched_by_time == 1 && m.matched_by_seq == 37);
}

static void matcher_finds_the_trigger_the_camera_missed_by_its_clock(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T;
    uint64_t id = 65530;   /* across the 16-bit wrap too */
    for (int i = 0; i < 40; i++) {
        feed_regular(&m, i, &T);
        if (i == 15 || i == 16)
            continue;   /* the camera was not ready: no exposure, no block id used */
        camera_match_frame_t f = {.frame_id = id, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
        id = id == 65535 ? 1 : id + 1;
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 1)
            RS_CHECK_MSG(r != CAMERA_MATCH_NONE && out.trigger_seq == 500 + i, "frame %d: %d seq %lld", i, r,
                         (long long)out.trigger_seq);
    }
    RS_CHECK(m.triggers_without_frame == 2 && m.frames_without_trigger == 0 && m.locked);
}

static void matcher_flags_a_frame_without_trigger_and_keeps_the_sequence(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T;
    uint64_t id = 1;
    for (int i = 0; i < 30; i++) {
        feed_regular(&m, i, &T);
        if (i == 10) {
            /* a frame the camera took on its own, between two triggers */
            camera_match_frame_t x = {.frame_id = id++, .t_dev_ns = dev_of(T - 50000000LL), .t_est_sync = 1, .t_est_ns = T - 47000000LL};
            RS_CHECK(camera_matcher_frame(&m, &x, 1, &out) == CAMERA_MATCH_NONE);
        }
        camera_match_frame_t f = {.frame_id = id++, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 1)
            RS_CHECK_MSG(r != CAMERA_MATCH_NONE && out.trigger_seq == 500 + i, "frame %d: %d seq %lld", i, r,
                         (long long)out.trigger_seq);
    }
    RS_CHECK(m.frames_without_trigger == 1 && m.triggers_without_frame == 0);
}

static void matcher_waits_for_a_report_still_on_its_way(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T = 0;
    for (int i = 0; i < 10; i++) {
        camera_match_frame_t f;
        int64_t Ti = 5000000000LL + i * 100000000LL;
        f = (camera_match_frame_t){.frame_id = (uint64_t)i + 1, .t_dev_ns = dev_of(Ti), .t_est_sync = 1, .t_est_ns = Ti + 3000000LL};
        if (i >= 2)
            RS_CHECK_MSG(camera_matcher_frame(&m, &f, 0, &out) == CAMERA_MATCH_WAIT, "frame %d did not wait", i);
        feed_regular(&m, i, &T);
        int r = camera_matcher_frame(&m, &f, 0, &out);
        if (i >= 1)
            RS_CHECK(r != CAMERA_MATCH_NONE && r != CAMERA_MATCH_WAIT && out.trigger_seq == 500 + i);
    }
    /* a report that never comes: the final call decides, the frame flagged */
    int64_t T10 = 5000000000LL + 10 * 100000000LL;
    camera_match_frame_t f = {.frame_id = 11, .t_dev_ns = dev_of(T10), .t_est_sync = 1, .t_est_ns = T10 + 3000000LL};
    RS_CHECK(camera_matcher_frame(&m, &f, 0, &out) == CAMERA_MATCH_WAIT);
    RS_CHECK(camera_matcher_frame(&m, &f, 1, &out) == CAMERA_MATCH_NONE);
    RS_CHECK(m.frames_without_trigger == 1);
    feed_regular(&m, 10, &T);
    feed_regular(&m, 11, &T);
    f = (camera_match_frame_t){.frame_id = 12, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
    RS_CHECK(camera_matcher_frame(&m, &f, 0, &out) == CAMERA_MATCH_SEQ && out.trigger_seq == 511);
    RS_CHECK(m.triggers_without_frame == 0);
}

/* the frames it acquired on lose nothing: the first frame, and one before a frame the camera took on its own */
static void matcher_ties_back_the_frames_it_acquired_on(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    camera_match_resolved_t r[CAMERA_MATCH_HELD];
    int64_t T;
    uint64_t id = 1;
    /* trigger 500: its frame; then the camera's own frame 40 ms later; then triggers 501, 502 */
    feed_regular(&m, 0, &T);
    camera_match_frame_t f0 = {.frame_id = id++, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
    RS_CHECK(camera_matcher_frame(&m, &f0, 1, &out) == CAMERA_MATCH_NONE && camera_matcher_holds(&m, f0.frame_id));
    camera_match_frame_t x = {
        .frame_id = id++, .t_dev_ns = dev_of(T + 40000000LL), .t_est_sync = 1, .t_est_ns = T + 43000000LL};
    RS_CHECK(camera_matcher_frame(&m, &x, 1, &out) == CAMERA_MATCH_NONE);
    for (int i = 1; i <= 2; i++) {
        feed_regular(&m, i, &T);
        camera_match_frame_t f = {.frame_id = id++, .t_dev_ns = dev_of(T), .t_est_sync = 1, .t_est_ns = T + 3000000LL};
        int res = camera_matcher_frame(&m, &f, 1, &out);
        if (i == 1)
            RS_CHECK(res == CAMERA_MATCH_NONE); /* the pair (x, f) does not fit */
        else
            RS_CHECK(res == CAMERA_MATCH_TIME && out.trigger_seq == 502);
    }
    int n = camera_matcher_take_resolved(&m, r, CAMERA_MATCH_HELD);
    RS_CHECK_MSG(n == 2, "%d frames tied back", n);
    RS_CHECK(r[0].frame_id == 1 && r[0].trigger.trigger_seq == 500);
    RS_CHECK(r[1].frame_id == 3 && r[1].trigger.trigger_seq == 501);
    RS_CHECK(camera_matcher_take_resolved(&m, r, CAMERA_MATCH_HELD) == 0 && !camera_matcher_holds(&m, x.frame_id));
    RS_CHECK(m.matched_back == 2 && m.triggers_without_frame == 0);
}

/* the camera misses trigger 510 and takes a frame of its own 60 ms later: a frame without trigger, and (its
 * report was there, the frame's clock did not fit it) a trigger without frame; the next frame takes 511 */
static void matcher_counts_a_missed_trigger_and_the_cameras_own_frame(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T;
    uint64_t id = 1;
    for (int i = 0; i < 20; i++) {
        feed_regular(&m, i, &T);
        int64_t t = i == 10 ? T + 60000000LL : T;
        camera_match_frame_t f = {.frame_id = id++, .t_dev_ns = dev_of(t), .t_est_sync = 1, .t_est_ns = t + 3000000LL};
        int res = camera_matcher_frame(&m, &f, 1, &out);
        if (i == 10)
            RS_CHECK(res == CAMERA_MATCH_NONE);
        else if (i >= 1)
            RS_CHECK_MSG(res != CAMERA_MATCH_NONE && out.trigger_seq == 500 + i, "frame %d: %d seq %lld", i, res,
                         (long long)out.trigger_seq);
    }
    RS_CHECK_MSG(m.frames_without_trigger == 1 && m.triggers_without_frame == 1,
                 "%lld frames without, %lld triggers "
                 "without",
                 (long long)m.frames_without_trigger, (long long)m.triggers_without_frame);
}

/* reports on the host base (FREE) whose times jitter by up to +-8 ms (a loaded host stamping the board's telegrams
 * while its envelope forms): the board's timer ticks (84 MHz, 20 ppm fast) tie every frame to its own trigger;
 * without them (t_dev 0) the interval check in the matching tolerance loses frames */
static int free_reports_run(int with_ticks, int *wrong)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    camera_match_resolved_t r[CAMERA_MATCH_HELD];
    static const int64_t jitter_ms[] = {0, 7, -6, 8, -8, 3, -7, 6, -2, 8, -5, 1};
    int matched = 0;
    *wrong = 0;
    for (int i = 0; i < 60; i++) {
        int64_t T = 5000000000LL + i * 100000000LL;
        camera_trigger_t tr = {.trigger_seq = 500 + i,
                               .t_ns = T + jitter_ms[i % 12] * 1000000LL,
                               .sync = 0,
                               .t_dev = with_ticks ? 1000 + (int64_t)((double)i * 8400000.0 * (1.0 + 20e-6)) : 0,
                               .rate_hz = 10.0f};
        camera_matcher_add_trigger(&m, &tr);
        camera_match_frame_t f = {
            .frame_id = (uint64_t)i + 1, .t_dev_ns = dev_of(T), .t_est_sync = 0, .t_est_ns = T + 3000000LL};
        int res = camera_matcher_frame(&m, &f, 1, &out);
        if (res == CAMERA_MATCH_SEQ || res == CAMERA_MATCH_TIME) {
            matched++;
            *wrong += out.trigger_seq != 500 + i;
        }
        int n = camera_matcher_take_resolved(&m, r, CAMERA_MATCH_HELD);
        for (int k = 0; k < n; k++) {
            matched++;
            *wrong += r[k].trigger.trigger_seq != 500 + (int64_t)r[k].frame_id - 1;
        }
    }
    return matched;
}

static void matcher_ties_frames_to_free_reports_by_the_boards_timer(void)
{
    int wrong = 0, wrong_old = 0;
    int with = free_reports_run(1, &wrong), without = free_reports_run(0, &wrong_old);
    printf("  FREE reports +-8 ms: %d/60 frames tied with the board's ticks, %d without\n", with, without);
    RS_CHECK_MSG(with == 60 && wrong == 0, "%d of 60 tied, %d wrong", with, wrong);
    RS_CHECK_MSG(without < 60, "the jitter does not trouble the time-only check: the test is too kind");
}

/*
 * issue 18 (the whole-rig run): the board's first report, on the host base (FREE), was stamped 10 ms late (the host
 * busy as rigsync-trigger read it; the others 0.3 ms). The first frame, held while the match acquired, was refused
 * its trigger at the tie-back: its estimate (2.4 ms after the true edge) lay 7.6 ms before that late stamp, beyond
 * the 5 ms tolerance. The board's ticks (84 MHz, 1 Hz) show the stamp late: every frame takes its own trigger.
 */
static void matcher_ties_back_a_frame_whose_free_report_was_stamped_late(void)
{
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    camera_match_resolved_t r[CAMERA_MATCH_HELD];
    int64_t got[6] = {-1, -1, -1, -1, -1, -1};
    for (int i = 0; i < 6; i++) {
        int64_t T = 5000000000LL + i * 1000000000LL;
        camera_trigger_t tr = {.trigger_seq = i,
                               .t_ns = T + (i == 0 ? 10000000LL : 300000LL),
                               .sync = 0,
                               .t_dev = 364799628LL + i * 84000000LL,
                               .rate_hz = 1.0f};
        camera_matcher_add_trigger(&m, &tr);
        camera_match_frame_t f = {
            .frame_id = 65401u + (uint64_t)i, .t_dev_ns = dev_of(T), .t_est_sync = 0, .t_est_ns = T + 2400000LL};
        int res = camera_matcher_frame(&m, &f, 1, &out);
        if (res == CAMERA_MATCH_SEQ || res == CAMERA_MATCH_TIME)
            got[i] = out.trigger_seq;
        int n = camera_matcher_take_resolved(&m, r, CAMERA_MATCH_HELD);
        for (int k = 0; k < n; k++)
            got[r[k].frame_id - 65401u] = r[k].trigger.trigger_seq;
    }
    for (int i = 0; i < 6; i++)
        RS_CHECK_MSG(got[i] == i, "frame %d took trigger %lld", i, (long long)got[i]);
    RS_CHECK(m.matched_back == 2 && m.frames_without_trigger == 0 && m.triggers_without_frame == 0);
}

static void matcher_late_lock_corrects_itself(void)
{
    /* the first two frames come so late (205 ms at 5 Hz, the next report already in) that acquiring takes the
       next trigger; the first quick frame after shows the lock is late (its estimate lies 197 ms before the
       trigger its sequence gives) and the matcher acquires again */
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int wrong_after = 0, right_after = 0;
    for (int i = 0; i < 30; i++) {
        for (int k = i == 0 ? 0 : i + 1; k <= i + 1; k++) {
            camera_trigger_t tr = {.trigger_seq = k, .t_ns = 5000000000LL + k * 200000000LL, .sync = 1};
            camera_matcher_add_trigger(&m, &tr);
        }
        int64_t Ti = 5000000000LL + i * 200000000LL;
        int64_t d = i < 2 ? 205000000LL : 3000000LL;
        camera_match_frame_t f = {.frame_id = (uint64_t)i + 1, .t_dev_ns = Ti, .t_est_sync = 1, .t_est_ns = Ti + d};
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 3) {
            if (r == CAMERA_MATCH_NONE || out.trigger_seq != i)
                wrong_after++;
            else
                right_after++;
        }
    }
    RS_CHECK_MSG(wrong_after == 0 && right_after == 27, "after the late start: %d right, %d not", right_after,
                 wrong_after);
    RS_CHECK(m.relocks == 1);
}

static void matcher_keeps_the_sequence_across_a_step_of_the_camera_clock(void)
{
    /* the camera becomes a PTP slave at frame 10: its clock jumps onto TAI, its block ids go on */
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    int64_t T;
    for (int i = 0; i < 20; i++) {
        feed_regular(&m, i, &T);
        if (i == 10)
            camera_matcher_clock_stepped(&m);
        int64_t dev = dev_of(T) + (i >= 10 ? 1797120037000000000LL : 0);
        camera_match_frame_t f = {.frame_id = (uint64_t)i + 1, .t_dev_ns = dev, .t_est_sync = 1, .t_est_ns = T + (i >= 10 ? 40000000LL : 3000000LL)};
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 1)
            RS_CHECK_MSG(r == (i == 1 ? CAMERA_MATCH_TIME : CAMERA_MATCH_SEQ) && out.trigger_seq == 500 + i,
                         "frame %d: %d seq %lld", i, r, (long long)out.trigger_seq);
    }
    RS_CHECK(m.frames_without_trigger == 0 && m.triggers_without_frame == 0 && m.relocks == 0);
}

static void matcher_keeps_the_sequence_when_the_reports_move_onto_gps_time(void)
{
    /* the board's reports are on the host base (FREE) until the host's time base locks, then on GPS time; the
       frames' estimates follow a few frames later: the sequence goes on by the frame count, and times on
       different bases are never compared; the host-base reports' own jitter does not break the tie */
    static camera_matcher_t m;
    camera_matcher_init(&m, 5000000LL);
    camera_trigger_t out;
    const int64_t gps_minus_host = 1481545000000000000LL;
    for (int i = 0; i < 30; i++) {
        int64_t T_host = 5000000000LL + i * 100000000LL;
        int board_gps = i >= 10, frame_gps = i >= 14;
        /* on the host base the reports carry the host's scheduling: up to 1.5 ms late */
        int64_t host_late = board_gps ? 0 : (int64_t)((i * 7919) % 1500) * 1000;
        camera_trigger_t tr = {.trigger_seq = 700 + i, .t_ns = T_host + (board_gps ? gps_minus_host : host_late),
                               .sync = (int8_t)board_gps};
        camera_matcher_add_trigger(&m, &tr);
        camera_match_frame_t f = {.frame_id = (uint64_t)i + 1, .t_dev_ns = dev_of(T_host),
                                  .t_est_sync = (int8_t)frame_gps,
                                  .t_est_ns = T_host + 3000000LL + (frame_gps ? gps_minus_host : 0)};
        int r = camera_matcher_frame(&m, &f, 1, &out);
        if (i >= 1)
            RS_CHECK_MSG(r != CAMERA_MATCH_NONE && out.trigger_seq == 700 + i, "frame %d: %d seq %lld", i, r,
                         (long long)out.trigger_seq);
    }
    RS_CHECK(m.frames_without_trigger == 0 && m.relocks == 0);
}

/* issue 14 (found by fuzz_camera_frames, fuzz_c_subscribers): a corrupt 64-bit block id counted 2^63 frames
 * missing (negative in HEALTH); a TRIGGER report with a time near INT64_MAX overflowed the matcher's arithmetic */
static void corrupt_ids_and_reports_are_refused_not_counted(void)
{
    camera_frame_ids_t f = {0};
    camera_frame_ids_update(&f, 70000);
    RS_CHECK(camera_frame_ids_update(&f, 70003) == 2);
    RS_CHECK(camera_frame_ids_update(&f, 0xF500000000000000ull) == -1);
    RS_CHECK(f.missing == 2 && f.duplicates == 1);
    RS_CHECK(camera_frame_ids_update(&f, 0xF500000000000001ull) == 0);
    camera_matcher_t m;
    camera_matcher_init(&m, 2000000);
    camera_trigger_t bad = {.trigger_seq = 5, .t_ns = 6701356245527299048LL, .sync = 1};
    camera_matcher_add_trigger(&m, &bad);
    bad.t_ns = 1000000000;
    bad.trigger_seq = -3242591731706757120LL;
    camera_matcher_add_trigger(&m, &bad);
    RS_CHECK(m.triggers.n == 0 && m.triggers_rejected == 2);
    camera_trigger_t ok = {.trigger_seq = 1, .t_ns = 1000000000, .sync = 1};
    camera_matcher_add_trigger(&m, &ok);
    camera_match_frame_t fr = {.frame_id = 1, .t_dev_ns = INT64_MIN + 5, .t_est_ns = 1000001000, .t_est_sync = 1};
    camera_trigger_t out;
    RS_CHECK(camera_matcher_frame(&m, &fr, 1, &out) == CAMERA_MATCH_NONE && m.frames_rejected == 1);
    RS_CHECK(m.triggers.n == 1 && m.frames_without_trigger == 0);
}

int main(void)
{
    RS_RUN(corrupt_ids_and_reports_are_refused_not_counted);
    RS_RUN(matcher_keeps_the_sequence_when_the_reports_move_onto_gps_time);
    RS_RUN(matcher_keeps_the_sequence_across_a_step_of_the_camera_clock);
    RS_RUN(matcher_on_a_loaded_box_gives_every_frame_its_own_trigger);
    RS_RUN(matcher_counts_a_lost_frame_as_a_trigger_without_frame);
    RS_RUN(matcher_finds_the_trigger_the_camera_missed_by_its_clock);
    RS_RUN(matcher_flags_a_frame_without_trigger_and_keeps_the_sequence);
    RS_RUN(matcher_waits_for_a_report_still_on_its_way);
    RS_RUN(matcher_ties_back_the_frames_it_acquired_on);
    RS_RUN(matcher_counts_a_missed_trigger_and_the_cameras_own_frame);
    RS_RUN(matcher_ties_frames_to_free_reports_by_the_boards_timer);
    RS_RUN(matcher_ties_back_a_frame_whose_free_report_was_stamped_late);
    RS_RUN(matcher_late_lock_corrects_itself);
    RS_RUN(frame_ids_count_no_gap_in_sequence);
    RS_RUN(tracked_match_learns_the_frames_transport_delay);
    RS_RUN(tracked_match_reacquires_after_a_step);
    RS_RUN(frame_ids_wrap_from_65535_to_1_skipping_0);
    RS_RUN(frame_ids_count_gaps_across_the_wrap);
    RS_RUN(frame_ids_flag_duplicates_without_counting_missing);
    RS_RUN(frame_ids_64bit_extended_ids_count_gaps);
    RS_RUN(triggers_match_the_nearest_within_tolerance);
    RS_RUN(mono12packed_unpacks_two_pixels_from_three_bytes);
    RS_RUN(ptp_tai_to_gps_shifts_by_the_epochs_and_19_s);
    RS_RUN(ptp_only_slave_is_locked);
    RS_RUN(ptp_frame_needs_the_whole_exposure_inside_the_slave_run);
    RS_DONE();
}
