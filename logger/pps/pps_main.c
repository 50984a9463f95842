/* pps_main: rigsync-pps, PPS edges labelled from the receiver's NMEA, fitted, published as pps_t on PPS. */
#include "pps_chrony.h"
#include "pps_edge.h"
#include "pps_label.h"
#include "pps_nmea.h"
#include "rs_app.h"
#include "rs_log.h"
#include "rs_serial.h"
#include "rs_time.h"
#include "rs_timebase.h"

#include "rigsync_health_t.h"
#include "rigsync_pps_t.h"

#include <errno.h>
#include <getopt.h>
#include <lcm/lcm.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


#ifndef RIGSYNC_VERSION
#define RIGSYNC_VERSION "0.0.0"
#endif

#define PPS_DEFAULT_LCM "udpm://239.255.76.67:7667?ttl=0"
#define PPS_DEFAULT_LEAP_S 18

typedef struct pps_svc {
    const char *edge_spec, *nmea_path, *lcm_url, *channel, *chrony_path;
    pps_chrony_t chrony;
    int nmea_baud, leap_s;
    lcm_t *lcm;
    pps_edge_t *edge;
    rs_serial_t *nmea;
    pps_nmea_t parser;
    pps_label_t label;
    rs_timebase_t *tb;
    int64_t nmea_t_host_ns;
    int64_t seq, health_seq;
    int64_t edges, labelled, nmea_bytes, reconnects, invalid_times;
    int edge_ever, nmea_ever;
    int last_state;
} pps_svc_t;

static const char *state_name(int s)
{
    return s == RS_SYNC_LOCKED ? "LOCKED" : s == RS_SYNC_HOLDOVER ? "HOLDOVER" : "FREE";
}

static void on_time(void *user, const pps_nmea_time_t *t)
{
    pps_svc_t *s = user;
    if (!t->valid) {
        s->invalid_times++;
        return;
    }
    pps_label_time(&s->label, pps_gps_from_utc_s(t->utc_s, s->leap_s), s->nmea_t_host_ns);
}

static void on_edge(pps_svc_t *s, int64_t edge_ns)
{
    int64_t gps_s = pps_label_edge(&s->label, edge_ns);
    int accepted = rs_timebase_add_edge(s->tb, edge_ns, gps_s);
    rigsync_pps_t m;
    memset(&m, 0, sizeof(m));
    int64_t t_ns;
    double sigma;
    int state = rs_timebase_map(s->tb, edge_ns, &t_ns, &sigma);
    m.header.t_ns = t_ns;
    m.header.t_host_ns = edge_ns;
    m.header.t_dev = gps_s;
    m.header.seq = s->seq++;
    m.header.sync = (int8_t)state;
    m.header.t_sigma_ns = (float)sigma;
    m.edge_host_ns = edge_ns;
    m.gps_s = gps_s;
    m.leap_s = s->leap_s;
    m.rate_error_ppm = rs_timebase_rate_error_ppm(s->tb);
    m.residual_ns = rs_timebase_last_residual_ns(s->tb);
    m.sigma_ns = sigma;
    m.state = (int8_t)state;
    m.edges_used = rs_timebase_edges_used(s->tb);
    m.rejected_edges = rs_timebase_rejected_edges(s->tb);
    m.missing_edges = rs_timebase_missing_edges(s->tb);
    m.source = (char *)pps_edge_describe(s->edge);
    rigsync_pps_t_publish(s->lcm, s->channel, &m);
    if (s->chrony_path && accepted && state == RS_SYNC_LOCKED) {
        /* the edge's system-clock time now, against the UTC second that starts at it */
        int64_t label = rs_timebase_last_gps_s(s->tb);
        int64_t utc_ns = (label + PPS_GPS_EPOCH_UNIX_S - s->leap_s) * 1000000000LL;
        pps_chrony_sample_t cs = pps_chrony_sample(edge_ns + rs_time_realtime_minus_monotonic_ns(), utc_ns);
        pps_chrony_send(&s->chrony, &cs);
    }
    s->edges++;
    s->labelled += gps_s >= 0;
    if (state != s->last_state) {
        rs_log_info("time base now %s (rate error %.3f ppm, %d edges)", state_name(state), m.rate_error_ppm, m.edges_used);
        s->last_state = state;
    }
}

