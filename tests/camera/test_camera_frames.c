/* test_camera_frames: frame-id gap counting (16-bit, skips 0, wraps), trigger matching, PTP time, Mono12Packed unpacking. */
#include "camera_frames.h"
#include "rs_test.h"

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

int main(void)
{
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
