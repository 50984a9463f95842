/* Unit tests of the host -> GPS time base: lock, gating, holdover, re-lock slew, against a simulated host clock. */
#include "rs_timebase.h"
#include "rs_test.h"

#include <stdint.h>
#include <string.h>

#define NS 1000000000LL
#define G0 1450000000LL /* a GPS second in 2025 */

/* host clock model: rate error r0 + a slow sinusoidal wander; host ns as a function of true GPS ns since G0 */
typedef struct host_model {
    double r0_ppm, wander_ppm, period_s;
    int64_t h0_ns;
} host_model_t;

static double host_offset_ns(const host_model_t *m, double T_ns)
{
    double T = T_ns * 1e-9;
    double w = m->wander_ppm * 1e-6 * m->period_s / (2 * M_PI) * (1 - cos(2 * M_PI * T / m->period_s));
    return (m->r0_ppm * 1e-6 * T + w) * 1e9;
}

static int64_t host_of_gps(const host_model_t *m, double T_ns)
{
    return m->h0_ns + (int64_t)llround(T_ns + host_offset_ns(m, T_ns));
}

/* true GPS ns since G0 of a host time (Newton on host_of_gps) */
static double gps_of_host(const host_model_t *m, int64_t h)
{
    double T = (double)(h - m->h0_ns);
    for (int i = 0; i < 4; i++) {
        double T1 = T + 1.0;
        double f = (double)(h - m->h0_ns) - (T + host_offset_ns(m, T));
        double d = (T1 + host_offset_ns(m, T1)) - (T + host_offset_ns(m, T));
        T += f / d;
    }
    return T;
}

/* mapping error of host time h, ns (map minus truth) */
static double map_error_ns(const rs_timebase_t *tb, const host_model_t *m, int64_t h, int *state, double *sigma)
{
    int64_t t;
    *state = rs_timebase_map(tb, h, &t, sigma);
    return (double)(t - G0 * NS) - gps_of_host(m, h);
}

typedef struct run_opts {
    host_model_t m;
    int seconds;
    double jitter_ns;
    double missing_frac;
    double spurious_per_s;   /* extra edges at random instants */
    int off200_at;           /* second whose edge comes 200 ms late (labelled), -1 none */
    int lost_from, lost_to;  /* PPS absent for seconds [from, to), -1 none */
    int samples_per_s;
} run_opts_t;

typedef struct run_result {
    double *err_locked;      /* |error| of LOCKED samples */
    int n_locked;
    int n_holdover;
    double max_step_ns;      /* worst jump between consecutive 1 ms samples, beyond the clock's own rate */
    int spurious_added;
    int spurious_accepted;   /* must stay 0 */
    int off200_accepted;     /* must stay 0 */
    int64_t rejected;
} run_result_t;

static run_result_t run(const run_opts_t *o, rs_timebase_t *tb)
{
    run_result_t r;
    memset(&r, 0, sizeof(r));
    r.err_locked = malloc(sizeof(double) * (size_t)o->seconds * (size_t)o->samples_per_s);
    for (int k = 0; k < o->seconds; k++) {
        int lost = o->lost_from >= 0 && k >= o->lost_from && k < o->lost_to;
        int64_t h = host_of_gps(&o->m, (double)k * NS) + (int64_t)llround(o->jitter_ns * rs_rng_normal());
        if (!lost && rs_rng_uniform() >= o->missing_frac) {
            if (k == o->off200_at)
                h += 200000000LL;
            int acc = rs_timebase_add_edge(tb, h, G0 + k);
            if (k == o->off200_at)
                r.off200_accepted += acc;
        }
        /* spurious edges during this second, labelled like a naive labeller would (or not at all) */
        double nsp = o->spurious_per_s;
        while (rs_rng_uniform() < nsp) {
            int64_t hs = host_of_gps(&o->m, ((double)k + 0.05 + 0.9 * rs_rng_uniform()) * NS);
            r.spurious_accepted += rs_timebase_add_edge(tb, hs, rs_rng_uniform() < 0.5 ? G0 + k : -1);
            r.spurious_added++;
            nsp -= 1.0;
        }
        /* samples during the second that follows this edge, mapped causally */
        for (int s = 0; s < o->samples_per_s; s++) {
            int64_t hs = host_of_gps(&o->m, ((double)k + (s + 0.5) / o->samples_per_s) * NS);
            int state;
            double sigma;
            double e = map_error_ns(tb, &o->m, hs, &state, &sigma);
            if (state == RS_SYNC_LOCKED)
                r.err_locked[r.n_locked++] = fabs(e);
            else if (state == RS_SYNC_HOLDOVER)
                r.n_holdover++;
        }
    }
    r.rejected = rs_timebase_rejected_edges(tb);
    return r;
}

