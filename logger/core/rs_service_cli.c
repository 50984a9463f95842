/* rs_service_cli: every service's command line: the common options, the driver's own table, --help, --version. */
#include "rs_service_priv.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef RIGSYNC_VERSION
#define RIGSYNC_VERSION "0.0.0"
#endif

static const char *port_name(const rs_driver_t *d)
{
    return d->port_option ? d->port_option : "port";
}

static void baud_name(const rs_driver_t *d, char *out, size_t len)
{
    if (d->port_option)
        snprintf(out, len, "%s-baud", d->port_option);
    else
        snprintf(out, len, "baud");
}

/* one option line of --help; a help text with newlines continues under its first line */
static void help_line(FILE *f, const char *left, const char *help)
{
    fprintf(f, "  %-18s ", left);
    for (const char *p = help; *p; p++) {
        fputc(*p, f);
        if (*p == '\n')
            fprintf(f, "%21s", "");
    }
    fputc('\n', f);
}

static void usage(const rs_driver_t *d, FILE *f)
{
    char baud[64], left[96], help[160];
    baud_name(d, baud, sizeof(baud));
    fprintf(f, "usage: rigsync-%s", d->name);
    if (d->inputs & RS_INPUT_SERIAL)
        fprintf(f, " [--%s PATH [--%s %d]]", port_name(d), baud, d->default_baud);
    if (d->inputs & RS_INPUT_UDP)
        fprintf(f, " [--udp [ADDR:]PORT]");
    if (d->inputs & RS_INPUT_TCP)
        fprintf(f, " [--tcp HOST:PORT]");
    fprintf(f, " [--lcm URL] [--channel NAME] [options]\n\n%s\n\n", d->summary);
    if (d->inputs & RS_INPUT_SERIAL) {
        snprintf(left, sizeof(left), "--%s PATH", port_name(d));
        help_line(f, left, "serial device (a udev symlink is fine)");
        snprintf(left, sizeof(left), "--%s N", baud);
        snprintf(help, sizeof(help), "serial baud rate, 8N1 (default %d)", d->default_baud);
        help_line(f, left, help);
    }
    if (d->inputs & RS_INPUT_UDP)
        help_line(f, "--udp [ADDR:]PORT", "receive datagrams on this port");
    if (d->inputs & RS_INPUT_TCP)
        help_line(f, "--tcp HOST:PORT", "connect to a TCP stream");
    for (const rs_option_t *o = d->options; o && o->name; o++) {
        snprintf(left, sizeof(left), "--%s%s%s", o->name, o->arg ? " " : "", o->arg ? o->arg : "");
        help_line(f, left, o->help);
    }
    snprintf(help, sizeof(help), "LCM provider (default %s)", RS_DEFAULT_LCM);
    help_line(f, "--lcm URL", help);
    snprintf(help, sizeof(help), "data channel (default %s); health goes on HEALTH", d->default_channel);
    help_line(f, "--channel NAME", help);
    help_line(f, "--latency-us N",
              "fixed device latency to take off every stamp, us (default 0: not calibrated,\n"
              "t_sigma_ns then states the floor as 150 us; `rigsync calibrate latency`)");
    help_line(f, "--latency-sigma-us N", "1-sigma of --latency-us, us (default a quarter of it, 5 us at least)");
    help_line(f, "--cpu-latency-us N", "hold a PM QoS request (/dev/cpu_dma_latency, root) keeping CPU wake-up\n"
                                       "latency <= N us while running: sharper stamps, more power (default: none)");
    help_line(f, "--help", "this text");
    help_line(f, "--version", "print the version");
    help_line(f, "--check-config",
              "check these options (and the LCM URL) without opening the device, then exit:\n"
              "0 and 'configuration ok', or 2 and what is wrong (rigsync config check)");
    fprintf(f, "\nSIGINT, SIGTERM and SIGHUP stop the service cleanly (a final HEALTH, exit 0).\n");
}

static int parse_number(const rs_driver_t *d, const char *opt, const char *v, double lo, double hi, double *out)
{
    char *end;
    double x = strtod(v, &end);
    if (!*v || *end || !(x >= lo && x <= hi)) {
        fprintf(stderr, "rigsync-%s: --%s: '%s' is not a number in %.15g..%.15g\n", d->name, opt, v, lo, hi);
        return -1;
    }
    *out = x;
    return 0;
}