static void publish_health(pps_svc_t *s)
{
    rigsync_health_t h;
    memset(&h, 0, sizeof(h));
    int64_t now = rs_time_monotonic_ns();
    int64_t t_ns;
    double sigma;
    int state = rs_timebase_map(s->tb, now, &t_ns, &sigma);
    if (state != s->last_state) {
        rs_log_info("time base now %s", state_name(state));
        s->last_state = state;
    }
    h.header.t_ns = t_ns;
    h.header.t_host_ns = now;
    h.header.t_dev = now;
    h.header.seq = s->health_seq++;
    h.header.sync = (int8_t)state;
    h.header.t_sigma_ns = (float)sigma;
    char status[256];
    snprintf(status, sizeof(status), "%s, %lld edges (%lld labelled), rate error %.3f ppm, sigma %.0f ns%s%s",
             state_name(state), (long long)s->edges, (long long)s->labelled, rs_timebase_rate_error_ppm(s->tb), sigma,
             s->edge ? "" : ", edge source not open", s->nmea ? "" : ", NMEA port not open");
    h.service = "rigsync-pps";
    h.channel = (char *)s->channel;
    h.device = (char *)s->edge_spec;
    h.connected = s->edge != NULL && s->nmea != NULL;
    h.samples = s->edges;
    h.bytes = s->nmea_bytes;
    h.checksum_errors = (int64_t)s->parser.checksum_errors;
    h.resyncs = (int64_t)s->label.regrids;
    h.dropped = rs_timebase_missing_edges(s->tb);
    h.reconnects = s->reconnects;
    h.errors = (int64_t)s->parser.malformed;
    h.skipped = rs_timebase_rejected_edges(s->tb);
    h.sync = (int8_t)state;
    h.clock_skew_ppm = rs_timebase_rate_error_ppm(s->tb);
    h.clock_residual_ns = rs_timebase_last_residual_ns(s->tb);
    h.status = status;
    char *names[6] = {"rejected_edges", "off_grid_edges", "nmea_times", "nmea_invalid_times", "label_changes",
                      "chrony_samples"};
    int64_t values[6] = {rs_timebase_rejected_edges(s->tb), (int64_t)s->label.off_grid, (int64_t)s->parser.times,
                         s->invalid_times, (int64_t)s->label.offset_changes, (int64_t)s->chrony.sent};
    h.nextra = 6;
    h.extra_names = names;
    h.extra_values = values;
    rigsync_health_t_publish(s->lcm, "HEALTH", &h);
}

static void usage(FILE *f)
{
    fprintf(f, "usage: rigsync-pps --edge SOURCE --nmea PATH [--nmea-baud 9600] [--lcm URL] [options]\n\n"
               "PPS edges from the GNSS receiver, labelled with their GPS second from its NMEA\n"
               "(ZDA/RMC, any talker), fitted to the host clock and published as pps_t per edge.\n\n"
               "  --edge SOURCE      gpiod:CHIP:LINE[:falling]  GPIO line events (kernel stamps, CLOCK_MONOTONIC)\n"
               "                     pps:/dev/ppsN              Linux PPS API (CLOCK_REALTIME stamps, converted)\n"
               "                     fifo:PATH                  test source: CLOCK_MONOTONIC ns, one per line\n"
               "  --nmea PATH        the receiver's serial port\n"
               "  --nmea-baud N      its baud rate, 8N1 (default 9600)\n"
               "  --leap-s N         GPS - UTC in seconds (default %d)\n"
               "  --lcm URL          LCM provider (default %s)\n"
               "  --channel NAME     channel (default PPS); health goes on HEALTH\n"
               "  --chrony-sock PATH also feed chrony's SOCK refclock at PATH with each LOCKED edge\n"
               "  --help             this text\n  --version          print the version\n",
            PPS_DEFAULT_LEAP_S, PPS_DEFAULT_LCM);
}

static int parse_int(const char *opt, const char *v, int lo, int hi, int *out)
{
    char *end;
    long x = strtol(v, &end, 10);
    if (!*v || *end || x < lo || x > hi) {
        fprintf(stderr, "rigsync-pps: %s: '%s' is not a number in %d..%d\n", opt, v, lo, hi);
        return 0;
    }
    *out = (int)x;
    return 1;
}