static void free_tb_and(rs_timebase_t *tb, run_result_t *r)
{
    rs_timebase_free(tb);
    free(r->err_locked);
}

static void timebase_is_free_and_identity_before_lock(void)
{
    rs_timebase_t *tb = rs_timebase_new();
    int64_t t;
    double sigma = 5;
    RS_CHECK(rs_timebase_map(tb, 123456789, &t, &sigma) == RS_SYNC_FREE);
    RS_CHECK(t == 123456789 && sigma == 0.0);
    /* unlabelled edges never lock */
    for (int k = 0; k < 20; k++)
        RS_CHECK(rs_timebase_add_edge(tb, 1000 * NS + k * NS, -1) == 0);
    RS_CHECK(rs_timebase_map(tb, 1030 * NS, &t, NULL) == RS_SYNC_FREE);
    /* five labelled edges are not enough, the sixth locks */
    for (int k = 0; k < 5; k++)
        rs_timebase_add_edge(tb, 2000 * NS + k * NS, G0 + k);
    RS_CHECK(rs_timebase_map(tb, 2005 * NS, &t, NULL) == RS_SYNC_FREE);
    RS_CHECK(rs_timebase_add_edge(tb, 2005 * NS, G0 + 5) == 1);
    RS_CHECK(rs_timebase_map(tb, 2005 * NS + 500000000LL, &t, NULL) == RS_SYNC_LOCKED);
    RS_CHECK(t == (G0 + 5) * NS + 500000000LL);
    RS_CHECK(rs_timebase_locks(tb) == 1);
    rs_timebase_free(tb);
}

static void locked_p99(double r0_ppm, double *p99_out, double *max_out, run_result_t *keep)
{
    run_opts_t o = {
        .m = {.r0_ppm = r0_ppm, .wander_ppm = 0.5, .period_s = 1800, .h0_ns = 5000 * NS},
        .seconds = 3600, .jitter_ns = 1000, .missing_frac = 0.05, .spurious_per_s = 0.05,
        .off200_at = 1234, .lost_from = -1, .lost_to = -1, .samples_per_s = 20,
    };
    rs_timebase_t *tb = rs_timebase_new();
    run_result_t r = run(&o, tb);
    double rate = rs_timebase_rate_error_ppm(tb);
    /* the true host rate error at the end of the run */
    double T = 3600.0;
    double true_rate = r0_ppm + 0.5 * sin(2 * M_PI * T / 1800);
    RS_CHECK_NEAR(rate, true_rate, 0.05);
    RS_CHECK(r.n_locked > 3600 * 20 * 95 / 100);
    RS_CHECK(rs_timebase_missing_edges(tb) > 3600 * 3 / 100 && rs_timebase_missing_edges(tb) < 3600 * 7 / 100);
    RS_CHECK(r.spurious_added > 100 && r.spurious_accepted == 0 && r.off200_accepted == 0);
    RS_CHECK(r.rejected >= r.spurious_added * 9 / 10); /* unlabelled ones before the lock are not counted */
    RS_CHECK(rs_timebase_steps(tb) == 0);
    *p99_out = rs_quantile(r.err_locked, r.n_locked, 0.99);
    *max_out = r.err_locked[r.n_locked - 1];
    if (keep)
        *keep = r;
    free_tb_and(tb, &r);
}

