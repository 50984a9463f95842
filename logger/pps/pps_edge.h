/* pps_edge: PPS edge sources behind one interface: gpiod:CHIP:LINE[:falling], pps:/dev/ppsN, fifo:PATH. */
#ifndef PPS_EDGE_H
#define PPS_EDGE_H

#include <stddef.h>
#include <stdint.h>
#include <time.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct pps_edge pps_edge_t;

/* the operations every source fills in (impl is the source's own state) */
typedef struct pps_edge_ops {
    int  (*fd)(void *impl);                                   /* for poll() */
    int  (*read)(void *impl, int64_t *edge_ns, int max, char *err, size_t errlen);
    void (*close)(void *impl);
} pps_edge_ops_t;

/*
 * Opens a source from its spec. Every source delivers CLOCK_MONOTONIC ns:
 * gpiod stamps are checked to be on CLOCK_MONOTONIC (Linux >= 5.7), PPS API
 * stamps (CLOCK_REALTIME) are converted with a paired clock reading, fifo
 * lines carry CLOCK_MONOTONIC ns already. NULL with a message in err.
 */
pps_edge_t *pps_edge_open(const char *spec, char *err, size_t errlen);
void pps_edge_close(pps_edge_t *e);
int  pps_edge_fd(const pps_edge_t *e);
/* the edges waiting, without blocking: count (0: none), -1 when the source has failed (err says why) */
int  pps_edge_read(pps_edge_t *e, int64_t *edge_ns, int max, char *err, size_t errlen);
const char *pps_edge_describe(const pps_edge_t *e);

/* wraps an implementation (the sources and tests use it) */
pps_edge_t *pps_edge_wrap(const pps_edge_ops_t *ops, void *impl, const char *describe);

/* the sources (pps_edge_open dispatches on the prefix) */
pps_edge_t *pps_edge_fifo_open(const char *path, char *err, size_t errlen);
pps_edge_t *pps_edge_gpiod_open(const char *spec, char *err, size_t errlen);
pps_edge_t *pps_edge_ppsapi_open(const char *path, char *err, size_t errlen);

/* ---- the fifo source's line parser: one CLOCK_MONOTONIC ns stamp (a positive decimal) per line ---- */
typedef struct pps_fifo_lines {
    char line[64];
    size_t len;
    int overlong;
} pps_fifo_lines_t;
/* the stamps of the lines that n more bytes complete (at most max kept); a partial line waits for its end */
int pps_fifo_lines_feed(pps_fifo_lines_t *l, const char *buf, size_t n, int64_t *edge_ns, int max);

/* ---- the gpiod backend's seam: its logic runs against these operations (libgpiod 1.6 by default) ---- */
typedef struct pps_gpiod_event {
    struct timespec ts;   /* the kernel's stamp */
    int rising;           /* 1 rising, 0 falling */
} pps_gpiod_event_t;

typedef struct pps_gpiod_ops {
    void *(*open)(const char *chip, unsigned line, int falling, const char *consumer, char *err, size_t errlen);
    int   (*fd)(void *h);
    int   (*read)(void *h, pps_gpiod_event_t *ev, int max);   /* events read, -1 on error */
    void  (*close)(void *h);
    const char *(*kernel_release)(void);                      /* uname -r */
    int64_t (*monotonic_ns)(void);
    int64_t (*realtime_ns)(void);
} pps_gpiod_ops_t;

const pps_gpiod_ops_t *pps_gpiod_ops_libgpiod(void);
pps_edge_t *pps_edge_gpiod_open_with(const char *spec, const pps_gpiod_ops_t *ops, char *err, size_t errlen);

/* "CHIP:LINE[:falling]" (after "gpiod:"); 0 and a message on error */
int pps_gpiod_parse_spec(const char *spec, char *chip, size_t chiplen, unsigned *line, int *falling, char *err, size_t errlen);
/* 1 when this kernel release stamps line events on CLOCK_MONOTONIC (5.7 and later) */
int pps_gpiod_kernel_stamps_monotonic(const char *release);
/*
 * Which clock a fresh stamp is on: 1 CLOCK_MONOTONIC, 0 CLOCK_REALTIME (or
 * another clock), judged against both clocks read just after the event.
 */
int pps_gpiod_stamp_is_monotonic(int64_t stamp_ns, int64_t mono_now_ns, int64_t real_now_ns);

/* ---- the PPS API backend's pure part ---- */
/*
 * A PPS API fetch result: a new assert edge when its sequence number moved;
 * its CLOCK_REALTIME stamp becomes CLOCK_MONOTONIC with REALTIME - MONOTONIC
 * read just after the fetch. Returns 1 with *edge_ns set, 0 when not new.
 */
int pps_ppsapi_convert(unsigned long *last_seq, int *have_seq, unsigned long seq, int64_t real_ns,
                       int64_t realtime_minus_monotonic_ns, int64_t *edge_ns);

#ifdef __cplusplus
}
#endif
#endif