static int parse_args(pps_svc_t *s, int argc, char **argv)
{
    enum { O_EDGE = 1000, O_NMEA, O_BAUD, O_LEAP, O_LCM, O_CHANNEL, O_CHRONY, O_HELP, O_VERSION };
    static const struct option opts[] = {
        {"edge", required_argument, NULL, O_EDGE}, {"nmea", required_argument, NULL, O_NMEA},
        {"nmea-baud", required_argument, NULL, O_BAUD}, {"leap-s", required_argument, NULL, O_LEAP},
        {"lcm", required_argument, NULL, O_LCM}, {"channel", required_argument, NULL, O_CHANNEL},
        {"chrony-sock", required_argument, NULL, O_CHRONY},
        {"help", no_argument, NULL, O_HELP}, {"version", no_argument, NULL, O_VERSION}, {NULL, 0, NULL, 0}};
    int c;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
        switch (c) {
        case O_EDGE: s->edge_spec = optarg; break;
        case O_NMEA: s->nmea_path = optarg; break;
        case O_BAUD: if (!parse_int("--nmea-baud", optarg, 50, 4000000, &s->nmea_baud)) return 2; break;
        case O_LEAP: if (!parse_int("--leap-s", optarg, 0, 100, &s->leap_s)) return 2; break;
        case O_LCM: s->lcm_url = optarg; break;
        case O_CHRONY: s->chrony_path = optarg; break;
        case O_CHANNEL:
            if (!*optarg) {
                fprintf(stderr, "rigsync-pps: --channel: empty channel name\n");
                return 2;
            }
            s->channel = optarg;
            break;
        case 'h':
        case O_HELP: usage(stdout); return 1;
        case O_VERSION: printf("rigsync-pps %s\n", RIGSYNC_VERSION); return 1;
        default:
            fprintf(stderr, "rigsync-pps: unknown or incomplete option '%s' (see --help)\n", argv[optind - 1]);
            return 2;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "rigsync-pps: unexpected argument '%s' (see --help)\n", argv[optind]);
        return 2;
    }
    if (!s->edge_spec || !s->nmea_path) {
        fprintf(stderr, "rigsync-pps: both --edge SOURCE and --nmea PATH are needed (see --help)\n");
        return 2;
    }
    return 0;
}

static void try_open(pps_svc_t *s, int quiet)
{
    char err[512];
    if (!s->edge) {
        s->edge = pps_edge_open(s->edge_spec, err, sizeof(err));
        if (s->edge) {
            if (s->edge_ever)
                s->reconnects++;
            rs_log_info("edges from %s", pps_edge_describe(s->edge));
            s->edge_ever = 1;
        } else if (!quiet) {
            rs_log_warn("%s; retrying every 0.5 s", err);
        }
    }
    if (!s->nmea) {
        s->nmea = rs_serial_open(s->nmea_path, s->nmea_baud, err, sizeof(err));
        if (s->nmea) {
            if (s->nmea_ever)
                s->reconnects++;
            rs_log_info("NMEA from %s at %d", s->nmea_path, s->nmea_baud);
            s->nmea_ever = 1;
            s->parser.in_sentence = 0; /* no partial sentence across a reopen */
            s->parser.len = 0;
        } else if (!quiet) {
            rs_log_warn("%s; retrying every 0.5 s", err);
        }
    }
}

