/* rs_service_priv: the service's state, shared by the core's files (rs_service*.c); drivers never include it. */
#ifndef RS_SERVICE_PRIV_H
#define RS_SERVICE_PRIV_H

#include "rs_input.h"
#include "rs_service.h"

#define RS_MAX_FDS 16
#define RS_MAX_TIMERS 16
#define RS_MAX_EXTRA 96
#define RS_RETRY_FIRST_NS 250000000LL   /* first reopen attempt after a failure */
#define RS_RETRY_MAX_NS 4000000000LL    /* back-off doubles up to this */

typedef struct rs_fd_entry {
    int fd;                  /* -1: free */
    rs_fd_cb cb;
    void *user;
} rs_fd_entry_t;

typedef struct rs_timer_entry {
    rs_timer_cb cb;          /* NULL: free */
    void *user;
    int64_t period_ns, next_ns;
} rs_timer_entry_t;

/* something the core reopens with back-off: its own input, or the driver's device */
typedef struct rs_reopen {
    int open;
    int ever_opened;
    int warned;              /* the first failure is logged, the retries are quiet */
    int64_t retry_ns;        /* next attempt, CLOCK_MONOTONIC */
    int64_t backoff_ns;
} rs_reopen_t;

typedef struct rs_extra {
    char name[64];
    int64_t value;
} rs_extra_t;

struct rs_service {
    const rs_driver_t *drv;
    void *state;
    char name[64];
    const char *lcm_url;
    const char *channel;
    rs_input_spec_t spec;
    int64_t latency_ns;
    int32_t cpu_latency_us;  /* PM QoS request, us; -1: none */
    lcm_t *lcm;
    rs_counters_t counters;
    rs_clock_t *clock;
    rs_unwrap_t unwrap;
    int64_t last_unwrapped;
    int have_last;
    rs_timebase_t *timebase;
    int64_t seq;
    int64_t health_seq;
    int last_sync;

    /* the loop */
    rs_fd_entry_t fds[RS_MAX_FDS];
    rs_timer_entry_t timers[RS_MAX_TIMERS];

    /* the core's byte input */
    rs_input_t *input;
    rs_reopen_t in;

    /* the driver's own device */
    rs_reopen_t dev;
    int dev_lost;
    char dev_lost_why[256];
    char device[128];

    rs_extra_t extras[RS_MAX_EXTRA];
    int nextra;
};

/* rs_service_cli.c: 0 run, 1 done (--help, --version), 2 usage error */
int  rs_service_parse_args(rs_service_t *svc, int argc, char **argv);
/* rs_service_health.c */
void rs_service_publish_health(rs_service_t *svc);
/* rs_service_loop.c: one poll round until deadline_ns at the latest (the earliest timer may come first) */
int  rs_service_loop_once(rs_service_t *svc, int64_t deadline_ns, const void *sigmask);
int64_t rs_service_next_timer_ns(const rs_service_t *svc);

#endif