static void timebase_locked_within_1us_p99_host_plus_50ppm_jitter_missing_spurious(void)
{
    double p99, mx;
    rs_rng_seed(11);
    locked_p99(+50.0, &p99, &mx, NULL);
    printf("     +50 ppm: LOCKED mapping error p99 %.0f ns, max %.0f ns\n", p99, mx);
    RS_CHECK_MSG(p99 < 1000.0, "p99 %.0f ns", p99);
}

static void timebase_locked_within_1us_p99_host_minus_50ppm_jitter_missing_spurious(void)
{
    double p99, mx;
    rs_rng_seed(12);
    locked_p99(-50.0, &p99, &mx, NULL);
    printf("     -50 ppm: LOCKED mapping error p99 %.0f ns, max %.0f ns\n", p99, mx);
    RS_CHECK_MSG(p99 < 1000.0, "p99 %.0f ns", p99);
}

static void timebase_rejects_edge_200ms_off_and_second_pulses(void)
{
    rs_rng_seed(13);
    host_model_t m = {.r0_ppm = 30, .wander_ppm = 0, .period_s = 1000, .h0_ns = 100 * NS};
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k < 30; k++)
        RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS) + (int64_t)(1000 * rs_rng_normal()), G0 + k) == (k >= 5));
    /* the edge of second 30 comes 200 ms late, labelled 30: rejected */
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 30.2 * NS), G0 + 30) == 0);
    /* a second pulse 300 us after the edge of 31, with and without a label: rejected; the real one accepted */
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 31.0 * NS), G0 + 31) == 1);
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 31.0003 * NS), G0 + 31) == 0);
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 31.0003 * NS), -1) == 0);
    /* a label off by one on a good edge: rejected, the label is not believed */
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 32.0 * NS), G0 + 33) == 0);
    /* an unlabelled good edge: labelled by the fit */
    RS_CHECK(rs_timebase_add_edge(tb, host_of_gps(&m, 33.0 * NS), -1) == 1);
    RS_CHECK(rs_timebase_last_gps_s(tb) == G0 + 33);
    RS_CHECK(rs_timebase_rejected_edges(tb) == 4);
    RS_CHECK(rs_timebase_missing_edges(tb) == 2); /* 30 and 32 */
    int64_t t;
    RS_CHECK(rs_timebase_map(tb, host_of_gps(&m, 33.5 * NS), &t, NULL) == RS_SYNC_LOCKED);
    RS_CHECK_NEAR((double)(t - (G0 * NS + 33500000000LL)), 0.0, 2000.0);
    rs_timebase_free(tb);
}

static void timebase_spurious_edges_before_lock_do_not_make_a_false_lock(void)
{
    rs_rng_seed(14);
    host_model_t m = {.r0_ppm = -40, .wander_ppm = 0, .period_s = 1000, .h0_ns = 100 * NS};
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k < 20; k++) {
        rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS), G0 + k);
        /* a spurious labelled edge between every pair of real ones */
        rs_timebase_add_edge(tb, host_of_gps(&m, (k + 0.1 + 0.8 * rs_rng_uniform()) * NS), G0 + k);
    }
    int64_t t;
    RS_CHECK(rs_timebase_map(tb, host_of_gps(&m, 19.5 * NS), &t, NULL) == RS_SYNC_LOCKED);
    RS_CHECK_NEAR((double)(t - (G0 * NS + 19500000000LL)), 0.0, 2000.0);
    rs_timebase_free(tb);
}

