/* rs_service: CLI, input (serial/UDP/TCP), reconnects, stamping, LCM, health and shutdown for every service. */
#include "rs_service.h"
#include "rs_app.h"
#include "rs_input.h"
#include "rs_log.h"
#include "rs_time.h"

#include "rigsync_health_t.h"
#include "rigsync_pps_t.h"

#include <errno.h>
#include <getopt.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


#ifndef RIGSYNC_VERSION
#define RIGSYNC_VERSION "0.0.0"
#endif

#define RS_DEFAULT_LCM "udpm://239.255.76.67:7667?ttl=0"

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
    rs_input_t *input;
    int ever_opened;
    rs_counters_t counters;
    rs_clock_t *clock;
    rs_unwrap_t unwrap;
    int64_t last_unwrapped;
    int have_last;
    rs_timebase_t *timebase;
    int64_t seq;
    int64_t health_seq;
    int last_sync;
};

lcm_t *rs_service_lcm(rs_service_t *svc) { return svc->lcm; }
const char *rs_service_channel(const rs_service_t *svc) { return svc->channel; }
int rs_service_baud(const rs_service_t *svc) { return svc->spec.baud; }
int rs_service_input_kind(const rs_service_t *svc) { return svc->spec.kind; }
rs_counters_t *rs_service_counters(rs_service_t *svc) { return &svc->counters; }
rs_clock_t *rs_service_clock(rs_service_t *svc) { return svc->clock; }
const rs_timebase_t *rs_service_timebase(const rs_service_t *svc) { return svc->timebase; }

int64_t rs_service_next_seq(rs_service_t *svc)
{
    return svc->seq++;
}

static void fill_time(rs_service_t *svc, int64_t t_sample_host_ns, rigsync_header_t *hdr)
{
    int64_t t_ns;
    double sigma = 0.0;
    int sync = rs_timebase_map(svc->timebase, t_sample_host_ns, &t_ns, &sigma);
    hdr->t_ns = t_ns;
    hdr->sync = (int8_t)sync;
    hdr->t_sigma_ns = (float)sigma;
    if (sync != svc->last_sync) {
        static const char *names[] = {"FREE", "LOCKED", "HOLDOVER"};
        rs_log_info("time base now %s", names[sync < 0 || sync > 2 ? 0 : sync]);
        svc->last_sync = sync;
    }
}

int64_t rs_service_stamp(rs_service_t *svc, uint64_t raw_counter, int64_t t_host_ns,
                         int64_t wire_ns, rigsync_header_t *hdr)
{
    int64_t t_dev;
    int64_t step = 0;
    if (svc->drv->counter_bits > 0 && svc->drv->counter_bits < 64) {
        int reset = rs_unwrap_update(&svc->unwrap, raw_counter, t_host_ns, &t_dev);
        if (reset) {
            rs_log_warn("device counter jumped (device reset?): re-learning its clock");
            rs_clock_reset(svc->clock);
            svc->have_last = 0;
        }
    } else {
        t_dev = (int64_t)raw_counter;
    }
    if (svc->have_last)
        step = t_dev - svc->last_unwrapped;
    svc->last_unwrapped = t_dev;
    svc->have_last = 1;

    int64_t t_end_host = rs_clock_update(svc->clock, t_dev, t_host_ns);
    if (rs_clock_resets(svc->clock) && step < 0)
        step = 0;
    int64_t t_sample_host = t_end_host - wire_ns - svc->latency_ns;
    hdr->t_host_ns = t_host_ns;
    hdr->t_dev = t_dev;
    hdr->seq = rs_service_next_seq(svc);
    fill_time(svc, t_sample_host, hdr);
    return step;
}

void rs_service_stamp_host(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns,
                           int64_t t_sample_host_ns, rigsync_header_t *hdr)
{
    hdr->t_host_ns = t_host_ns;
    hdr->t_dev = t_dev;
    hdr->seq = rs_service_next_seq(svc);
    fill_time(svc, t_sample_host_ns, hdr);
}

static void on_pps(const lcm_recv_buf_t *rbuf, const char *channel, const rigsync_pps_t *msg, void *user)
{
    rs_service_t *svc = user;
    (void)rbuf;
    (void)channel;
    rs_timebase_add_edge(svc->timebase, msg->edge_host_ns, msg->gps_s);
}