int main(int argc, char **argv)
{
    pps_svc_t svc;
    pps_svc_t *s = &svc;
    memset(s, 0, sizeof(*s));
    s->lcm_url = PPS_DEFAULT_LCM;
    s->channel = "PPS";
    s->nmea_baud = 9600;
    s->leap_s = PPS_DEFAULT_LEAP_S;
    rs_log_set_name("rigsync-pps");
    int rc = parse_args(s, argc, argv);
    if (rc)
        return rc == 1 ? 0 : 2;
    pps_nmea_init(&s->parser);
    pps_label_init(&s->label, NULL);
    s->tb = rs_timebase_new();
    if (s->chrony_path) {
        char cerr[256];
        if (pps_chrony_open(&s->chrony, s->chrony_path, cerr, sizeof(cerr)) != 0) {
            rs_log_error("%s", cerr);
            return 1;
        }
        rs_log_info("feeding chrony's SOCK refclock at %s", s->chrony_path);
    }
    s->lcm = lcm_create(s->lcm_url);
    if (!s->lcm) {
        rs_log_error("cannot start LCM on '%s' (is multicast routed? see systemd/README.md)", s->lcm_url);
        return 1;
    }
    /* a source that can never work (bad spec, wrong kernel clock) is an error at start-up */
    char err[512];
    s->edge = pps_edge_open(s->edge_spec, err, sizeof(err));
    if (!s->edge) {
        rs_log_error("%s", err);
        if (strncmp(s->edge_spec, "fifo:", 5) != 0 && strncmp(s->edge_spec, "pps:", 4) != 0) {
            lcm_destroy(s->lcm);
            return 1;
        }
    } else {
        rs_log_info("edges from %s", pps_edge_describe(s->edge));
        s->edge_ever = 1;
    }
    try_open(s, 0);

    rs_app_handle_signals();
    rs_app_notify("READY=1");

    int64_t next_health = rs_time_monotonic_ns() + 1000000000LL;
    int64_t next_retry = rs_time_monotonic_ns() + 500000000LL;
    uint8_t buf[4096];
    while (!rs_app_stopping()) {
        struct pollfd pfd[2];
        int ie = -1, in = -1, nfd = 0;
        if (s->edge) {
            ie = nfd;
            pfd[nfd++] = (struct pollfd){.fd = pps_edge_fd(s->edge), .events = POLLIN};
        }
        if (s->nmea) {
            in = nfd;
            pfd[nfd++] = (struct pollfd){.fd = rs_serial_fd(s->nmea), .events = POLLIN};
        }
        int pr = poll(pfd, (nfds_t)nfd, 100);
        if (pr < 0 && errno != EINTR) {
            rs_log_error("poll: %s", strerror(errno));
            break;
        }
        /* edges before NMEA: a sentence must never be taken before the edge it labels */
        if (pr > 0 && ie >= 0 && (pfd[ie].revents & (POLLIN | POLLHUP | POLLERR))) {
            int64_t e[16];
            int n = pps_edge_read(s->edge, e, 16, err, sizeof(err));
            for (int i = 0; i < n; i++)
                on_edge(s, e[i]);
            if (n < 0) {
                rs_log_warn("%s; reopening", err);
                pps_edge_close(s->edge);
                s->edge = NULL;
            }
        }
        if (pr > 0 && in >= 0 && (pfd[in].revents & (POLLIN | POLLHUP | POLLERR))) {
            int64_t t;
            ssize_t n = rs_serial_read(s->nmea, buf, sizeof(buf), &t);
            if (n > 0) {
                s->nmea_bytes += n;
                s->nmea_t_host_ns = t;
                pps_nmea_push(&s->parser, buf, (size_t)n, on_time, s);
            } else if (n < 0) {
                rs_log_warn("NMEA port %s vanished; waiting for it to come back", s->nmea_path);
                rs_serial_close(s->nmea);
                s->nmea = NULL;
            }
        }
        int64_t now = rs_time_monotonic_ns();
        if ((!s->edge || !s->nmea) && now >= next_retry) {
            try_open(s, 1);
            next_retry = now + 500000000LL;
        }
        if (rs_app_health_due(&next_health, now))
            publish_health(s);
    }
    rs_app_notify("STOPPING=1");
    rs_log_info("stopping: %lld edges (%lld labelled), %lld rejected, %lld missing, %llu NMEA checksum errors",
                (long long)s->edges, (long long)s->labelled, (long long)rs_timebase_rejected_edges(s->tb),
                (long long)rs_timebase_missing_edges(s->tb), (unsigned long long)s->parser.checksum_errors);
    publish_health(s);
    if (s->edge)
        pps_edge_close(s->edge);
    if (s->nmea)
        rs_serial_close(s->nmea);
    lcm_destroy(s->lcm);
    if (s->chrony_path)
        pps_chrony_close(&s->chrony);
    rs_timebase_free(s->tb);
    return 0;
}
