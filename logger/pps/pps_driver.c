/* pps_driver: rigsync-pps, PPS edges labelled from the receiver's NMEA, fitted, published as pps_t on PPS. */
#include "pps_chrony.h"
#include "pps_edge.h"
#include "pps_label.h"
#include "pps_nmea.h"
#include "rs_log.h"
#include "rs_service.h"
#include "rs_time.h"

#include "rigsync_pps_t.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PPS_DEFAULT_LEAP_S 18

/*
 * Two devices, each reopened by the core on its own: the receiver's NMEA is the core's serial input
 * (--nmea, --nmea-baud), the edge source is this driver's device (open/close). The edge fd is served
 * before the NMEA input in every loop round: a sentence must never be taken before the edge it labels.
 * This driver is the time base's source: its edges go into the core's time base, which stamps every
 * message (and HEALTH) of this service.
 */
typedef struct pps_state {
    rs_service_t *svc;
    const char *edge_spec, *chrony_path;
    int leap_s, leap_set;
    pps_chrony_t chrony;
    pps_edge_t *edge;
    pps_nmea_t parser;
    pps_label_t label;
    int64_t nmea_t_host_ns;
    int64_t edges, labelled, invalid_times;
    uint64_t jumps_seen;           /* label jumps already raised as alarms */
    int64_t alarm_until_ns;        /* HEALTH says ALARM until then (host ns) */
} pps_state_t;

/* a label jump keeps the alarm on HEALTH this long */
#define PPS_JUMP_ALARM_NS (60LL * 1000000000LL)

static const rs_option_t pps_options[] = {
    {"edge", "SOURCE", "gpiod:CHIP:LINE[:falling]  GPIO line events (kernel stamps, CLOCK_MONOTONIC)\n"
                       "pps:/dev/ppsN              Linux PPS API (CLOCK_REALTIME stamps, converted)\n"
                       "fifo:PATH                  test source: CLOCK_MONOTONIC ns, one per line"},
    {"leap-s", "N", "GPS - UTC in seconds (default 18)"},
    {"chrony-sock", "PATH", "also feed chrony's SOCK refclock at PATH with each LOCKED edge"},
    {NULL, NULL, NULL},
};

static int pps_option(rs_service_t *svc, void *state, const char *name, const char *value)
{
    pps_state_t *st = state;
    (void)svc;
    if (strcmp(name, "edge") == 0) {
        st->edge_spec = value;
    } else if (strcmp(name, "chrony-sock") == 0) {
        st->chrony_path = value;
    } else if (strcmp(name, "leap-s") == 0) {
        char *end;
        long x = strtol(value, &end, 10);
        if (!*value || *end || x < 0 || x > 100) {
            fprintf(stderr, "rigsync-pps: --leap-s: '%s' is not a number in 0..100\n", value);
            return -1;
        }
        st->leap_s = (int)x;
        st->leap_set = 1;
    }
    return 0;
}

static int pps_init(rs_service_t *svc, void *state)
{
    pps_state_t *st = state;
    st->svc = svc;
    if (!st->edge_spec) {
        fprintf(stderr, "rigsync-pps: both --edge SOURCE and --nmea PATH are needed (see --help)\n");
        return 2;
    }
    if (!st->leap_set)
        st->leap_s = PPS_DEFAULT_LEAP_S;
    pps_nmea_init(&st->parser);
    pps_label_init(&st->label, NULL);
    rs_service_set_device(svc, st->edge_spec);
    st->chrony.fd = -1;
    if (st->chrony_path) {
        char err[256];
        if (pps_chrony_open(&st->chrony, st->chrony_path, err, sizeof(err)) != 0) {
            rs_log_error("%s", err);
            return 1;
        }
        rs_log_info("feeding chrony's SOCK refclock at %s", st->chrony_path);
    }
    return 0;
}