static void publish_health(rs_service_t *svc)
{
    rigsync_health_t h;
    memset(&h, 0, sizeof(h));
    int64_t now = rs_time_monotonic_ns();
    rs_service_stamp_host(svc, now, now, now, &h.header);
    svc->seq--;              /* health does not consume the data channel's sequence */
    h.header.seq = svc->health_seq++;
    char status[256] = "";
    if (svc->drv->health)
        svc->drv->health(svc, svc->state, status, sizeof(status));
    if (!status[0])
        snprintf(status, sizeof(status), "%s", svc->input ? "ok" : "device not connected");
    h.service = svc->name;
    h.channel = (char *)svc->channel;
    h.device = (char *)rs_input_describe(&svc->spec);
    h.connected = svc->input != NULL;
    h.samples = svc->counters.samples;
    h.bytes = svc->counters.bytes;
    h.checksum_errors = svc->counters.checksum_errors;
    h.resyncs = svc->counters.resyncs;
    h.dropped = svc->counters.dropped;
    h.reconnects = svc->counters.reconnects;
    h.errors = svc->counters.errors;
    h.skipped = svc->counters.skipped;
    h.sync = (int8_t)svc->last_sync;
    h.clock_skew_ppm = rs_clock_skew_ppm(svc->clock);
    h.clock_residual_ns = rs_clock_residual_ns(svc->clock);
    h.status = status;
    h.nextra = 0;
    rigsync_health_t_publish(svc->lcm, "HEALTH", &h);
}

static void usage(const rs_driver_t *d, FILE *f)
{
    fprintf(f, "usage: rigsync-%s", d->name);
    if (d->inputs & RS_INPUT_SERIAL)
        fprintf(f, " [--port PATH [--baud %d]]", d->default_baud);
    if (d->inputs & RS_INPUT_UDP)
        fprintf(f, " [--udp [ADDR:]PORT]");
    if (d->inputs & RS_INPUT_TCP)
        fprintf(f, " [--tcp HOST:PORT]");
    fprintf(f, " [--lcm URL] [--channel NAME] [options]\n\n%s\n\n", d->summary);
    fprintf(f, "  --port PATH        serial device (a udev symlink is fine)\n");
    fprintf(f, "  --baud N           serial baud rate, 8N1 (default %d)\n", d->default_baud);
    if (d->inputs & RS_INPUT_UDP)
        fprintf(f, "  --udp [ADDR:]PORT  receive datagrams on this port\n");
    if (d->inputs & RS_INPUT_TCP)
        fprintf(f, "  --tcp HOST:PORT    connect to a TCP stream\n");
    fprintf(f, "  --lcm URL          LCM provider (default %s)\n", RS_DEFAULT_LCM);
    fprintf(f, "  --channel NAME     data channel (default %s); health goes on HEALTH\n", d->default_channel);
    fprintf(f, "  --latency-us N     fixed device latency to take off every stamp, us (default 0)\n");
    fprintf(f, "  --cpu-latency-us N hold a PM QoS request (/dev/cpu_dma_latency, root) keeping CPU wake-up\n"
               "                     latency <= N us while running: sharper stamps, more power (default: none)\n");
    for (const rs_option_t *o = d->options; o && o->name; o++) {
        char left[64];
        snprintf(left, sizeof(left), "--%s%s%s", o->name, o->arg ? " " : "", o->arg ? o->arg : "");
        fprintf(f, "  %-18s %s\n", left, o->help);
    }
    fprintf(f, "  --help             this text\n  --version          print the version\n");
}

