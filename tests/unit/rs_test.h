/* rs_test: a minimal unit-test harness for the C tests (each check counts; the run ends "N passed, N failed"). */
#ifndef RS_TEST_H
#define RS_TEST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static int rs_test_passed, rs_test_failed, rs_test_case_failed;

#define RS_CHECK(cond)                                                                     \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "  FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);              \
            rs_test_case_failed = 1;                                                       \
        }                                                                                  \
    } while (0)

#define RS_CHECK_MSG(cond, ...)                                                            \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "  FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);              \
            fprintf(stderr, __VA_ARGS__);                                                  \
            fputc('\n', stderr);                                                           \
            rs_test_case_failed = 1;                                                       \
        }                                                                                  \
    } while (0)

#define RS_CHECK_NEAR(a, b, tol)                                                           \
    do {                                                                                   \
        double rs_a_ = (double)(a), rs_b_ = (double)(b);                                   \
        if (!(fabs(rs_a_ - rs_b_) <= (tol))) {                                             \
            fprintf(stderr, "  FAIL %s:%d: %s = %.9g, want %.9g +- %g\n", __FILE__,       \
                    __LINE__, #a, rs_a_, rs_b_, (double)(tol));                            \
            rs_test_case_failed = 1;                                                       \
        }                                                                                  \
    } while (0)

#define RS_RUN(fn)                                                                         \
    do {                                                                                   \
        rs_test_case_failed = 0;                                                           \
        fn();                                                                              \
        if (rs_test_case_failed) {                                                         \
            rs_test_failed++;                                                              \
            printf("FAIL %s\n", #fn);                                                      \
        } else {                                                                           \
            rs_test_passed++;                                                              \
            printf("ok   %s\n", #fn);                                                      \
        }                                                                                  \
    } while (0)

#define RS_DONE()                                                                          \
    do {                                                                                   \
        printf("%d passed, %d failed\n", rs_test_passed, rs_test_failed);                  \
        return rs_test_failed ? 1 : 0;                                                     \
    } while (0)

/* deterministic random numbers for tests (xorshift64*) */
static unsigned long long rs_rng_state = 88172645463325252ULL;
static inline void rs_rng_seed(unsigned long long s) { rs_rng_state = s ? s : 1; }
static inline double rs_rng_uniform(void)
{
    rs_rng_state ^= rs_rng_state >> 12;
    rs_rng_state ^= rs_rng_state << 25;
    rs_rng_state ^= rs_rng_state >> 27;
    return (double)((rs_rng_state * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}
static inline double rs_rng_exp(double mean) { return -mean * log(1.0 - rs_rng_uniform()); }
static inline double rs_rng_normal(void)
{
    double u1 = rs_rng_uniform(), u2 = rs_rng_uniform();
    return sqrt(-2.0 * log(u1 + 1e-300)) * cos(2.0 * M_PI * u2);
}

static int rs_cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}
/* p-quantile (0..1) of n values; sorts them */
static inline double rs_quantile(double *v, int n, double p)
{
    qsort(v, (size_t)n, sizeof(double), rs_cmp_double);
    int i = (int)(p * (n - 1) + 0.5);
    return v[i < 0 ? 0 : (i >= n ? n - 1 : i)];
}

#endif