static void timebase_holdover_grows_below_10us_per_minute_after_10_minute_lock(void)
{
    rs_rng_seed(15);
    host_model_t m = {.r0_ppm = 50, .wander_ppm = 0.2, .period_s = 3600, .h0_ns = 777 * NS};
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k < 600; k++)
        rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS) + (int64_t)llround(1000 * rs_rng_normal()), G0 + k);
    int state;
    double sigma, e;
    e = map_error_ns(tb, &m, host_of_gps(&m, 601.0 * NS), &state, &sigma);
    RS_CHECK(state == RS_SYNC_LOCKED);
    e = map_error_ns(tb, &m, host_of_gps(&m, 602.6 * NS), &state, &sigma);
    RS_CHECK(state == RS_SYNC_HOLDOVER);
    double worst_ratio = 0, e60 = 0, e600 = 0;
    for (int s = 3; s <= 600; s++) {
        e = fabs(map_error_ns(tb, &m, host_of_gps(&m, (599.0 + s) * NS), &state, &sigma));
        RS_CHECK(state == RS_SYNC_HOLDOVER);
        if (e / sigma > worst_ratio)
            worst_ratio = e / sigma;
        /* growth below 10 us per minute of holdover (plus the 1 us of the lock itself) */
        RS_CHECK_MSG(e < 1000.0 + 10000.0 * s / 60.0, "after %d s: %.0f ns", s, e);
        if (s == 60)
            e60 = e;
        if (s == 600)
            e600 = e;
    }
    printf("     holdover error after 1 min %.0f ns, after 10 min %.0f ns; worst error/sigma %.2f\n", e60, e600, worst_ratio);
    RS_CHECK(e60 < 10000.0);
    RS_CHECK_MSG(worst_ratio < 3.0, "error beyond 3 stated sigma: %.2f", worst_ratio);
    rs_timebase_free(tb);
}

static void timebase_holdover_sigma_covers_a_host_rate_that_drifts(void)
{
    /* host +23 ppm whose rate drifts as holdover starts (a 10-minute thermal cycle of 0.15 ppm): about 4 us after a
       minute, as measured on a real host, which the stated sigma must cover (before: 2.2 us stated against 4.1-4.4
       us real) */
    rs_rng_seed(17);
    host_model_t m = {.r0_ppm = 23, .wander_ppm = 0.15, .period_s = 600, .h0_ns = 555 * NS};
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k <= 600; k++)
        rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS) + (int64_t)llround(1000 * rs_rng_normal()), G0 + k);
    double worst = 0, e60 = 0, s60 = 0;
    for (int s = 5; s <= 90; s++) {
        int state;
        double sigma;
        double e = fabs(map_error_ns(tb, &m, host_of_gps(&m, (600.0 + s) * NS), &state, &sigma));
        RS_CHECK(state == RS_SYNC_HOLDOVER);
        if (e / sigma > worst)
            worst = e / sigma;
        if (s == 60) {
            e60 = e;
            s60 = sigma;
        }
    }
    printf("     after 1 min of holdover: error %.0f ns, stated %.0f ns; worst error/sigma over 90 s %.2f\n", e60, s60,
           worst);
    RS_CHECK(e60 > 3000.0); /* the drift is there */
    RS_CHECK_MSG(worst <= 1.5, "holdover error %.2f stated sigmas", worst);
    rs_timebase_free(tb);
}

