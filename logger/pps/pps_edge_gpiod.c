/* pps_edge_gpiod: GPIO line edge events (libgpiod 1.6), kernel-stamped, checked to be on CLOCK_MONOTONIC. */
#include "pps_edge.h"

#include <gpiod.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/utsname.h>
#include <time.h>

int pps_gpiod_parse_spec(const char *spec, char *chip, size_t chiplen, unsigned *line, int *falling, char *err, size_t errlen)
{
    const char *c1 = strchr(spec, ':');
    if (!c1 || c1 == spec || (size_t)(c1 - spec) >= chiplen) {
        snprintf(err, errlen, "gpiod:%s: want gpiod:CHIP:LINE[:falling] (CHIP like gpiochip0)", spec);
        return 0;
    }
    memcpy(chip, spec, (size_t)(c1 - spec));
    chip[c1 - spec] = 0;
    char *end;
    unsigned long v = strtoul(c1 + 1, &end, 10);
    if (end == c1 + 1 || v > 100000 || (*end && *end != ':')) {
        snprintf(err, errlen, "gpiod:%s: line '%s' is not a line offset", spec, c1 + 1);
        return 0;
    }
    *line = (unsigned)v;
    *falling = 0;
    if (*end == ':') {
        if (strcmp(end + 1, "falling") == 0)
            *falling = 1;
        else if (strcmp(end + 1, "rising") != 0) {
            snprintf(err, errlen, "gpiod:%s: edge '%s' is not rising or falling", spec, end + 1);
            return 0;
        }
    }
    return 1;
}

int pps_gpiod_kernel_stamps_monotonic(const char *release)
{
    int major = 0, minor = 0;
    if (!release || sscanf(release, "%d.%d", &major, &minor) != 2)
        return 0;
    return major > 5 || (major == 5 && minor >= 7);
}

int pps_gpiod_stamp_is_monotonic(int64_t stamp_ns, int64_t mono_now_ns, int64_t real_now_ns)
{
    /* a fresh stamp lies just before "now" on its own clock; the two clocks are years apart */
    int64_t dm = mono_now_ns - stamp_ns, dr = real_now_ns - stamp_ns;
    if (dm < 0)
        dm = -dm;
    if (dr < 0)
        dr = -dr;
    return dm < dr && dm < 60LL * 1000000000LL;
}

typedef struct gpiod_src {
    const pps_gpiod_ops_t *ops;
    void *h;
    int falling;
    int checked;       /* the first event's clock has been checked */
    char spec[128];
} gpiod_src_t;

static int src_fd(void *impl)
{
    gpiod_src_t *s = impl;
    return s->ops->fd(s->h);
}

static void src_close(void *impl)
{
    gpiod_src_t *s = impl;
    if (s->h)
        s->ops->close(s->h);
    free(s);
}

static int src_read(void *impl, int64_t *edge_ns, int max, char *err, size_t errlen)
{
    gpiod_src_t *s = impl;
    pps_gpiod_event_t ev[16];
    int n = s->ops->read(s->h, ev, max < 16 ? max : 16);
    if (n < 0) {
        snprintf(err, errlen, "gpiod:%s: reading line events failed", s->spec);
        return -1;
    }
    int count = 0;
    for (int i = 0; i < n; i++) {
        if (ev[i].rising == s->falling)
            continue; /* the other edge */
        int64_t t = (int64_t)ev[i].ts.tv_sec * 1000000000LL + ev[i].ts.tv_nsec;
        if (!s->checked) {
            if (!pps_gpiod_stamp_is_monotonic(t, s->ops->monotonic_ns(), s->ops->realtime_ns())) {
                snprintf(err, errlen, "gpiod:%s: the kernel stamps line events on a clock other than "
                         "CLOCK_MONOTONIC; refusing them", s->spec);
                return -1;
            }
            s->checked = 1;
        }
        edge_ns[count++] = t;
    }
    return count;
}

static const pps_edge_ops_t gpiod_edge_ops = {src_fd, src_read, src_close};

