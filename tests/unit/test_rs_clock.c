/* Unit tests of the passive-sync time core (lower envelope with skew) and counter unwrapping. */
#include "rs_clock.h"
#include "rs_test.h"

#include <stdint.h>

#define TICK_NS 5000000LL   /* 200 Hz counter */

/* USB-like delivery delay: floor, scheduler jitter, latency-timer holds up to 16 ms, a heavy tail to 20 ms */
static int64_t usb_delay_ns(void)
{
    double d = 30e3 + rs_rng_exp(150e3);
    if (rs_rng_uniform() < 0.3)
        d += rs_rng_uniform() * 16e6;
    if (rs_rng_uniform() < 0.01) {
        double tail = 1e6 / pow(1.0 - rs_rng_uniform(), 1.0 / 1.2);
        d += tail > 20e6 ? 20e6 : tail;
    }
    return (int64_t)d;
}

/* runs seconds of a device at ppm drift; returns p99 |map - true arrival floor| after warmup_s, in ns */
static double run_drift(double ppm, double seconds, double warmup_s, double *skew_ppm, double *max_err)
{
    rs_clock_config_t cfg = rs_clock_config_default(TICK_NS);
    rs_clock_t *c = rs_clock_new(&cfg);
    int n = (int)(seconds * 200);
    double *err = malloc(sizeof(double) * (size_t)n);
    int m = 0;
    int64_t t0 = 1000000000000LL;
    *max_err = 0;
    for (int k = 0; k < n; k++) {
        int64_t t_true = t0 + (int64_t)((double)k * TICK_NS * (1.0 + ppm * 1e-6));
        int64_t t_arr = t_true + usb_delay_ns();
        int64_t est = rs_clock_update(c, 40000 + k, t_arr);
        /* the envelope sits on the delay floor (30 us): compare against it */
        double e = (double)(est - (t_true + 30000));
        if (k >= warmup_s * 200) {
            err[m++] = fabs(e);
            if (fabs(e) > *max_err)
                *max_err = fabs(e);
        }
    }
    *skew_ppm = rs_clock_skew_ppm(c);
    double p99 = m ? rs_quantile(err, m, 0.99) : 0;
    free(err);
    rs_clock_free(c);
    return p99;
}

static void rs_clock_tracks_plus_100ppm_drift_under_usb_delays(void)
{
    rs_rng_seed(1);
    double skew, maxe;
    double p99 = run_drift(100.0, 300.0, 5.0, &skew, &maxe);
    printf("  +100 ppm: p99 %.1f us, max %.1f us, skew %.3f ppm\n", p99 / 1e3, maxe / 1e3, skew);
    RS_CHECK_MSG(p99 < 50e3, "p99 %.1f us", p99 / 1e3);
    RS_CHECK_NEAR(skew, 100.0, 2.0);
}

static void rs_clock_tracks_minus_100ppm_drift_under_usb_delays(void)
{
    rs_rng_seed(2);
    double skew, maxe;
    double p99 = run_drift(-100.0, 300.0, 5.0, &skew, &maxe);
    printf("  -100 ppm: p99 %.1f us, max %.1f us, skew %.3f ppm\n", p99 / 1e3, maxe / 1e3, skew);
    RS_CHECK_MSG(p99 < 50e3, "p99 %.1f us", p99 / 1e3);
    RS_CHECK_NEAR(skew, -100.0, 2.0);
}

static void rs_clock_ignores_heavy_tailed_delay_bursts(void)
{
    /* every tenth second a 20 ms burst delays everything: the map must not move */
    rs_rng_seed(3);
    rs_clock_config_t cfg = rs_clock_config_default(TICK_NS);
    rs_clock_t *c = rs_clock_new(&cfg);
    double worst = 0;
    for (int k = 0; k < 200 * 120; k++) {
        int64_t t_true = 5000000000LL + (int64_t)k * TICK_NS;
        int64_t delay = 30000 + (int64_t)rs_rng_exp(100e3);
        if ((k / 200) % 10 == 9)
            delay += 20000000;
        int64_t est = rs_clock_update(c, k, t_true + delay);
        if (k > 200 * 5 && fabs((double)(est - t_true - 30000)) > worst)
            worst = fabs((double)(est - t_true - 30000));
    }
    printf("  bursts: max %.1f us\n", worst / 1e3);
    RS_CHECK_MSG(worst < 50e3, "max %.1f us", worst / 1e3);
    RS_CHECK(rs_clock_resets(c) == 0);
    rs_clock_free(c);
}

