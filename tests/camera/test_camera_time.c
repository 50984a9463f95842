/* test_camera_time: which time a camera frame takes (trigger board, PTP, latched counter, passive sync), no Aravis. */
#include "camera_time.h"
#include "rs_test.h"

#include <string.h>

#define MS 1000000LL
#define S 1000000000LL
#define EXPOSURE_NS (4 * MS)
#define HOST0 (1000 * S)          /* host CLOCK_MONOTONIC of the camera clock's zero, ns */
#define GPS0_S 1400000000LL       /* GPS second of the first PPS edge */
#define TAI_CAM0 ((GPS0_S * S) + CAMERA_PTP_TAI_MINUS_GPS_NS) /* a PTP camera's TAI clock at the first edge */

static rs_clock_t *new_clock(void)
{
    rs_clock_config_t cfg = rs_clock_config_default(1);
    return rs_clock_new(&cfg);
}

/* a time base locked on edges at host HOST0 + k s labelled GPS0_S + k (host and GPS tick together) */
static rs_timebase_t *locked_timebase(int edges)
{
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k < edges; k++)
        rs_timebase_add_edge(tb, HOST0 + k * S, GPS0_S + k);
    return tb;
}

static camera_triggers_t *reports_every_100ms(int n, int64_t t0_ns)
{
    static camera_triggers_t t;
    memset(&t, 0, sizeof(t));
    for (int i = 0; i < n; i++) {
        camera_trigger_t r = {.trigger_seq = 500 + i, .t_ns = t0_ns + i * 100 * MS, .sync = RS_SYNC_LOCKED,
                              .t_sigma_ns = 80};
        camera_triggers_add(&t, &r);
    }
    return &t;
}