pps_edge_t *pps_edge_gpiod_open_with(const char *spec, const pps_gpiod_ops_t *ops, char *err, size_t errlen)
{
    char chip[64];
    unsigned line;
    int falling;
    if (!pps_gpiod_parse_spec(spec, chip, sizeof(chip), &line, &falling, err, errlen))
        return NULL;
    const char *rel = ops->kernel_release();
    if (!pps_gpiod_kernel_stamps_monotonic(rel)) {
        snprintf(err, errlen, "gpiod:%s: kernel %s stamps GPIO line events on CLOCK_REALTIME (Linux < 5.7); "
                 "use pps:/dev/ppsN (pps-gpio) instead", spec, rel ? rel : "?");
        return NULL;
    }
    gpiod_src_t *s = calloc(1, sizeof(*s));
    if (!s) {
        snprintf(err, errlen, "gpiod:%s: out of memory", spec);
        return NULL;
    }
    s->ops = ops;
    s->falling = falling;
    snprintf(s->spec, sizeof(s->spec), "%s", spec);
    s->h = ops->open(chip, line, falling, "rigsync-pps", err, errlen);
    if (!s->h) {
        free(s);
        return NULL;
    }
    char d[160];
    snprintf(d, sizeof(d), "gpiod:%s:%u:%s", chip, line, falling ? "falling" : "rising");
    return pps_edge_wrap(&gpiod_edge_ops, s, d);
}

/* ---- libgpiod 1.6 ---- */
typedef struct lg {
    struct gpiod_chip *chip;
    struct gpiod_line *line;
} lg_t;

static void *lg_open(const char *chip, unsigned line, int falling, const char *consumer, char *err, size_t errlen)
{
    lg_t *h = calloc(1, sizeof(*h));
    if (!h)
        return NULL;
    h->chip = gpiod_chip_open_lookup(chip);
    if (!h->chip) {
        snprintf(err, errlen, "gpiod: cannot open GPIO chip '%s' (no such chip, or no GPIO support in this kernel?)", chip);
        free(h);
        return NULL;
    }
    h->line = gpiod_chip_get_line(h->chip, line);
    int rc = h->line ? (falling ? gpiod_line_request_falling_edge_events(h->line, consumer)
                                : gpiod_line_request_rising_edge_events(h->line, consumer))
                     : -1;
    if (rc != 0) {
        snprintf(err, errlen, "gpiod: cannot request %s edge events on %s line %u (in use, or no such line?)",
                 falling ? "falling" : "rising", chip, line);
        gpiod_chip_close(h->chip);
        free(h);
        return NULL;
    }
    return h;
}

static int lg_fd(void *hp) { return gpiod_line_event_get_fd(((lg_t *)hp)->line); }

static int lg_read(void *hp, pps_gpiod_event_t *ev, int max)
{
    lg_t *h = hp;
    struct gpiod_line_event le[16];
    int n = gpiod_line_event_read_multiple(h->line, le, (unsigned)(max < 16 ? max : 16));
    if (n < 0)
        return -1;
    for (int i = 0; i < n; i++) {
        ev[i].ts = le[i].ts;
        ev[i].rising = le[i].event_type == GPIOD_LINE_EVENT_RISING_EDGE;
    }
    return n;
}

static void lg_close(void *hp)
{
    lg_t *h = hp;
    gpiod_line_release(h->line);
    gpiod_chip_close(h->chip);
    free(h);
}

static const char *lg_release(void)
{
    static struct utsname u;
    if (uname(&u) != 0)
        return NULL;
    return u.release;
}

static int64_t clock_ns(clockid_t id)
{
    struct timespec ts;
    clock_gettime(id, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}
static int64_t lg_mono(void) { return clock_ns(CLOCK_MONOTONIC); }
static int64_t lg_real(void) { return clock_ns(CLOCK_REALTIME); }

static const pps_gpiod_ops_t lg_ops = {lg_open, lg_fd, lg_read, lg_close, lg_release, lg_mono, lg_real};

const pps_gpiod_ops_t *pps_gpiod_ops_libgpiod(void) { return &lg_ops; }

pps_edge_t *pps_edge_gpiod_open(const char *spec, char *err, size_t errlen)
{
    return pps_edge_gpiod_open_with(spec, &lg_ops, err, errlen);
}