static void rs_unwrap_extends_16bit_counter_through_wraps(void)
{
    rs_unwrap_t u;
    rs_unwrap_init(&u, 16, TICK_NS);
    int64_t out = 0, prev = 0;
    int resets = 0, bad = 0;
    /* 400 s at 200 Hz wraps the counter once, starting near the top */
    for (int k = 0; k < 200 * 400; k++) {
        uint16_t raw = (uint16_t)(65000 + k);
        int64_t host = 1000000000LL + (int64_t)k * TICK_NS + (int64_t)(rs_rng_uniform() * 16e6);
        resets += rs_unwrap_update(&u, raw, host, &out);
        if (k > 0 && out != prev + 1)
            bad++;
        prev = out;
    }
    RS_CHECK(resets == 0);
    RS_CHECK(bad == 0);
    RS_CHECK(out == 65000 + 200 * 400 - 1);
}

static void rs_unwrap_counts_wraps_across_a_long_gap(void)
{
    rs_unwrap_t u;
    rs_unwrap_init(&u, 16, TICK_NS);
    int64_t out;
    rs_unwrap_update(&u, 100, 0, &out);
    /* a 10-minute gap: 120000 ticks, almost two wraps */
    int64_t ticks = 120000;
    int r = rs_unwrap_update(&u, (uint16_t)(100 + ticks), ticks * TICK_NS + 3000000, &out);
    RS_CHECK(r == 0);
    RS_CHECK(out == 100 + ticks);
    /* a dropped burst of 7 frames is a step of 8, not a reset */
    r = rs_unwrap_update(&u, (uint16_t)(100 + ticks + 8), (ticks + 8) * TICK_NS + 1000000, &out);
    RS_CHECK(r == 0 && out == 100 + ticks + 8);
}

static void rs_unwrap_reports_device_reset_and_stays_monotonic(void)
{
    rs_unwrap_t u;
    rs_unwrap_init(&u, 16, TICK_NS);
    int64_t out, prev = 0;
    for (int k = 0; k < 1000; k++)
        rs_unwrap_update(&u, (uint16_t)(30000 + k), (int64_t)k * TICK_NS, &prev);
    /* the device restarts 2 s later with counter 0 */
    int r = rs_unwrap_update(&u, 0, (1000 + 400) * TICK_NS, &out);
    RS_CHECK(r == 1);
    RS_CHECK(out > prev);
    int64_t after = out;
    r = rs_unwrap_update(&u, 1, (1000 + 401) * TICK_NS, &out);
    RS_CHECK(r == 0 && out == after + 1);
}

static void rs_unwrap_takes_a_host_stall_for_no_reset(void)
{
    /* the reader is not scheduled for 300 ms: the next frame (counter + 1) arrives 60 ticks of host time later */
    rs_unwrap_t u;
    rs_unwrap_init(&u, 16, TICK_NS);
    int64_t out;
    for (int k = 0; k < 100; k++)
        RS_CHECK(rs_unwrap_update(&u, (uint16_t)k, (int64_t)k * TICK_NS, &out) == 0);
    int r = rs_unwrap_update(&u, 100, 99 * TICK_NS + 300000000LL, &out);
    RS_CHECK(r == 0);
    RS_CHECK(out == 100);
    /* the buffered frames follow in a burst */
    for (int k = 101; k < 160; k++) {
        r = rs_unwrap_update(&u, (uint16_t)k, 99 * TICK_NS + 300000000LL + (k - 100) * 1000, &out);
        RS_CHECK(r == 0 && out == k);
    }
}

/* an INS validity time: 100 us ticks, one telegram every 1000 ticks (10 Hz), a 32-bit counter */
#define INS_TICK_NS 100000LL
#define INS_STEP 1000

static void rs_unwrap_takes_late_and_batched_telegrams_for_no_reset(void)
{
    rs_unwrap_t u;
    rs_unwrap_init(&u, 32, INS_TICK_NS);
    int64_t out;
    int resets = 0, wrong = 0;
    int64_t host0 = 5000000000LL;
    uint32_t v0 = 155000;
    for (int k = 0; k < 60; k++) {
        int64_t on_time = host0 + (int64_t)k * INS_STEP * INS_TICK_NS + 2000000;
        int64_t host = on_time;
        if (k == 20)
            host += 80000000;                        /* this telegram arrives 80 ms late, the next on time */
        if (k >= 30 && k <= 32)
            host = host0 + 32LL * INS_STEP * INS_TICK_NS + 3000000;  /* a 250 ms stall: three in one read */
        if (k == 40 || k == 41)
            host = host0 + 41LL * INS_STEP * INS_TICK_NS + 95000000; /* two in one read, both late */
        resets += rs_unwrap_update(&u, v0 + (uint32_t)k * INS_STEP, host, &out);
        wrong += out != (int64_t)v0 + (int64_t)k * INS_STEP;
    }
    RS_CHECK_MSG(resets == 0, "%d resets", resets);
    RS_CHECK_MSG(wrong == 0, "%d telegrams mis-unwrapped", wrong);
}

