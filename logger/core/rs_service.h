/* rs_service: the shared core every sensor service runs: CLI, loop, input, reconnects, time model, LCM, health, shutdown. */
#ifndef RS_SERVICE_H
#define RS_SERVICE_H

#include <stddef.h>
#include <stdint.h>

#include <lcm/lcm.h>
#include "rigsync_header_t.h"

#include "rs_clock.h"
#include "rs_timebase.h"

#ifdef __cplusplus
extern "C" {
#endif

/*
 * A service is one driver table run by rs_service_main, which owns everything
 * that is not the sensor: the command line (common options + the driver's
 * table, --help, --version), the one poll loop, the byte input (--port/--udp/
 * --tcp) or the driver's own device (open/close), reconnects with back-off,
 * stamping, LCM, HEALTH at 1 Hz, sd_notify READY/WATCHDOG/STOPPING, signals
 * and teardown. SIGINT, SIGTERM and SIGHUP all stop the service cleanly: the
 * loop ends, a final HEALTH goes out, close and fini run, the exit code is 0.
 * logger/README.md has the whole contract and a checklist for a new sensor.
 */
typedef struct rs_service rs_service_t;

/* the LCM URL every rigsync service uses unless --lcm says otherwise: multicast that never leaves the box */
#define RS_DEFAULT_LCM "udpm://239.255.76.67:7667?ttl=0"

/* a driver-specific command-line option (long form only) */
typedef struct rs_option {
    const char *name;      /* without the dashes; NULL ends the table */
    const char *arg;       /* argument name for --help, NULL for a flag */
    const char *help;
} rs_option_t;

/* health counters the core publishes on HEALTH at 1 Hz; drivers add to them */
typedef struct rs_counters {
    int64_t samples;          /* published */
    int64_t bytes;            /* read from the device (the core counts its own input's) */
    int64_t checksum_errors;
    int64_t resyncs;
    int64_t dropped;          /* device counter gaps */
    int64_t reconnects;       /* the core counts them */
    int64_t errors;           /* other rejected input */
    int64_t skipped;
} rs_counters_t;

/* what open returns */
enum { RS_OPEN_OK = 0, RS_OPEN_RETRY = -1, RS_OPEN_FATAL = -2 };

/*
 * A sensor driver: turns bytes (or its own device's events) into samples.
 * Every callback may be NULL. A driver reads bytes from the core's input
 * (inputs != 0: input gets them), or has a device of its own (open/close:
 * a GPIO line, a camera), or both (rigsync-pps: NMEA bytes in, PPS edges
 * from its own device).
 */
typedef struct rs_driver {
    const char *name;             /* the service is rigsync-<name> */
    const char *summary;          /* one line for --help */
    const char *default_channel;  /* e.g. IMU */
    int         default_baud;     /* serial baud when --baud is not given */
    int64_t     tick_ns;          /* nominal device clock tick for the passive sync, ns */
    int         counter_bits;     /* width of the device counter the core unwraps (0: 64-bit already) */
    int         fixed_rate;       /* 1: the counter advances at exactly its nominal rate (a message counter): a count
                                     ahead of host time (it cannot be: delays only make data late) is a fault, on
                                     HEALTH as rate_faults, kept out of the clock model (samples stamped on arrival,
                                     the clock re-learnt after it) */
    int         inputs;           /* RS_INPUT_* bits the driver accepts; 0: no byte input */
    const char *port_option;      /* name of the serial-port option (NULL: "port"); "nmea" gives --nmea, --nmea-baud */
    int         timebase_source;  /* 1: the driver feeds the time base (rigsync-pps): the core does not subscribe to
                                     PPS, and HEALTH's clock fields are the time base's rate error and residual */
    const rs_option_t *options;   /* extra options, NULL-terminated, or NULL */
    size_t      state_size;       /* bytes of driver state the core allocates (zeroed) */

    /* each driver option as it is parsed (value NULL for a flag); 0 ok, else the driver printed the error */
    int  (*option)(rs_service_t *svc, void *state, const char *name, const char *value);
    /* once, after the options, before any device is opened; 0 ok, 2 a usage error (exit 2), else exit 1 */
    int  (*init)(rs_service_t *svc, void *state);
    /* opens the driver's own device and registers its fds and timers. RS_OPEN_RETRY (err says why): the
       core calls open again with back-off; RS_OPEN_FATAL at start-up: the service exits 1 (a later one is
       retried like RS_OPEN_RETRY) */
    int  (*open)(rs_service_t *svc, void *state, char *err, size_t errlen);
    /* closes it and removes its fds and timers: after rs_service_device_lost, a failed open, and at teardown */
    void (*close)(rs_service_t *svc, void *state);
    /* bytes from the core's input, t_host_ns = CLOCK_MONOTONIC right after the read */
    void (*input)(rs_service_t *svc, void *state, const uint8_t *buf, size_t len, int64_t t_host_ns);
    /* the core's input came back after a loss: drop partial frames */
    void (*reopened)(rs_service_t *svc, void *state);
    /* before every HEALTH: write a status line (optional) and add extras with rs_service_health_extra */
    void (*health)(rs_service_t *svc, void *state, char *status, size_t len);
    /* once, at teardown, after the final HEALTH and close */
    void (*fini)(rs_service_t *svc, void *state);
    /* --check-config: the settings the options gave are complete and well-formed, checked without opening any
       device (optional); 0 ok, else the driver printed what is wrong */
    int (*check)(rs_service_t *svc, void *state);
} rs_driver_t;

enum { RS_INPUT_SERIAL = 1, RS_INPUT_UDP = 2, RS_INPUT_TCP = 4 };

/* runs the service until SIGINT, SIGTERM or SIGHUP; returns the process exit code (0, 1 start-up, 2 usage) */
int rs_service_main(const rs_driver_t *driver, int argc, char **argv);

/* ---- the loop: fds and timers (callbacks run in the core's one thread, never re-entered) ---- */

/* revents: POLLIN, POLLHUP, POLLERR as poll() gave them */
typedef void (*rs_fd_cb)(rs_service_t *svc, int fd, short revents, void *user);
/* now_ns: CLOCK_MONOTONIC when the timer ran */
typedef void (*rs_timer_cb)(rs_service_t *svc, int64_t now_ns, void *user);

/* calls cb whenever fd is readable (or hung up); fds added by the driver are served before the core's input.
   0, or -1 when fd < 0, already added, or the table (16) is full */
int  rs_service_add_fd(rs_service_t *svc, int fd, rs_fd_cb cb, void *user);
void rs_service_remove_fd(rs_service_t *svc, int fd);   /* safe inside any callback, also for its own fd */

/* calls cb every period_ns (first call one period from now; a late loop skips, never bursts).
   A timer id >= 0, or -1 when period_ns <= 0 or the table (16) is full */
int  rs_service_add_timer(rs_service_t *svc, int64_t period_ns, rs_timer_cb cb, void *user);
void rs_service_remove_timer(rs_service_t *svc, int id); /* safe inside any callback: a one-shot removes itself */

/* ---- devices, health ---- */

/* the driver's own device went away (from an fd callback, say): the core logs why, calls close, and open
   again with back-off; a successful reopen counts as a reconnect */
void rs_service_device_lost(rs_service_t *svc, const char *why);
/* what HEALTH's device field says for the driver's own device (e.g. "fifo:/run/pps", a camera id); copied */
void rs_service_set_device(rs_service_t *svc, const char *device);
/* 1 while the core's byte input is open (0 also when the driver has none) */
int  rs_service_input_connected(const rs_service_t *svc);

/* adds one named counter to the next HEALTH (call it from the health callback; the name is copied, at most 63
   characters; the same name twice keeps the last value; up to 96 a message) */
void rs_service_health_extra(rs_service_t *svc, const char *name, int64_t value);

lcm_t         *rs_service_lcm(rs_service_t *svc);
const char    *rs_service_channel(const rs_service_t *svc);
int            rs_service_baud(const rs_service_t *svc);
int            rs_service_input_kind(const rs_service_t *svc); /* RS_INPUT_* of the input in use, 0: none */
rs_counters_t *rs_service_counters(rs_service_t *svc);
rs_clock_t    *rs_service_clock(rs_service_t *svc);
rs_timebase_t *rs_service_timebase(rs_service_t *svc);   /* a timebase_source driver adds its edges to it */

/*
 * Stamps one sample. raw_counter is the device counter as sent (the core
 * unwraps it to counter_bits), t_host_ns when its last byte arrived and
 * wire_ns the time its bytes took on the wire, so that t_ns is the sample
 * instant, not the end of transmission. Fills every header field and
 * returns the counter step since the previous sample (1 normally, >1 after
 * drops, 0 for the first sample or after a device reset).
 */
int64_t rs_service_stamp(rs_service_t *svc, uint64_t raw_counter, int64_t t_host_ns,
                         int64_t wire_ns, rigsync_header_t *hdr);

/*
 * Stamps the n samples of one read (all arrived by t_host_ns, in order) at once: each is stamped under the
 * clock model that has seen the whole read, so that frames that waited in a buffer (at start, after a stall)
 * get their own instants, not the read's. hdrs[i] and steps[i] as rs_service_stamp gives them.
 */
#define RS_STAMP_READ_MAX 1024
void rs_service_stamp_read(rs_service_t *svc, size_t n, const uint64_t *raw_counters, int64_t t_host_ns,
                           int64_t wire_ns, rigsync_header_t *hdrs, int64_t *steps);

/* fills a header for a message whose t_ns the driver knows already (host base) */
void rs_service_stamp_host(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns,
                           int64_t t_sample_host_ns, rigsync_header_t *hdr);

/*
 * Receiving. LCM queues at most 30 messages a subscription by default and drops the rest without a word; every
 * subscription of a service is sized by rs_service_size_queue to RS_LCM_QUEUE messages: the worst burst a stall
 * can release is a stall's length times the channel's rate (TRIGGER at 200 Hz for 10 s: 2000; PPS 1 Hz), and a
 * queue holds only what did arrive (a few hundred bytes a message here), so 10000 costs nothing until it is
 * needed (each subscribe is followed by its type's <type>_subscription_set_queue_capacity(sub, RS_LCM_QUEUE)).
 * What is lost anyway (the kernel's socket buffer, a sender's own loss) shows as a gap in the senders'
 * header.seq: rs_service_rx counts every message received and every one missing on HEALTH as rx_<CHANNEL> and
 * rx_dropped_<CHANNEL> (the sum over channels as rx_dropped), so a receiver never loses input silently.
 * (RS_RX_MAX channels are counted.)
 */
#define RS_LCM_QUEUE 10000
#define RS_RX_MAX 8
/* one message received on channel with the sender's header.seq (a seq that goes back: the sender restarted) */
void rs_service_rx(rs_service_t *svc, const char *channel, int64_t seq);

/* next per-channel sequence number (rs_service_stamp uses it too) */
int64_t rs_service_next_seq(rs_service_t *svc);

#ifdef __cplusplus
}
#endif
#endif