static int parse_args(rs_service_t *svc, int argc, char **argv)
{
    const rs_driver_t *d = svc->drv;
    enum { O_PORT = 1000, O_BAUD, O_UDP, O_TCP, O_LCM, O_CHANNEL, O_LATENCY, O_CPU_LATENCY, O_HELP, O_VERSION, O_DRIVER };
    struct option opts[64];
    int n = 0;
    opts[n++] = (struct option){"port", required_argument, NULL, O_PORT};
    opts[n++] = (struct option){"baud", required_argument, NULL, O_BAUD};
    opts[n++] = (struct option){"udp", required_argument, NULL, O_UDP};
    opts[n++] = (struct option){"tcp", required_argument, NULL, O_TCP};
    opts[n++] = (struct option){"lcm", required_argument, NULL, O_LCM};
    opts[n++] = (struct option){"channel", required_argument, NULL, O_CHANNEL};
    opts[n++] = (struct option){"latency-us", required_argument, NULL, O_LATENCY};
    opts[n++] = (struct option){"cpu-latency-us", required_argument, NULL, O_CPU_LATENCY};
    opts[n++] = (struct option){"help", no_argument, NULL, O_HELP};
    opts[n++] = (struct option){"version", no_argument, NULL, O_VERSION};
    int first_driver = n;
    for (const rs_option_t *o = d->options; o && o->name && n < 62; o++) {
        int k = n - first_driver;   /* not inside the n++ expression: that order is unspecified */
        opts[n++] = (struct option){o->name, o->arg ? required_argument : no_argument, NULL, O_DRIVER + k};
    }
    opts[n] = (struct option){NULL, 0, NULL, 0};

    int c, idx;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "h", opts, &idx)) != -1) {
        char *end = NULL;
        switch (c) {
        case O_PORT: svc->spec.kind = RS_INPUT_SERIAL; svc->spec.path = optarg; break;
        case O_BAUD:
            svc->spec.baud = (int)strtol(optarg, &end, 10);
            if (!*optarg || *end || svc->spec.baud <= 0) {
                fprintf(stderr, "rigsync-%s: --baud: '%s' is not a baud rate\n", d->name, optarg);
                return 2;
            }
            break;
        case O_UDP: svc->spec.kind = RS_INPUT_UDP; svc->spec.path = optarg; break;
        case O_TCP: svc->spec.kind = RS_INPUT_TCP; svc->spec.path = optarg; break;
        case O_LCM: svc->lcm_url = optarg; break;
        case O_CHANNEL:
            if (!*optarg) {
                fprintf(stderr, "rigsync-%s: --channel: empty channel name\n", d->name);
                return 2;
            }
            svc->channel = optarg;
            break;
        case O_LATENCY: {
            double us = strtod(optarg, &end);
            if (!*optarg || *end || us < 0 || us > 1e6) {
                fprintf(stderr, "rigsync-%s: --latency-us: '%s' is not a latency in us (0..1e6)\n", d->name, optarg);
                return 2;
            }
            svc->latency_ns = (int64_t)(us * 1000.0);
            break;
        }
        case O_CPU_LATENCY: {
            long us = strtol(optarg, &end, 10);
            if (!*optarg || *end || us < 0 || us > 1000000) {
                fprintf(stderr, "rigsync-%s: --cpu-latency-us: '%s' is not a latency in us (0..1000000)\n", d->name,
                        optarg);
                return 2;
            }
            svc->cpu_latency_us = (int32_t)us;
            break;
        }
        case 'h':
        case O_HELP: usage(d, stdout); return 1;
        case O_VERSION: printf("rigsync-%s %s\n", d->name, RIGSYNC_VERSION); return 1;
        case '?':
        case ':':
            fprintf(stderr, "rigsync-%s: unknown or incomplete option '%s' (see --help)\n", d->name, argv[optind - 1]);
            return 2;
        default:
            if (c >= O_DRIVER && d->option) {
                const rs_option_t *o = &d->options[c - O_DRIVER];
                if (d->option(svc, svc->state, o->name, o->arg ? optarg : NULL) != 0)
                    return 2;
            }
            break;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "rigsync-%s: unexpected argument '%s' (see --help)\n", d->name, argv[optind]);
        return 2;
    }
    if (!svc->spec.path) {
        fprintf(stderr, "rigsync-%s: no input given: use --port PATH%s (see --help)\n", d->name,
                (d->inputs & RS_INPUT_UDP) ? ", --udp or --tcp" : "");
        return 2;
    }
    if (!(d->inputs & svc->spec.kind)) {
        fprintf(stderr, "rigsync-%s: this service does not take that input kind\n", d->name);
        return 2;
    }
    return 0;
}

static int try_open(rs_service_t *svc, int quiet)
{
    char err[512] = "";
    svc->input = rs_input_open(&svc->spec, err, sizeof(err));
    if (!svc->input) {
        if (!quiet)
            rs_log_warn("%s; retrying every 0.5 s", err);
        return 0;
    }
    if (svc->ever_opened) {
        svc->counters.reconnects++;
        rs_log_info("%s is back (reconnect %lld)", rs_input_describe(&svc->spec), (long long)svc->counters.reconnects);
        if (svc->drv->reopened)
            svc->drv->reopened(svc, svc->state);
    } else {
        rs_log_info("reading %s", rs_input_describe(&svc->spec));
    }
    svc->ever_opened = 1;
    return 1;
}