static void rs_unwrap_takes_a_stall_longer_than_the_allowance_for_no_reset(void)
{
    /* a 10 Hz INS validity time and a 200 Hz frame counter: the host reads nothing for 3 s, then the backlog
       arrives at once (its first sample the one after the last read, what overflowed a gap after it): no reset */
    for (int dev = 0; dev < 2; dev++) {
        int64_t tick = dev ? INS_TICK_NS : TICK_NS, step = dev ? INS_STEP : 1;
        rs_unwrap_t u;
        rs_unwrap_init(&u, dev ? 32 : 16, tick);
        int64_t out, host0 = 2000000000LL, period = step * tick;
        int resets = 0, wrong = 0;
        for (int k = 0; k < 200; k++) {
            int64_t host = host0 + k * period + 1000000;
            int64_t kk = k;
            if (k >= 100 && k < 110)
                host = host0 + 100 * period + 3000000000LL; /* 10 samples kept through a 3 s stall ... */
            if (k >= 110)
                kk = k + (3000000000LL / period); /* ... the rest of it lost */
            resets += rs_unwrap_update(&u, (uint32_t)(1000 + kk * step), host + (kk - k) * period, &out);
            wrong += out != 1000 + kk * step;
        }
        RS_CHECK_MSG(resets == 0 && wrong == 0, "%s: %d resets, %d mis-unwrapped", dev ? "INS" : "IMU", resets, wrong);
        /* a counter that restarts after such a silence is still a reset */
        int64_t h = host0 + 500 * period;
        RS_CHECK_MSG(rs_unwrap_update(&u, (uint32_t)(7 * step), h, &out) == 1, "%s restart not seen",
                     dev ? "INS" : "IMU");
    }
}

static void rs_unwrap_survives_ten_minutes_of_a_loaded_host(void)
{
    /* arrivals late by 0.1 to 3 ms, a tenth by up to 150 ms, one in a hundred after a stall of up to 1 s */
    rs_rng_seed(11);
    rs_unwrap_t u;
    rs_unwrap_init(&u, 32, INS_TICK_NS);
    int64_t out, host0 = 1000000000LL, last_host = 0;
    int resets = 0, wrong = 0;
    for (int k = 0; k < 6000; k++) {
        int64_t t = host0 + (int64_t)((double)k * INS_STEP * INS_TICK_NS * (1 + 40e-6));
        double late = 100e3 + rs_rng_exp(1e6);
        if (rs_rng_uniform() < 0.1)
            late += rs_rng_uniform() * 150e6;
        if (rs_rng_uniform() < 0.01)
            late += rs_rng_uniform() * 1e9;
        int64_t host = t + (int64_t)late;
        if (host < last_host)
            host = last_host;                        /* a late telegram holds back those read after it */
        last_host = host;
        resets += rs_unwrap_update(&u, 7u + (uint32_t)k * INS_STEP, host, &out);
        wrong += out != 7 + (int64_t)k * INS_STEP;
    }
    RS_CHECK_MSG(resets == 0, "%d resets", resets);
    RS_CHECK_MSG(wrong == 0, "%d telegrams mis-unwrapped", wrong);
}

static void rs_unwrap_still_sees_an_ins_restart_and_a_jump_ahead(void)
{
    rs_unwrap_t u;
    rs_unwrap_init(&u, 32, INS_TICK_NS);
    int64_t out, prev = 0, host = 0;
    for (int k = 0; k < 300; k++) {             /* 30 s: the anchor has moved on once */
        host = 1000000000LL + (int64_t)k * INS_STEP * INS_TICK_NS + 1000000;
        RS_CHECK(rs_unwrap_update(&u, 50000u + (uint32_t)k * INS_STEP, host, &prev) == 0);
    }
    /* the validity time runs 300 ms ahead of the host clock: no arrival delay explains that */
    host += INS_STEP * INS_TICK_NS;
    int r = rs_unwrap_update(&u, 50000u + 300u * INS_STEP + 3000u, host, &out);
    RS_CHECK(r == 1);
    RS_CHECK(out > prev);
    prev = out;
    /* the INS restarts: its validity time starts again near 0 */
    host += 2000000000LL;
    r = rs_unwrap_update(&u, 1200, host, &out);
    RS_CHECK(r == 1);
    RS_CHECK(out > prev);
    int64_t after = out;
    r = rs_unwrap_update(&u, 1200 + INS_STEP, host + INS_STEP * INS_TICK_NS, &out);
    RS_CHECK(r == 0 && out == after + INS_STEP);
}