static void on_edge(pps_state_t *st, int64_t edge_ns)
{
    rs_service_t *svc = st->svc;
    rs_timebase_t *tb = rs_service_timebase(svc);
    int64_t gps_s = pps_label_edge(&st->label, edge_ns);
    int accepted = rs_timebase_add_edge(tb, edge_ns, gps_s);
    rigsync_pps_t m;
    memset(&m, 0, sizeof(m));
    rs_service_stamp_host(svc, gps_s, edge_ns, edge_ns, &m.header);
    int64_t t_ns;
    double sigma;
    rs_timebase_map(tb, edge_ns, &t_ns, &sigma);
    m.edge_host_ns = edge_ns;
    m.gps_s = gps_s;
    m.leap_s = st->leap_s;
    m.rate_error_ppm = rs_timebase_rate_error_ppm(tb);
    m.residual_ns = rs_timebase_last_residual_ns(tb);
    m.sigma_ns = sigma;
    m.state = m.header.sync;
    m.edges_used = rs_timebase_edges_used(tb);
    m.rejected_edges = rs_timebase_rejected_edges(tb);
    m.missing_edges = rs_timebase_missing_edges(tb);
    m.source = (char *)pps_edge_describe(st->edge);
    rigsync_pps_t_publish(rs_service_lcm(svc), rs_service_channel(svc), &m);
    if (st->chrony_path && accepted && m.state == RS_SYNC_LOCKED) {
        /* the edge's system-clock time now, against the UTC second that starts at it */
        int64_t label = rs_timebase_last_gps_s(tb);
        int64_t utc_ns = (label + PPS_GPS_EPOCH_UNIX_S - st->leap_s) * 1000000000LL;
        pps_chrony_sample_t cs = pps_chrony_sample(edge_ns + rs_time_realtime_minus_monotonic_ns(), utc_ns);
        pps_chrony_send(&st->chrony, &cs);
    }
    st->edges++;
    st->labelled += gps_s >= 0;
}

static void on_edge_fd(rs_service_t *svc, int fd, short revents, void *user)
{
    pps_state_t *st = user;
    (void)fd;
    (void)revents;
    int64_t e[16];
    char err[512];
    int n = pps_edge_read(st->edge, e, 16, err, sizeof(err));
    for (int i = 0; i < n; i++)
        on_edge(st, e[i]);
    if (n < 0)
        rs_service_device_lost(svc, err);
}

static int pps_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    pps_state_t *st = state;
    st->edge = pps_edge_open(st->edge_spec, err, errlen);
    if (!st->edge) {
        /* a spec that can never work (a bad gpiod spec, the wrong kernel clock) stops the start-up; a fifo or
           PPS device that is not there yet may come */
        int may_come = strncmp(st->edge_spec, "fifo:", 5) == 0 || strncmp(st->edge_spec, "pps:", 4) == 0;
        return may_come ? RS_OPEN_RETRY : RS_OPEN_FATAL;
    }
    rs_log_info("edges from %s", pps_edge_describe(st->edge));
    rs_service_add_fd(svc, pps_edge_fd(st->edge), on_edge_fd, st);
    return RS_OPEN_OK;
}

static void pps_close(rs_service_t *svc, void *state)
{
    pps_state_t *st = state;
    if (!st->edge)
        return;
    rs_service_remove_fd(svc, pps_edge_fd(st->edge));
    pps_edge_close(st->edge);
    st->edge = NULL;
}

static void on_time(void *user, const pps_nmea_time_t *t)
{
    pps_state_t *st = user;
    if (!t->valid) {
        st->invalid_times++;
        return;
    }
    pps_label_time(&st->label, pps_gps_from_utc_s(t->utc_s, st->leap_s), st->nmea_t_host_ns);
    if (st->label.offset_changes != st->jumps_seen) {
        /* the receiver's time moved against the PPS grid: never a silent step of the time base */
        st->jumps_seen = st->label.offset_changes;
        st->alarm_until_ns = st->nmea_t_host_ns + PPS_JUMP_ALARM_NS;
        rs_log_error("ALARM: the GPS time label jumped by %+lld s against the PPS grid (jump %llu): the receiver's "
                     "time now says %+lld s from what it said; the time base follows the new label, so GPS times "
                     "after this differ by that much%s",
                     (long long)st->label.last_jump_s, (unsigned long long)st->label.offset_changes,
                     (long long)st->label.last_jump_s,
                     st->label.last_jump_s == -1 || st->label.last_jump_s == 1 ? " (a leap second? --leap-s is fixed)" : "");
    }
}

