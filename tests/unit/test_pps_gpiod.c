/* Unit tests of the gpiod edge source's logic through its seam: spec, kernel clock check, edge selection. */
#include "pps_edge.h"
#include "rs_test.h"

#include <string.h>

/* a fake chip: events queued by the test, clocks set by the test */
static struct fake {
    char chip[64];
    unsigned line;
    int falling, opened, closed, fail_open;
    pps_gpiod_event_t q[32];
    int nq;
    const char *release;
    int64_t mono, real;
} fk;

static void *f_open(const char *chip, unsigned line, int falling, const char *consumer, char *err, size_t errlen)
{
    (void)consumer;
    if (fk.fail_open) {
        snprintf(err, errlen, "fake: no chip %s", chip);
        return NULL;
    }
    snprintf(fk.chip, sizeof(fk.chip), "%s", chip);
    fk.line = line;
    fk.falling = falling;
    fk.opened++;
    return &fk;
}
static int f_fd(void *h) { (void)h; return 0; }
static int f_read(void *h, pps_gpiod_event_t *ev, int max)
{
    (void)h;
    int n = fk.nq < max ? fk.nq : max;
    memcpy(ev, fk.q, sizeof(ev[0]) * (size_t)n);
    memmove(fk.q, fk.q + n, sizeof(fk.q[0]) * (size_t)(fk.nq - n));
    fk.nq -= n;
    return n;
}
static void f_close(void *h) { (void)h; fk.closed++; }
static const char *f_release(void) { return fk.release; }
static int64_t f_mono(void) { return fk.mono; }
static int64_t f_real(void) { return fk.real; }
static const pps_gpiod_ops_t fops = {f_open, f_fd, f_read, f_close, f_release, f_mono, f_real};

static void push(int64_t t_ns, int rising)
{
    fk.q[fk.nq].ts.tv_sec = t_ns / 1000000000LL;
    fk.q[fk.nq].ts.tv_nsec = t_ns % 1000000000LL;
    fk.q[fk.nq].rising = rising;
    fk.nq++;
}

static void reset(void)
{
    memset(&fk, 0, sizeof(fk));
    fk.release = "6.1.0-18-amd64";
    fk.mono = 5000LL * 1000000000LL;
    fk.real = 1797000000LL * 1000000000LL;
}

static void gpiod_spec_parses_chip_line_and_edge(void)
{
    char chip[32], err[256];
    unsigned line;
    int falling;
    RS_CHECK(pps_gpiod_parse_spec("gpiochip0:17", chip, sizeof(chip), &line, &falling, err, sizeof(err)));
    RS_CHECK(strcmp(chip, "gpiochip0") == 0 && line == 17 && !falling);
    RS_CHECK(pps_gpiod_parse_spec("/dev/gpiochip2:4:falling", chip, sizeof(chip), &line, &falling, err, sizeof(err)));
    RS_CHECK(strcmp(chip, "/dev/gpiochip2") == 0 && line == 4 && falling);
    RS_CHECK(pps_gpiod_parse_spec("gpiochip0:4:rising", chip, sizeof(chip), &line, &falling, err, sizeof(err)) && !falling);
    RS_CHECK(!pps_gpiod_parse_spec("gpiochip0", chip, sizeof(chip), &line, &falling, err, sizeof(err)));
    RS_CHECK(!pps_gpiod_parse_spec("gpiochip0:x", chip, sizeof(chip), &line, &falling, err, sizeof(err)));
    RS_CHECK(!pps_gpiod_parse_spec("gpiochip0:3:both", chip, sizeof(chip), &line, &falling, err, sizeof(err)));
    RS_CHECK(strstr(err, "both") != NULL);
}

static void gpiod_kernel_before_5_7_is_refused(void)
{
    RS_CHECK(pps_gpiod_kernel_stamps_monotonic("5.7.0"));
    RS_CHECK(pps_gpiod_kernel_stamps_monotonic("6.18.44-fc-v1607"));
    RS_CHECK(pps_gpiod_kernel_stamps_monotonic("10.0"));
    RS_CHECK(!pps_gpiod_kernel_stamps_monotonic("5.6.19"));
    RS_CHECK(!pps_gpiod_kernel_stamps_monotonic("4.19.0-20-amd64"));
    RS_CHECK(!pps_gpiod_kernel_stamps_monotonic("junk"));
    reset();
    fk.release = "5.4.0-150-generic";
    char err[256] = "";
    RS_CHECK(pps_edge_gpiod_open_with("gpiochip0:17", &fops, err, sizeof(err)) == NULL);
    RS_CHECK(strstr(err, "5.4.0") && strstr(err, "CLOCK_REALTIME") && fk.opened == 0);
}

static void gpiod_delivers_monotonic_stamps_of_the_chosen_edge(void)
{
    reset();
    char err[256] = "";
    pps_edge_t *e = pps_edge_gpiod_open_with("gpiochip1:5:falling", &fops, err, sizeof(err));
    RS_CHECK_MSG(e != NULL, "%s", err);
    if (!e)
        return;
    RS_CHECK(fk.opened == 1 && fk.falling == 1 && fk.line == 5 && strcmp(fk.chip, "gpiochip1") == 0);
    RS_CHECK(strstr(pps_edge_describe(e), "falling") != NULL);
    push(fk.mono - 3000000, 1);  /* a rising event slipped in: not ours */
    push(fk.mono - 2000123, 0);
    push(fk.mono - 1000456, 0);
    int64_t got[8];
    int n = pps_edge_read(e, got, 8, err, sizeof(err));
    RS_CHECK(n == 2 && got[0] == fk.mono - 2000123 && got[1] == fk.mono - 1000456);
    pps_edge_close(e);
    RS_CHECK(fk.closed == 1);
}

static void gpiod_refuses_realtime_stamps_from_the_kernel(void)
{
    reset();
    char err[256] = "";
    pps_edge_t *e = pps_edge_gpiod_open_with("gpiochip0:17", &fops, err, sizeof(err));
    RS_CHECK(e != NULL);
    if (!e)
        return;
    push(fk.real - 1000000, 1); /* stamped on CLOCK_REALTIME */
    int64_t got[8];
    RS_CHECK(pps_edge_read(e, got, 8, err, sizeof(err)) == -1);
    RS_CHECK(strstr(err, "CLOCK_MONOTONIC") != NULL);
    pps_edge_close(e);
    RS_CHECK(pps_gpiod_stamp_is_monotonic(fk.mono - 5, fk.mono, fk.real));
    RS_CHECK(!pps_gpiod_stamp_is_monotonic(fk.real - 5, fk.mono, fk.real));
    RS_CHECK(!pps_gpiod_stamp_is_monotonic(fk.mono - 3600LL * 1000000000LL, fk.mono, fk.real));
}

static void gpiod_open_failure_is_reported(void)
{
    reset();
    fk.fail_open = 1;
    char err[256] = "";
    RS_CHECK(pps_edge_gpiod_open_with("gpiochip9:1", &fops, err, sizeof(err)) == NULL);
    RS_CHECK(strstr(err, "gpiochip9") != NULL);
}

int main(void)
{
    RS_RUN(gpiod_spec_parses_chip_line_and_edge);
    RS_RUN(gpiod_kernel_before_5_7_is_refused);
    RS_RUN(gpiod_delivers_monotonic_stamps_of_the_chosen_edge);
    RS_RUN(gpiod_refuses_realtime_stamps_from_the_kernel);
    RS_RUN(gpiod_open_failure_is_reported);
    RS_DONE();
}