static void timebase_relocks_after_10_minutes_lost_without_a_step(void)
{
    rs_rng_seed(16);
    run_opts_t o = {
        .m = {.r0_ppm = -50, .wander_ppm = 0.2, .period_s = 3600, .h0_ns = 9000 * NS},
        .seconds = 2400, .jitter_ns = 1000, .missing_frac = 0.05, .spurious_per_s = 0.02,
        .off200_at = -1, .lost_from = 900, .lost_to = 1500, .samples_per_s = 20,
    };
    rs_timebase_t *tb = rs_timebase_new();
    /* run up to the loss, then step across the re-lock edge by edge, sampling every 1 ms */
    run_opts_t pre = o;
    pre.seconds = 1500;
    run_result_t r1 = run(&pre, tb);
    RS_CHECK(r1.n_holdover > 590 * 20);
    int64_t prev_t = 0, prev_h = 0;
    double max_step = 0, max_offset = 0;
    for (int k = 1500; k < 1530; k++) {
        int64_t h = host_of_gps(&o.m, (double)k * NS) + (int64_t)llround(1000 * rs_rng_normal());
        rs_timebase_add_edge(tb, h, G0 + k);
        for (int s = 0; s < 1000; s++) {
            int64_t hs = host_of_gps(&o.m, ((double)k + s * 0.001) * NS);
            int64_t t;
            rs_timebase_map(tb, hs, &t, NULL);
            if (prev_h) {
                /* the map's own increment against the host increment: 50 ppm of rate plus at most the slew */
                double step = fabs((double)(t - prev_t) - (double)(hs - prev_h));
                if (step > max_step)
                    max_step = step;
            }
            double e = fabs((double)(t - G0 * NS) - gps_of_host(&o.m, hs));
            if (k == 1500 && e > max_offset)
                max_offset = e;
            prev_t = t;
            prev_h = hs;
        }
    }
    printf("     re-lock after 10 min: offset slewed %.0f ns, worst 1 ms increment off by %.0f ns\n", max_offset, max_step);
    RS_CHECK_MSG(max_offset > 5000.0, "the test needs an offset to slew: %.0f ns", max_offset);
    /* 1 ms at 50 ppm host rate plus 100 ppm slew is 150 ns; a step would be the whole offset */
    RS_CHECK_MSG(max_step < 250.0, "step of %.0f ns", max_step);
    int64_t t;
    RS_CHECK(rs_timebase_map(tb, host_of_gps(&o.m, 1530.0 * NS), &t, NULL) == RS_SYNC_LOCKED);
    RS_CHECK(rs_timebase_steps(tb) == 0 && rs_timebase_locks(tb) >= 2);
    /* then LOCKED again and within 1 us p99 over the rest */
    run_opts_t post = o;
    post.seconds = 2400;
    rs_timebase_t *tb2 = rs_timebase_new();
    rs_rng_seed(17);
    run_result_t r2 = run(&post, tb2);
    double p99 = rs_quantile(r2.err_locked, r2.n_locked, 0.99);
    printf("     40 min with 10 min lost: LOCKED p99 %.0f ns, max %.0f ns\n", p99, r2.err_locked[r2.n_locked - 1]);
    RS_CHECK_MSG(p99 < 1000.0, "p99 %.0f ns", p99);
    free_tb_and(tb, &r1);
    free_tb_and(tb2, &r2);
}

static void timebase_relabelled_receiver_reacquires_with_a_step(void)
{
    /* the receiver's labels jump by one second for good (e.g. a leap-second setting changed) */
    host_model_t m = {.r0_ppm = 10, .wander_ppm = 0, .period_s = 1000, .h0_ns = 100 * NS};
    rs_timebase_t *tb = rs_timebase_new();
    for (int k = 0; k < 30; k++)
        rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS), G0 + k);
    int accepted = 0;
    for (int k = 30; k < 50; k++)
        accepted += rs_timebase_add_edge(tb, host_of_gps(&m, (double)k * NS), G0 + k + 1);
    RS_CHECK(rs_timebase_locks(tb) == 2 && rs_timebase_steps(tb) == 1);
    RS_CHECK(rs_timebase_last_gps_s(tb) == G0 + 50);
    RS_CHECK(accepted > 0);
    rs_timebase_free(tb);
}

static void timebase_config_rejects_bad_values(void)
{
    rs_timebase_config_t c = rs_timebase_config_default();
    c.window_edges = 2;
    RS_CHECK(rs_timebase_new_with(&c) == NULL);
    c = rs_timebase_config_default();
    c.gate_max_ns = 600000000LL;
    RS_CHECK(rs_timebase_new_with(&c) == NULL);
    c = rs_timebase_config_default();
    c.lock_edges = 40;
    RS_CHECK(rs_timebase_new_with(&c) == NULL);
    RS_CHECK(rs_timebase_map(NULL, 5, &(int64_t){0}, NULL) == RS_SYNC_FREE);
}

/* the shared test vector: the same inputs through the Python wrapper must give the same outputs */
static void vector_inputs(int i, int64_t *h, int64_t *g, const host_model_t *m)
{
    /* edges 0..99 with a gap 60..69, one spurious at 30.4, one unlabelled at 40 */
    *h = host_of_gps(m, (double)i * NS) + (int64_t)((i * 7919) % 2001 - 1000);
    *g = G0 + i;
    if (i == 40)
        *g = -1;
}