static void pps_input(rs_service_t *svc, void *state, const uint8_t *buf, size_t len, int64_t t_host_ns)
{
    pps_state_t *st = state;
    (void)svc;
    st->nmea_t_host_ns = t_host_ns;
    pps_nmea_push(&st->parser, buf, len, on_time, st);
}

static void pps_reopened(rs_service_t *svc, void *state)
{
    pps_state_t *st = state;
    (void)svc;
    st->parser.in_sentence = 0; /* no partial sentence across a reopen */
    st->parser.len = 0;
}

static void pps_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    pps_state_t *st = state;
    const rs_timebase_t *tb = rs_service_timebase(svc);
    int64_t t_ns;
    double sigma;
    int s = rs_timebase_map(tb, rs_time_monotonic_ns(), &t_ns, &sigma);
    char alarm[96] = "";
    if (st->label.offset_changes && rs_time_monotonic_ns() < st->alarm_until_ns)
        snprintf(alarm, sizeof(alarm), "ALARM: GPS time label jumped %+lld s, ", (long long)st->label.last_jump_s);
    snprintf(status, len, "%s%s, %lld edges (%lld labelled), rate error %.3f ppm, sigma %.0f ns%s%s", alarm,
             s == RS_SYNC_LOCKED ? "LOCKED" : s == RS_SYNC_HOLDOVER ? "HOLDOVER" : "FREE", (long long)st->edges,
             (long long)st->labelled, rs_timebase_rate_error_ppm(tb), sigma, st->edge ? "" : ", edge source not open",
             rs_service_input_connected(svc) ? "" : ", NMEA port not open");
    rs_counters_t *c = rs_service_counters(svc);
    c->samples = st->edges;
    c->checksum_errors = (int64_t)st->parser.checksum_errors;
    c->resyncs = (int64_t)st->label.regrids;
    c->dropped = rs_timebase_missing_edges(tb);
    c->errors = (int64_t)st->parser.malformed;
    c->skipped = rs_timebase_rejected_edges(tb);
    rs_service_health_extra(svc, "rejected_edges", rs_timebase_rejected_edges(tb));
    rs_service_health_extra(svc, "off_grid_edges", (int64_t)st->label.off_grid);
    rs_service_health_extra(svc, "nmea_times", (int64_t)st->parser.times);
    rs_service_health_extra(svc, "nmea_invalid_times", st->invalid_times);
    rs_service_health_extra(svc, "label_changes", (int64_t)st->label.offset_changes);
    rs_service_health_extra(svc, "label_jump_s", st->label.last_jump_s);
    rs_service_health_extra(svc, "time_alarm", st->label.offset_changes && rs_time_monotonic_ns() < st->alarm_until_ns);
    rs_service_health_extra(svc, "chrony_samples", (int64_t)st->chrony.sent);
}

static void pps_fini(rs_service_t *svc, void *state)
{
    pps_state_t *st = state;
    const rs_timebase_t *tb = rs_service_timebase(svc);
    rs_log_info("%lld edges (%lld labelled), %lld rejected, %lld missing, %llu NMEA checksum errors",
                (long long)st->edges, (long long)st->labelled, (long long)rs_timebase_rejected_edges(tb),
                (long long)rs_timebase_missing_edges(tb), (unsigned long long)st->parser.checksum_errors);
    if (st->chrony_path)
        pps_chrony_close(&st->chrony);
}

const rs_driver_t pps_driver = {
    .name = "pps",
    .summary = "PPS edges from the GNSS receiver, labelled with their GPS second from its NMEA\n"
               "(ZDA/RMC, any talker), fitted to the host clock and published as pps_t per edge.",
    .default_channel = "PPS",
    .default_baud = 9600,
    .inputs = RS_INPUT_SERIAL,
    .port_option = "nmea",
    .timebase_source = 1,
    .options = pps_options,
    .state_size = sizeof(pps_state_t),
    .option = pps_option,
    .init = pps_init,
    .open = pps_open,
    .close = pps_close,
    .input = pps_input,
    .reopened = pps_reopened,
    .health = pps_health,
    .fini = pps_fini,
};