static void rs_clock_relearns_after_device_reset(void)
{
    /* the service resets the clock when the unwrapper says so; a jump backwards is also caught here */
    rs_rng_seed(4);
    rs_clock_config_t cfg = rs_clock_config_default(TICK_NS);
    rs_clock_t *c = rs_clock_new(&cfg);
    int64_t host0 = 2000000000LL;
    for (int k = 0; k < 200 * 30; k++)
        rs_clock_update(c, 50000 + k, host0 + (int64_t)k * TICK_NS + 30000 + (int64_t)rs_rng_exp(100e3));
    /* reset: the counter starts again from 0 at a later host time */
    int64_t host1 = host0 + 200LL * 32 * TICK_NS;
    double worst_late = 0;
    for (int k = 0; k < 200 * 30; k++) {
        int64_t t_true = host1 + (int64_t)((double)k * TICK_NS * (1 + 20e-6));
        int64_t est = rs_clock_update(c, k, t_true + 30000 + (int64_t)rs_rng_exp(100e3));
        if (k > 200 * 5 && fabs((double)(est - t_true - 30000)) > worst_late)
            worst_late = fabs((double)(est - t_true - 30000));
    }
    RS_CHECK(rs_clock_resets(c) >= 1);
    RS_CHECK_MSG(worst_late < 50e3, "after reset max %.1f us", worst_late / 1e3);
    rs_clock_free(c);
}

static void rs_clock_resumes_after_long_gap(void)
{
    rs_rng_seed(5);
    rs_clock_config_t cfg = rs_clock_config_default(TICK_NS);
    rs_clock_t *c = rs_clock_new(&cfg);
    double ppm = 60.0;
    double worst = 0;
    for (int k = 0; k < 200 * 700; k++) {
        if (k >= 200 * 40 && k < 200 * 640)
            continue;                    /* 10 minutes without data */
        int64_t t_true = 3000000000LL + (int64_t)((double)k * TICK_NS * (1 + ppm * 1e-6));
        int64_t est = rs_clock_update(c, k, t_true + 30000 + (int64_t)rs_rng_exp(150e3));
        double e = fabs((double)(est - t_true - 30000));
        /* right after the gap the last skew carries the map: 1 s of data is enough */
        if ((k > 200 * 5 && k < 200 * 40) || k > 200 * 641)
            if (e > worst)
                worst = e;
    }
    printf("  gap: max %.1f us, skew %.2f ppm\n", worst / 1e3, rs_clock_skew_ppm(c));
    RS_CHECK_MSG(worst < 100e3, "max %.1f us", worst / 1e3);
    RS_CHECK_NEAR(rs_clock_skew_ppm(c), ppm, 3.0);
    rs_clock_free(c);
}

int main(void)
{
    RS_RUN(rs_clock_tracks_plus_100ppm_drift_under_usb_delays);
    RS_RUN(rs_clock_tracks_minus_100ppm_drift_under_usb_delays);
    RS_RUN(rs_clock_ignores_heavy_tailed_delay_bursts);
    RS_RUN(rs_unwrap_extends_16bit_counter_through_wraps);
    RS_RUN(rs_unwrap_counts_wraps_across_a_long_gap);
    RS_RUN(rs_unwrap_reports_device_reset_and_stays_monotonic);
    RS_RUN(rs_unwrap_takes_a_host_stall_for_no_reset);
    RS_RUN(rs_unwrap_takes_late_and_batched_telegrams_for_no_reset);
    RS_RUN(rs_unwrap_takes_a_stall_longer_than_the_allowance_for_no_reset);
    RS_RUN(rs_unwrap_survives_ten_minutes_of_a_loaded_host);
    RS_RUN(rs_unwrap_still_sees_an_ins_restart_and_a_jump_ahead);
    RS_RUN(rs_clock_relearns_after_device_reset);
    RS_RUN(rs_clock_resumes_after_long_gap);
    RS_DONE();
}