static void passive_time_from_frames_is_the_middle_of_exposure_on_the_arrival_envelope(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = rs_timebase_new(); /* no PPS: FREE, host time */
    camera_frame_time_t f;
    /* the leader leaves at the end of exposure; arrivals are late by 0..3 ms of transport */
    for (int i = 0; i < 40; i++) {
        int64_t t_dev = i * 50 * MS;
        int64_t delay = (i % 4) * MS;
        camera_time_begin(&f, t_dev, HOST0 + t_dev + EXPOSURE_NS + delay, EXPOSURE_NS, clk, 0, tb, 0, CAMERA_PTP_TAI);
        if (i == 0)  /* the first frame is the envelope itself */
            RS_CHECK(f.t_passive_ns == HOST0 + EXPOSURE_NS / 2);
    }
    /* a late frame (3 ms): the envelope takes its transport off */
    RS_CHECK_NEAR(f.t_passive_ns, HOST0 + 39 * 50 * MS + EXPOSURE_NS / 2, 20000);
    RS_CHECK(f.passive_sync == RS_SYNC_FREE && f.passive_sigma_ns == 0);
    RS_CHECK(!f.ptp_candidate && !camera_time_needs_ptp_poll(&f));
    camera_time_t t;
    camera_time_choose(&f, NULL, &t);
    RS_CHECK(t.source == CAMERA_TIME_PASSIVE && t.t_ns == f.t_passive_ns && t.trigger_seq == -1);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void latched_counter_maps_the_exposure_start_and_the_frame_does_not_feed_the_clock(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = rs_timebase_new();
    for (int i = 0; i < 20; i++)  /* latch pairs: camera counter and the host time of the latch */
        rs_clock_update(clk, i * 250 * MS, HOST0 + i * 250 * MS);
    int64_t before = rs_clock_map(clk, 6 * S);
    camera_frame_time_t f;
    int64_t t_dev = 5 * S + 7 * MS;
    /* a frame 43 ms late (a full frame's transfer): no trace of it in its time */
    camera_time_begin(&f, t_dev, HOST0 + t_dev + EXPOSURE_NS + 43 * MS, EXPOSURE_NS, clk, 1, tb, 0, CAMERA_PTP_TAI);
    RS_CHECK_NEAR(f.t_passive_ns, HOST0 + t_dev + EXPOSURE_NS / 2, 1000);
    RS_CHECK(rs_clock_map(clk, 6 * S) == before);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void passive_time_is_gps_time_once_the_pps_time_base_is_locked(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = locked_timebase(12);
    camera_frame_time_t f;
    int64_t t_dev = 11 * S + 300 * MS;
    camera_time_begin(&f, t_dev, HOST0 + t_dev + EXPOSURE_NS, EXPOSURE_NS, clk, 0, tb, 0, CAMERA_PTP_TAI);
    RS_CHECK(f.passive_sync == RS_SYNC_LOCKED);
    RS_CHECK_NEAR(f.t_passive_ns, GPS0_S * S + t_dev + EXPOSURE_NS / 2, 5000);
    RS_CHECK(f.passive_sigma_ns > 0);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

/* a PTP-slave frame (camera clock on TAI) whose passive estimate lies 43 ms late of its exposure */
static void ptp_frame(camera_frame_time_t *f, rs_clock_t *clk, const rs_timebase_t *tb, int64_t since_first_edge_ns,
                      int slave)
{
    int64_t t_dev = TAI_CAM0 + since_first_edge_ns;
    rs_clock_reset(clk);
    camera_time_begin(f, t_dev, HOST0 + since_first_edge_ns + EXPOSURE_NS + 43 * MS, EXPOSURE_NS, clk, 0, tb, slave,
                      CAMERA_PTP_TAI);
}

static void trigger_report_comes_first_over_ptp_and_passive(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = locked_timebase(12);
    camera_triggers_t *trig = reports_every_100ms(30, GPS0_S * S + 9 * S);
    camera_trigger_lock_t lock = {0};
    camera_frame_time_t f;
    ptp_frame(&f, clk, tb, 9 * S + 1200 * MS, 1); /* exposed by report 512 */
    RS_CHECK(camera_time_needs_ptp_poll(&f));
    RS_CHECK(camera_time_match_trigger(&f, trig, &lock, 5 * MS) == 1);
    RS_CHECK(f.trigger.trigger_seq == 512 && lock.locked);
    RS_CHECK(!camera_time_needs_ptp_poll(&f));
    camera_ptp_poll_state_t poll = {.slave_now = 1, .slave_since_ns = 1, .guard_ns = 100 * MS};
    camera_time_t t;
    camera_time_choose(&f, &poll, &t);
    RS_CHECK(t.source == CAMERA_TIME_TRIGGER && t.trigger_seq == 512);
    RS_CHECK(t.t_ns == GPS0_S * S + 9 * S + 1200 * MS + EXPOSURE_NS / 2);
    RS_CHECK(t.sync == RS_SYNC_LOCKED && t.t_sigma_ns == 80);
    RS_CHECK(camera_time_trigger_missed(&f, trig, &lock) == 0); /* a matched frame is no miss */
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void ptp_time_when_the_camera_was_a_slave_from_before_exposure_to_the_poll_after_arrival(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = locked_timebase(12);
    camera_frame_time_t f;
    ptp_frame(&f, clk, tb, 10 * S, 1);
    camera_ptp_poll_state_t poll = {.slave_now = 1, .slave_since_ns = HOST0 + 5 * S, .guard_ns = 100 * MS};
    camera_time_t t;
    camera_time_choose(&f, &poll, &t);
    RS_CHECK(t.source == CAMERA_TIME_PTP && t.sync == RS_SYNC_LOCKED && t.trigger_seq == -1);
    RS_CHECK(t.t_ns == GPS0_S * S + 10 * S + EXPOSURE_NS / 2); /* exact: TAI - (315964800 + 19) s */
    RS_CHECK(t.t_sigma_ns == (float)CAMERA_TIME_PTP_SIGMA_FLOOR_NS);
    poll.offset_valid = 1;
    poll.offset_ns = -1200;
    camera_time_choose(&f, &poll, &t);
    RS_CHECK(t.t_sigma_ns == 1200.0f);
    poll.offset_ns = 90;
    camera_time_choose(&f, &poll, &t);
    RS_CHECK(t.t_sigma_ns == (float)CAMERA_TIME_PTP_SIGMA_FLOOR_NS);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void ptp_master_on_gps_time_needs_no_conversion(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = rs_timebase_new();
    camera_frame_time_t f;
    int64_t t_dev = GPS0_S * S + 77 * MS;
    camera_time_begin(&f, t_dev, HOST0 + 5 * S, EXPOSURE_NS, clk, 0, tb, 1, CAMERA_PTP_GPS);
    camera_ptp_poll_state_t poll = {.slave_now = 1, .slave_since_ns = HOST0, .guard_ns = 100 * MS};
    camera_time_t t;
    camera_time_choose(&f, &poll, &t);
    RS_CHECK(t.source == CAMERA_TIME_PTP && t.t_ns == t_dev + EXPOSURE_NS / 2);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void ptp_candidate_falls_back_to_passive_unless_slave_throughout(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = locked_timebase(12);
    camera_frame_time_t f;
    camera_time_t t;
    ptp_frame(&f, clk, tb, 10 * S, 1);
    /* the poll after its arrival read Listening: the master was lost */
    camera_ptp_poll_state_t lost = {.slave_now = 0, .slave_since_ns = 0, .guard_ns = 100 * MS};
    camera_time_choose(&f, &lost, &t);
    RS_CHECK(t.source == CAMERA_TIME_PASSIVE && t.t_ns == f.t_passive_ns && t.sync == f.passive_sync);
    /* the run of Slave readings began after its exposure had started (within the guard) */
    camera_ptp_poll_state_t late = {.slave_now = 1, .slave_since_ns = f.t_host_ns - EXPOSURE_NS - 50 * MS,
                                    .guard_ns = 100 * MS};
    camera_time_choose(&f, &late, &t);
    RS_CHECK(t.source == CAMERA_TIME_PASSIVE);
    /* the camera went away before any poll */
    camera_time_choose(&f, NULL, &t);
    RS_CHECK(t.source == CAMERA_TIME_PASSIVE);
    /* a frame that arrived while the camera was no slave never takes PTP, even if a later poll reads Slave */
    ptp_frame(&f, clk, tb, 10 * S, 0);
    RS_CHECK(!camera_time_needs_ptp_poll(&f));
    camera_ptp_poll_state_t slave = {.slave_now = 1, .slave_since_ns = HOST0, .guard_ns = 100 * MS};
    camera_time_choose(&f, &slave, &t);
    RS_CHECK(t.source == CAMERA_TIME_PASSIVE);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void trigger_is_matched_on_the_ptp_time_when_the_passive_estimate_is_not_gps(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = rs_timebase_new(); /* FREE: the passive estimate is host time, nowhere near GPS */
    camera_triggers_t *trig = reports_every_100ms(30, GPS0_S * S + 9 * S);
    camera_trigger_lock_t lock = {0};
    camera_frame_time_t f;
    ptp_frame(&f, clk, tb, 9 * S + 700 * MS + 30000, 1); /* 30 us after report 507 */
    RS_CHECK(f.passive_sync == RS_SYNC_FREE);
    RS_CHECK(camera_time_match_trigger(&f, trig, &lock, 5 * MS) == 1 && f.trigger.trigger_seq == 507);
    /* not a PTP slave: nothing to match on but the passive estimate */
    ptp_frame(&f, clk, tb, 9 * S + 700 * MS, 0);
    RS_CHECK(camera_time_match_trigger(&f, trig, &lock, 5 * MS) == 0 && !f.trigger_matched);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void unmatched_frames_count_against_the_lock_and_a_retry_can_still_match(void)
{
    rs_clock_t *clk = new_clock();
    rs_timebase_t *tb = locked_timebase(12);
    camera_triggers_t *trig = reports_every_100ms(20, GPS0_S * S + 9 * S);
    camera_trigger_lock_t lock = {0};
    camera_frame_time_t f;
    ptp_frame(&f, clk, tb, 9 * S + 500 * MS, 0);
    RS_CHECK(camera_time_match_trigger(&f, trig, &lock, 5 * MS) && lock.locked);
    /* a frame whose report has not come yet (report 520 is not in) */
    camera_frame_time_t g;
    ptp_frame(&g, clk, tb, 9 * S + 2000 * MS, 0);
    g.t_passive_ns = f.t_passive_ns + 1500 * MS; /* same bias as f */
    camera_trigger_lock_t kept = lock;
    RS_CHECK(camera_time_match_trigger(&g, trig, &lock, 5 * MS) == 0);
    RS_CHECK(memcmp(&kept, &lock, sizeof(lock)) == 0); /* a failed try changes nothing */
    camera_trigger_t r = {.trigger_seq = 520, .t_ns = GPS0_S * S + 11 * S, .sync = RS_SYNC_LOCKED, .t_sigma_ns = 80};
    camera_triggers_add(trig, &r);
    RS_CHECK(camera_time_match_trigger(&g, trig, &lock, 5 * MS) == 1 && g.trigger.trigger_seq == 520);
    /* three misses in a row and the lock acquires again */
    camera_frame_time_t none = g;
    none.trigger_matched = 0;
    for (int i = 0; i < 3; i++)
        RS_CHECK(camera_time_trigger_missed(&none, trig, &lock) == 1);
    RS_CHECK(!lock.locked);
    /* no reports at all: nothing was missed */
    camera_triggers_t empty;
    memset(&empty, 0, sizeof(empty));
    RS_CHECK(camera_time_trigger_missed(&none, &empty, &lock) == 0);
    rs_clock_free(clk);
    rs_timebase_free(tb);
}

static void frames_wait_for_reports_only_while_the_board_reports(void)
{
    camera_triggers_t *trig = reports_every_100ms(3, 0);
    RS_CHECK(camera_time_trigger_expected(trig, HOST0, HOST0 + 1900 * MS));
    RS_CHECK(!camera_time_trigger_expected(trig, HOST0, HOST0 + 2000 * MS));
    camera_triggers_t empty;
    memset(&empty, 0, sizeof(empty));
    RS_CHECK(!camera_time_trigger_expected(&empty, HOST0, HOST0));
}

int main(void)
{
    RS_RUN(passive_time_from_frames_is_the_middle_of_exposure_on_the_arrival_envelope);
    RS_RUN(latched_counter_maps_the_exposure_start_and_the_frame_does_not_feed_the_clock);
    RS_RUN(passive_time_is_gps_time_once_the_pps_time_base_is_locked);
    RS_RUN(trigger_report_comes_first_over_ptp_and_passive);
    RS_RUN(ptp_time_when_the_camera_was_a_slave_from_before_exposure_to_the_poll_after_arrival);
    RS_RUN(ptp_master_on_gps_time_needs_no_conversion);
    RS_RUN(ptp_candidate_falls_back_to_passive_unless_slave_throughout);
    RS_RUN(trigger_is_matched_on_the_ptp_time_when_the_passive_estimate_is_not_gps);
    RS_RUN(unmatched_frames_count_against_the_lock_and_a_retry_can_still_match);
    RS_RUN(frames_wait_for_reports_only_while_the_board_reports);
    RS_DONE();
}
