/* pps_driver: rigsync-pps, PPS edges labelled from the receiver's NMEA, fitted, published as pps_t on PPS. */
#include "pps_chrony.h"
#include "pps_edge.h"
#include "pps_label.h"
#include "pps_leap.h"
#include "pps_nmea.h"
#include "rs_log.h"
#include "rs_service.h"
#include "rs_time.h"

#include "rigsync_pps_t.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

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
    int leap_s, leap_set;  /* --leap-s */
    const char *leap_path; /* --leap-file */
    int leap_path_set;
    pps_leap_t leap_table;
    int have_table;
    int recv_leap_s, recv_leap_known; /* GPS - UTC from the receiver (PUBX,04 without 'D') */
    int leap_src;                     /* where the GPS - UTC of the last time sentence came from (PPS_LEAP_SRC_*) */
    int leap_used;                    /* and its value (-1 before any) */
    int64_t leap_corrections;         /* GPS - UTC corrected by a better source: labels stepped on purpose */
    int64_t tb_steps_seen;            /* time base steps already raised as alarms */
    int64_t step_alarm;               /* 1 once the time base stepped: latched */
    pps_chrony_t chrony;
    pps_edge_t *edge;
    pps_nmea_t parser;
    pps_label_t label;
    int64_t nmea_t_host_ns;
    int64_t edges, labelled, invalid_times;
    uint64_t jumps_seen;           /* label jumps already raised as alarms */
    int64_t alarm_until_ns;        /* HEALTH says ALARM until then (host ns) */
} pps_state_t;

/* the alarm stays on HEALTH while the receiver's time disagrees with the PPS count, and this long after */
#define PPS_JUMP_ALARM_NS (60LL * 1000000000LL)

/* where GPS - UTC comes from, best last: the receiver's word beats the leap-second file, which beats the flag */
enum { PPS_LEAP_SRC_DEFAULT = 0, PPS_LEAP_SRC_FLAG = 1, PPS_LEAP_SRC_FILE = 2, PPS_LEAP_SRC_RECEIVER = 3 };
static const char *leap_src_name[] = {"the built-in default", "--leap-s", "the leap-second file", "the receiver"};

