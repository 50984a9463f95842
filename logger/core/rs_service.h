/* rs_service: the shared core every sensor service runs: CLI, input, time model, LCM, health, shutdown. */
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

typedef struct rs_service rs_service_t;

/* a driver-specific command-line option (long form only) */
typedef struct rs_option {
    const char *name;      /* without the dashes; NULL ends the table */
    const char *arg;       /* argument name for --help, NULL for a flag */
    const char *help;
} rs_option_t;

/* health counters the core publishes on HEALTH at 1 Hz; drivers add to them */
typedef struct rs_counters {
    int64_t samples;          /* published */
    int64_t bytes;            /* read from the device */
    int64_t checksum_errors;
    int64_t resyncs;
    int64_t dropped;          /* device counter gaps */
    int64_t reconnects;
    int64_t errors;           /* other rejected input */
    int64_t skipped;
} rs_counters_t;

/*
 * A sensor driver: turns bytes into samples. The core does the rest. Every
 * callback but input may be NULL. Adding a sensor is one driver file, one
 * main() calling rs_service_main, one CMake line.
 */
typedef struct rs_driver {
    const char *name;             /* the service is rigsync-<name> */
    const char *summary;          /* one line for --help */
    const char *default_channel;  /* e.g. IMU */
    int         default_baud;     /* serial baud when --baud is not given */
    int64_t     tick_ns;          /* nominal device clock tick for the passive sync, ns */
    int         counter_bits;     /* width of the device counter the core unwraps (0: 64-bit already) */
    int         inputs;           /* RS_INPUT_* bits the driver accepts */
    const rs_option_t *options;   /* extra options, NULL-terminated, or NULL */
    size_t      state_size;       /* bytes of driver state the core allocates (zeroed) */
    int  (*option)(rs_service_t *svc, void *state, const char *name, const char *value); /* 0 ok, else error printed */
    int  (*init)(rs_service_t *svc, void *state);     /* 0 ok */
    void (*fini)(rs_service_t *svc, void *state);
    void (*input)(rs_service_t *svc, void *state, const uint8_t *buf, size_t len, int64_t t_host_ns);
    void (*reopened)(rs_service_t *svc, void *state); /* device came back: drop partial frames */
    void (*health)(rs_service_t *svc, void *state, char *status, size_t len); /* add a status text */
} rs_driver_t;

enum { RS_INPUT_SERIAL = 1, RS_INPUT_UDP = 2, RS_INPUT_TCP = 4 };

/* runs the service until SIGINT/SIGTERM; returns the process exit code */
int rs_service_main(const rs_driver_t *driver, int argc, char **argv);

lcm_t         *rs_service_lcm(rs_service_t *svc);
const char    *rs_service_channel(const rs_service_t *svc);
int            rs_service_baud(const rs_service_t *svc);
int            rs_service_input_kind(const rs_service_t *svc); /* RS_INPUT_* of the input in use */
rs_counters_t *rs_service_counters(rs_service_t *svc);
rs_clock_t    *rs_service_clock(rs_service_t *svc);
const rs_timebase_t *rs_service_timebase(const rs_service_t *svc);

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

/* fills a header for a message whose t_ns the driver knows already (host base) */
void rs_service_stamp_host(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns,
                           int64_t t_sample_host_ns, rigsync_header_t *hdr);

/* next per-channel sequence number (rs_service_stamp uses it too) */
int64_t rs_service_next_seq(rs_service_t *svc);

#ifdef __cplusplus
}
#endif
#endif