int rs_service_main(const rs_driver_t *driver, int argc, char **argv)
{
    rs_service_t svc_storage;
    rs_service_t *svc = &svc_storage;
    memset(svc, 0, sizeof(*svc));
    svc->drv = driver;
    snprintf(svc->name, sizeof(svc->name), "rigsync-%s", driver->name);
    rs_log_set_name(svc->name);
    svc->lcm_url = RS_DEFAULT_LCM;
    svc->channel = driver->default_channel;
    svc->spec.baud = driver->default_baud;
    svc->state = driver->state_size ? calloc(1, driver->state_size) : NULL;
    svc->cpu_latency_us = -1;

    int rc = parse_args(svc, argc, argv);
    if (rc)
        return rc == 1 ? 0 : 2;

    if (svc->cpu_latency_us >= 0) {
        char qerr[256];
        if (rs_app_cpu_latency(NULL, svc->cpu_latency_us, qerr, sizeof(qerr)) == 0)
            rs_log_info("holding CPU wake-up latency at <= %d us (PM QoS)", (int)svc->cpu_latency_us);
        else
            rs_log_warn("%s; stamps carry the CPUs' idle wake-up time", qerr);
    }

    rs_clock_config_t ccfg = rs_clock_config_default(driver->tick_ns);
    svc->clock = rs_clock_new(&ccfg);
    rs_unwrap_init(&svc->unwrap, driver->counter_bits > 0 ? driver->counter_bits : 63, driver->tick_ns);
    svc->timebase = rs_timebase_new();

    svc->lcm = lcm_create(svc->lcm_url);
    if (!svc->lcm) {
        rs_log_error("cannot start LCM on '%s' (is multicast routed? see systemd/README.md)", svc->lcm_url);
        return 1;
    }
    rigsync_pps_t_subscribe(svc->lcm, "PPS", on_pps, svc);

    if (driver->init && driver->init(svc, svc->state) != 0) {
        rs_log_error("driver start-up failed");
        lcm_destroy(svc->lcm);
        return 1;
    }

    rs_app_handle_signals();

    try_open(svc, 0);
    rs_app_notify("READY=1");

    int64_t next_health = rs_time_monotonic_ns() + 1000000000LL;
    int64_t next_retry = rs_time_monotonic_ns() + 500000000LL;
    int lcm_fd = lcm_get_fileno(svc->lcm);
    uint8_t buf[65536];
    while (!rs_app_stopping()) {
        struct pollfd pfd[2];
        int nfd = 0;
        pfd[nfd++] = (struct pollfd){.fd = lcm_fd, .events = POLLIN};
        if (svc->input)
            pfd[nfd++] = (struct pollfd){.fd = rs_input_fd(svc->input), .events = POLLIN};
        int pr = poll(pfd, nfd, 100);
        if (pr < 0 && errno != EINTR) {
            rs_log_error("poll: %s", strerror(errno));
            break;
        }
        if (pr > 0 && (pfd[0].revents & POLLIN))
            lcm_handle_timeout(svc->lcm, 0);
        if (pr > 0 && svc->input && nfd > 1 && (pfd[1].revents & (POLLIN | POLLHUP | POLLERR))) {
            int64_t t_host_ns;
            ssize_t n = rs_input_read(svc->input, buf, sizeof(buf), &t_host_ns);
            if (n > 0) {
                svc->counters.bytes += n;
                driver->input(svc, svc->state, buf, (size_t)n, t_host_ns);
            } else if (n < 0) {
                rs_log_warn("%s vanished; waiting for it to come back", rs_input_describe(&svc->spec));
                rs_input_close(svc->input);
                svc->input = NULL;
                next_retry = rs_time_monotonic_ns() + 200000000LL;
            }
        }
        int64_t now = rs_time_monotonic_ns();
        if (!svc->input && now >= next_retry) {
            try_open(svc, 1);
            next_retry = now + 500000000LL;
        }
        if (rs_app_health_due(&next_health, now))
            publish_health(svc);
    }
    rs_app_notify("STOPPING=1");
    rs_log_info("stopping: %lld samples, %lld checksum errors, %lld dropped, %lld reconnects",
                (long long)svc->counters.samples, (long long)svc->counters.checksum_errors,
                (long long)svc->counters.dropped, (long long)svc->counters.reconnects);
    publish_health(svc);
    if (driver->fini)
        driver->fini(svc, svc->state);
    if (svc->input)
        rs_input_close(svc->input);
    lcm_destroy(svc->lcm);
    rs_clock_free(svc->clock);
    rs_timebase_free(svc->timebase);
    free(svc->state);
    return 0;
}