static const rs_option_t pps_options[] = {
    {"edge", "SOURCE",
     "gpiod:CHIP:LINE[:falling]  GPIO line events (kernel stamps, CLOCK_MONOTONIC)\n"
     "pps:/dev/ppsN              Linux PPS API (CLOCK_REALTIME stamps, converted)\n"
     "fifo:PATH                  test source: CLOCK_MONOTONIC ns, one per line"},
    {"leap-s", "N",
     "GPS - UTC in seconds when neither the receiver (u-blox PUBX,04) nor a leap-second\n"
     "file says (default 18)"},
    {"leap-file", "PATH",
     "leap-second list (IERS/NTP leap-seconds.list format; default\n" PPS_LEAP_FILE_DEFAULT
     " when it exists; 'none': not used)"},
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
    } else if (strcmp(name, "leap-file") == 0) {
        st->leap_path = strcmp(value, "none") == 0 ? NULL : value;
        st->leap_path_set = 1;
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
    st->leap_used = -1;
    if (!st->leap_path_set && access(PPS_LEAP_FILE_DEFAULT, R_OK) == 0)
        st->leap_path = PPS_LEAP_FILE_DEFAULT;
    if (st->leap_path) {
        char err[512];
        if (pps_leap_load(&st->leap_table, st->leap_path, err, sizeof(err)) != 0) {
            rs_log_error("%s", err);
            return st->leap_path_set ? 2 : 1;
        }
        st->have_table = 1;
        int64_t now_utc = rs_time_realtime_ns() / 1000000000LL;
        if (st->leap_table.expires_utc_s && now_utc > st->leap_table.expires_utc_s)
            rs_log_warn("the leap-second file %s expired %.0f days ago: a leap second since then is not in it "
                        "(the receiver's PUBX,04 still counts)",
                        st->leap_path, (now_utc - st->leap_table.expires_utc_s) / 86400.0);
        rs_log_info("GPS - UTC from %s (%d s now) unless the receiver says", st->leap_path,
                    pps_leap_gps_utc(&st->leap_table, now_utc));
    }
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

/* --check-config: an edge source is given and well-formed (nothing is opened: the chip may not be there yet) */
static int pps_check(rs_service_t *svc, void *state)
{
    pps_state_t *st = state;
    (void)svc;
    char err[256] = "", chip[64];
    unsigned line;
    int falling;
    const char *e = st->edge_spec;
    if (!e) {
        fprintf(stderr,
                "rigsync-pps: --edge SOURCE is missing (gpiod:CHIP:LINE[:falling], pps:/dev/ppsN or fifo:PATH)\n");
        return -1;
    }
    if (strncmp(e, "gpiod:", 6) == 0) {
        if (!pps_gpiod_parse_spec(e + 6, chip, sizeof(chip), &line, &falling, err, sizeof(err))) {
            fprintf(stderr, "rigsync-pps: --edge %s\n", err);
            return -1;
        }
    } else if ((strncmp(e, "pps:", 4) != 0 || !e[4]) && (strncmp(e, "fifo:", 5) != 0 || !e[5])) {
        fprintf(stderr,
                "rigsync-pps: --edge '%s': unknown kind (gpiod:CHIP:LINE[:falling], pps:/dev/ppsN or fifo:PATH)\n", e);
        return -1;
    }
    return 0;
}

static void on_edge(pps_state_t *st, int64_t edge_ns)
{
    rs_service_t *svc = st->svc;
    rs_timebase_t *tb = rs_service_timebase(svc);
    int64_t gps_s = pps_label_edge(&st->label, edge_ns);
    int accepted = rs_timebase_add_edge(tb, edge_ns, gps_s);
    if (rs_timebase_steps(tb) != st->tb_steps_seen) {
        st->tb_steps_seen = rs_timebase_steps(tb);
        st->step_alarm = 1;
        rs_log_error("ALARM: the time base stepped on a re-lock (step %lld): GPS times from here on differ from "
                     "those before by the step; the alarm stays until the service restarts",
                     (long long)st->tb_steps_seen);
    }
    rigsync_pps_t m;
    memset(&m, 0, sizeof(m));
    rs_service_stamp_host(svc, gps_s, edge_ns, edge_ns, &m.header);
    int64_t t_ns;
    double sigma;
    rs_timebase_map(tb, edge_ns, &t_ns, &sigma);
    m.edge_host_ns = edge_ns;
    m.gps_s = gps_s;
    m.leap_s = st->leap_used >= 0 ? st->leap_used : st->leap_s;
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
        int64_t utc_ns = (label + PPS_GPS_EPOCH_UNIX_S - m.leap_s) * 1000000000LL;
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

/* GPS - UTC for one time sentence, and where it comes from */
static int leap_for(pps_state_t *st, const pps_nmea_time_t *t, int *src)
{
    if (t->gps_utc_known) {
        st->recv_leap_s = t->gps_utc_s;
        st->recv_leap_known = 1;
    }
    if (st->recv_leap_known) {
        *src = PPS_LEAP_SRC_RECEIVER;
        return st->recv_leap_s;
    }
    if (st->have_table) {
        /* second 60 is the old day's: utc_s counts it as the next 00, the leap second is not in force yet */
        int v = pps_leap_gps_utc(&st->leap_table, t->utc_s - (t->leap_second ? 1 : 0));
        if (v >= 0) {
            *src = PPS_LEAP_SRC_FILE;
            return v;
        }
    }
    *src = st->leap_set ? PPS_LEAP_SRC_FLAG : PPS_LEAP_SRC_DEFAULT;
    return st->leap_s;
}

static int alarm_now(const pps_state_t *st, int64_t now)
{
    return st->step_alarm || st->label.disagree_s != 0 || (st->label.offset_changes && now < st->alarm_until_ns);
}

static void on_time(void *user, const pps_nmea_time_t *t)
{
    pps_state_t *st = user;
    if (!t->valid) {
        st->invalid_times++;
        return;
    }
    int src;
    int leap = leap_for(st, t, &src);
    if (st->leap_used >= 0 && leap != st->leap_used) {
        if (src != st->leap_src) {
            /* a better source corrects GPS - UTC: the labels step by the difference, on purpose and said */
            st->leap_corrections++;
            pps_label_shift(&st->label, leap - st->leap_used);
            rs_log_warn("GPS - UTC is %d s from %s (it was %d s from %s): the GPS labels step by %+d s", leap,
                        leap_src_name[src], st->leap_used, leap_src_name[st->leap_src], leap - st->leap_used);
        } else {
            rs_log_info("leap second: GPS - UTC now %d s (from %s); GPS time goes on without a step", leap,
                        leap_src_name[src]);
        }
    } else if (st->leap_used < 0) {
        rs_log_info("GPS - UTC %d s from %s", leap, leap_src_name[src]);
    }
    if (st->leap_set && src > PPS_LEAP_SRC_FLAG && leap != st->leap_s && st->leap_src != src)
        rs_log_warn("--leap-s %d disagrees with %s (%d s): using %s", st->leap_s, leap_src_name[src], leap,
                    leap_src_name[src]);
    st->leap_used = leap;
    st->leap_src = src;
    uint64_t before = st->label.offset_changes;
    int64_t disagree_before = st->label.disagree_s;
    pps_label_time(&st->label, pps_gps_from_utc_s(t->utc_s, leap), st->nmea_t_host_ns);
    if (st->label.offset_changes != before) {
        /* the receiver's time moved against the PPS grid: never a silent step of the time base, never followed */
        st->jumps_seen = st->label.offset_changes;
        rs_log_error("ALARM: the GPS time label jumped by %+lld s against the PPS grid (jump %llu): the receiver's "
                     "time now says %+lld s from the PPS count; the labels keep the count (no step) and the alarm "
                     "stays while the receiver disagrees%s",
                     (long long)st->label.last_jump_s, (unsigned long long)st->label.offset_changes,
                     (long long)st->label.disagree_s,
                     st->label.last_jump_s == -1 || st->label.last_jump_s == 1
                         ? " (not a leap second: GPS - UTC comes from the receiver or the leap-second file)"
                         : "");
    }
    if (disagree_before != 0 && st->label.disagree_s == 0) {
        st->alarm_until_ns = st->nmea_t_host_ns + PPS_JUMP_ALARM_NS;
        rs_log_warn("the receiver's time agrees with the PPS count again (it was %+lld s off)",
                    (long long)disagree_before);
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
    char alarm[128] = "";
    int64_t now = rs_time_monotonic_ns();
    if (st->label.disagree_s != 0 || (st->label.offset_changes && now < st->alarm_until_ns))
        snprintf(alarm, sizeof(alarm), "ALARM: GPS time label jumped %+lld s (receiver %+lld s from the PPS count), ",
                 (long long)st->label.last_jump_s, (long long)st->label.disagree_s);
    else if (st->step_alarm)
        snprintf(alarm, sizeof(alarm), "ALARM: the time base stepped (%lld), ", (long long)st->tb_steps_seen);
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
    rs_service_health_extra(svc, "label_disagree_s", st->label.disagree_s);
    rs_service_health_extra(svc, "time_alarm", alarm_now(st, now));
    rs_service_health_extra(svc, "time_steps", st->tb_steps_seen);
    rs_service_health_extra(svc, "leap_s", st->leap_used >= 0 ? st->leap_used : st->leap_s);
    rs_service_health_extra(svc, "leap_source",
                            st->leap_used >= 0 ? st->leap_src
                                               : (st->leap_set ? PPS_LEAP_SRC_FLAG : PPS_LEAP_SRC_DEFAULT));
    rs_service_health_extra(svc, "leap_corrections", st->leap_corrections);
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
               "(ZDA/RMC, any talker; GPS - UTC from u-blox PUBX,04 or a leap-second file), fitted to the\n"
               "host clock and published as pps_t per edge.",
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
    .check = pps_check,
};
