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

/* one received channel's accounting (rs_service_rx) */
typedef struct rs_rx {
    char channel[48];
    int64_t received, dropped, last_seq;
} rs_rx_t;

typedef struct rs_extra {
    char name[64];
    int64_t value;
} rs_extra_t;

/*
 * Device rate check (rs_service_stamp, drivers with fixed_rate): anchor pairs every 250 ms of host time. Delays
 * only make pairs late, so the device cannot get ahead of host time: a pair whose host-minus-device offset lies
 * RS_RATE_AHEAD_NS below the lowest of at least 3 anchors 0.5 s or more old comes from a device counting faster
 * than it can (a 1 s stall lifts one anchor, the first after it, not three).
 */
#define RS_RATE_ANCHORS 16
#define RS_RATE_ANCHOR_NS 250000000LL
#define RS_RATE_REF_AGE_NS 500000000LL
#define RS_RATE_REF_MIN 3
#define RS_RATE_AHEAD_NS 20000000LL
#define RS_RATE_CLEAR_NS 1000000000LL   /* no longer ahead for this long ends the fault */
#define RS_RATE_SPAN_NS 2000000000LL    /* the rate shown on HEALTH is measured over this much host time */
#define RS_RATE_FAULT_SIGMA_NS 10e6f     /* t_sigma_ns of a sample stamped on arrival in a rate fault */

/*
 * The delivery floor under a stamp of rs_service_stamp: passive sync finds the least delivery delay, not zero, so
 * the floor (--latency-us takes it off) is a part of the error no fit sees. Uncalibrated, it is stated as
 * RS_LATENCY_UNCAL_SIGMA_NS (the serial path's floor: 100-200 us on USB adapters and ptys, issue 14); calibrated
 * (--latency-us, `rigsync calibrate latency`), as --latency-sigma-us, or else a quarter of the latency, 5 us at
 * least.
 */
#define RS_LATENCY_UNCAL_SIGMA_NS 150000LL
#define RS_LATENCY_MIN_SIGMA_NS 5000LL

struct rs_service {
    const rs_driver_t *drv;
    void *state;
    char name[64];
    const char *lcm_url;
    const char *channel;
    rs_input_spec_t spec;
    int64_t latency_ns;
    int64_t latency_sigma_ns; /* 1-sigma of latency_ns: --latency-sigma-us, or RS_LATENCY_* below */
    int latency_given, latency_sigma_given;
    int32_t cpu_latency_us;  /* PM QoS request, us; -1: none */
    int check_only;          /* --check-config: check the options and the driver's settings, then exit */
    lcm_t *lcm;
    rs_counters_t counters;
    rs_clock_t *clock;
    rs_unwrap_t unwrap;
    int64_t last_unwrapped;
    int have_last;
    /* the device's rate checked against host time (rs_service_stamp): anchors every RS_RATE_ANCHOR_NS of host time */
    int64_t rate_host_ns[RS_RATE_ANCHORS], rate_dev[RS_RATE_ANCHORS];
    int rate_n, rate_head;
    int rate_fault;            /* in a rate fault now: device time is not believed */
    int64_t rate_faults;       /* episodes since start, on HEALTH as rate_faults */
    double rate_x;             /* device rate / nominal over the last RS_RATE_SPAN_NS */
    int64_t rate_ahead_ns;     /* how far the device was last ahead of what it can be, ns */
    int64_t rate_clear_since_ns; /* host time since the device was not ahead, -1 while it is */
    int64_t clock_gen;         /* the core's own clock restarts (device reset, end of a rate fault) */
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

    rs_rx_t rx[RS_RX_MAX];
    int nrx;
    int64_t malformed; /* messages received that do not decode (rs_lcm_guard): HEALTH malformed */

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