int rs_service_parse_args(rs_service_t *svc, int argc, char **argv)
{
    const rs_driver_t *d = svc->drv;
    enum {
        O_PORT = 1000,
        O_BAUD,
        O_UDP,
        O_TCP,
        O_LCM,
        O_CHANNEL,
        O_LATENCY,
        O_CPU_LATENCY,
        O_LATENCY_SIGMA,
        O_HELP,
        O_VERSION,
        O_CHECK,
        O_DRIVER
    };
    char baud[64];
    baud_name(d, baud, sizeof(baud));
    struct option opts[64];
    int n = 0;
    if (d->inputs & RS_INPUT_SERIAL) {
        opts[n++] = (struct option){port_name(d), required_argument, NULL, O_PORT};
        opts[n++] = (struct option){baud, required_argument, NULL, O_BAUD};
    }
    if (d->inputs & RS_INPUT_UDP)
        opts[n++] = (struct option){"udp", required_argument, NULL, O_UDP};
    if (d->inputs & RS_INPUT_TCP)
        opts[n++] = (struct option){"tcp", required_argument, NULL, O_TCP};
    opts[n++] = (struct option){"lcm", required_argument, NULL, O_LCM};
    opts[n++] = (struct option){"channel", required_argument, NULL, O_CHANNEL};
    opts[n++] = (struct option){"latency-us", required_argument, NULL, O_LATENCY};
    opts[n++] = (struct option){"cpu-latency-us", required_argument, NULL, O_CPU_LATENCY};
    opts[n++] = (struct option){"latency-sigma-us", required_argument, NULL, O_LATENCY_SIGMA};
    opts[n++] = (struct option){"help", no_argument, NULL, O_HELP};
    opts[n++] = (struct option){"version", no_argument, NULL, O_VERSION};
    opts[n++] = (struct option){"check-config", no_argument, NULL, O_CHECK};
    int first_driver = n;
    for (const rs_option_t *o = d->options; o && o->name && n < 62; o++) {
        int k = n - first_driver;   /* not inside the n++ expression: that order is unspecified */
        opts[n++] = (struct option){o->name, o->arg ? required_argument : no_argument, NULL, O_DRIVER + k};
    }
    opts[n] = (struct option){NULL, 0, NULL, 0};

    int c, idx;
    double v;
    opterr = 0;
    optind = 0;   /* a full reset: the unit tests run several services in one process */
    while ((c = getopt_long(argc, argv, "h", opts, &idx)) != -1) {
        switch (c) {
        case O_PORT: svc->spec.kind = RS_INPUT_SERIAL; svc->spec.path = optarg; break;
        case O_BAUD:
            if (parse_number(d, baud, optarg, 50, 4000000, &v))
                return 2;
            svc->spec.baud = (int)v;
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
        case O_LATENCY:
            if (parse_number(d, "latency-us", optarg, 0, 1e6, &v))
                return 2;
            svc->latency_ns = (int64_t)(v * 1000.0);
            svc->latency_given = 1;
            break;
        case O_LATENCY_SIGMA:
            if (parse_number(d, "latency-sigma-us", optarg, 0, 1e6, &v))
                return 2;
            svc->latency_sigma_ns = (int64_t)(v * 1000.0);
            svc->latency_sigma_given = 1;
            break;
        case O_CPU_LATENCY:
            if (parse_number(d, "cpu-latency-us", optarg, 0, 1000000, &v) || v != (int32_t)v) {
                if (v != (int32_t)v)
                    fprintf(stderr, "rigsync-%s: --cpu-latency-us: '%s' is not a whole number of us\n", d->name, optarg);
                return 2;
            }
            svc->cpu_latency_us = (int32_t)v;
            break;
        case 'h':
        case O_HELP: usage(d, stdout); return 1;
        case O_VERSION: printf("rigsync-%s %s\n", d->name, RIGSYNC_VERSION); return 1;
        case O_CHECK:
            svc->check_only = 1;
            break;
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
    if (d->inputs && !svc->spec.path) {
        fprintf(stderr, "rigsync-%s: no input given: use --%s PATH%s (see --help)\n", d->name, port_name(d),
                (d->inputs & RS_INPUT_UDP) ? ", --udp or --tcp" : "");
        return 2;
    }
    return 0;
}