static int vector_write_or_check(const char *path, int write)
{
    host_model_t m = {.r0_ppm = 42.5, .wander_ppm = 0.3, .period_s = 600, .h0_ns = 3000 * NS};
    FILE *f = fopen(path, write ? "w" : "r");
    if (!f) {
        fprintf(stderr, "  cannot open test vector %s\n", path);
        return 0;
    }
    rs_timebase_t *tb = rs_timebase_new();
    int ok = 1;
    if (write)
        fprintf(f, "# rs_timebase test vector: E host_ns gps_s accepted | M host_ns t_ns state sigma_ns (test_rs_timebase --write-vector)\n");
    else {
        char line[256];
        if (!fgets(line, sizeof(line), f))
            ok = 0;
    }
    for (int i = 0; i < 100 && ok; i++) {
        int64_t h, g;
        vector_inputs(i, &h, &g, &m);
        int64_t hs[2] = {h, host_of_gps(&m, (i + 0.4) * NS)};
        int64_t gs[2] = {g, G0 + i};
        int nedge = i == 30 ? 2 : 1;
        if (i >= 60 && i < 70)
            nedge = 0;
        for (int e = 0; e < nedge; e++) {
            int acc = rs_timebase_add_edge(tb, hs[e], gs[e]);
            if (write)
                fprintf(f, "E %lld %lld %d\n", (long long)hs[e], (long long)gs[e], acc);
            else {
                long long a, b;
                int c;
                if (fscanf(f, " E %lld %lld %d", &a, &b, &c) != 3 || a != hs[e] || b != gs[e] || c != acc)
                    ok = 0;
            }
        }
        for (int s = 0; s < 3; s++) {
            int64_t hm = host_of_gps(&m, (i + 0.1 + 0.3 * s) * NS);
            int64_t t;
            double sigma;
            int st = rs_timebase_map(tb, hm, &t, &sigma);
            if (write)
                fprintf(f, "M %lld %lld %d %.3f\n", (long long)hm, (long long)t, st, sigma);
            else {
                long long a, b;
                int c;
                double sg;
                if (fscanf(f, " M %lld %lld %d %lf", &a, &b, &c, &sg) != 4 || a != hm || b != t || c != st ||
                    fabs(sg - sigma) > 0.01)
                    ok = 0;
            }
        }
    }
    rs_timebase_free(tb);
    fclose(f);
    return ok;
}

static void timebase_reproduces_the_shared_test_vector(void)
{
    RS_CHECK_MSG(vector_write_or_check(RS_TB_VECTOR_PATH, 0), "%s differs (regenerate with --write-vector if the change is intended)", RS_TB_VECTOR_PATH);
}

int main(int argc, char **argv)
{
    if (argc == 3 && strcmp(argv[1], "--write-vector") == 0)
        return vector_write_or_check(argv[2], 1) ? 0 : 1;
    RS_RUN(timebase_is_free_and_identity_before_lock);
    RS_RUN(timebase_locked_within_1us_p99_host_plus_50ppm_jitter_missing_spurious);
    RS_RUN(timebase_locked_within_1us_p99_host_minus_50ppm_jitter_missing_spurious);
    RS_RUN(timebase_rejects_edge_200ms_off_and_second_pulses);
    RS_RUN(timebase_spurious_edges_before_lock_do_not_make_a_false_lock);
    RS_RUN(timebase_holdover_grows_below_10us_per_minute_after_10_minute_lock);
    RS_RUN(timebase_holdover_sigma_covers_a_host_rate_that_drifts);
    RS_RUN(timebase_relocks_after_10_minutes_lost_without_a_step);
    RS_RUN(timebase_relabelled_receiver_reacquires_with_a_step);
    RS_RUN(timebase_config_rejects_bad_values);
    RS_RUN(timebase_reproduces_the_shared_test_vector);
    RS_DONE();
}
