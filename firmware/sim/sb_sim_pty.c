/* sb_sim_pty: the sync board's core on a simulated crystal and PPS, in real time, talking on a pseudo-terminal
   (what rigsync-trigger and the rig simulator use instead of a board); writes each trigger's true time. */
#define _GNU_SOURCE
#include "sb_sim.h"

#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static volatile sig_atomic_t stop;
static void on_signal(int sig) { (void)sig; stop = 1; }

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* true GPS time of host CLOCK_MONOTONIC instants: a constant offset, or a table of (GPS second, host ns of its edge)
   interpolated linearly (the rig simulator's host clock runs tens of ppm off GPS) */
typedef struct gps_map {
    int64_t gps_minus_mono;
    size_t n;
    int64_t *gps_s;
    double *host_ns;
} gps_map_t;

static double gps_of_mono(const gps_map_t *g, int64_t mono)
{
    if (g->n < 2)
        return (double)mono + (double)g->gps_minus_mono;
    size_t i = 0;
    while (i + 2 < g->n && (double)mono >= g->host_ns[i + 1])
        i++;
    double slope = 1e9 * (double)(g->gps_s[i + 1] - g->gps_s[i]) / (g->host_ns[i + 1] - g->host_ns[i]);
    return (double)g->gps_s[i] * 1e9 + ((double)mono - g->host_ns[i]) * slope;
}

/* the host CLOCK_MONOTONIC instant of a true GPS time (the inverse of gps_of_mono) */
static double mono_of_gps(const gps_map_t *g, int64_t gps_ns)
{
    if (g->n < 2)
        return (double)(gps_ns - g->gps_minus_mono);
    size_t i = 0;
    while (i + 2 < g->n && gps_ns >= g->gps_s[i + 1] * 1000000000LL)
        i++;
    double slope = (g->host_ns[i + 1] - g->host_ns[i]) / (1e9 * (double)(g->gps_s[i + 1] - g->gps_s[i]));
    /* the difference in integers first: a double at GPS epoch scale keeps only 256 ns */
    return g->host_ns[i] + (double)(gps_ns - g->gps_s[i] * 1000000000LL) * slope;
}

static int load_table(gps_map_t *g, const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f)
        return -1;
    size_t cap = 0;
    long long a;
    double b;
    while (fscanf(f, "%lld %lf", &a, &b) == 2) {
        if (g->n == cap) {
            cap = cap ? 2 * cap : 256;
            g->gps_s = realloc(g->gps_s, cap * sizeof(int64_t));
            g->host_ns = realloc(g->host_ns, cap * sizeof(double));
        }
        g->gps_s[g->n] = a;
        g->host_ns[g->n] = b;
        g->n++;
    }
    fclose(f);
    return g->n >= 2 ? 0 : -1;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: sb_sim_pty --link PATH [--truth FILE] [--gps-minus-mono-ns N] [--ppm P] [--wander-ppm W]\n"
            "                  [--jitter-ns J] [--missing P] [--spurious-per-s R] [--no-pps-from S --no-pps-until S]\n"
            "                  [--seed N] [--duration S]\n"
            "  --link PATH          symlink to the pty's slave side (what rigsync-trigger --port opens)\n"
            "  --truth FILE         one line per trigger fired: seq true_rising_edge_gps_ns its_host_monotonic_ns\n"
            "  --gps-minus-mono-ns  true GPS time minus host CLOCK_MONOTONIC, ns (default: from the system clock)\n"
            "  --gps-host-table F   or: lines 'gps_second host_monotonic_ns_of_its_edge' (the rig's PPS truth)\n"
            "  --ppm, --wander-ppm  the board crystal's offset and slow wander, ppm (default 20, 1)\n"
            "  --jitter-ns          PPS jitter, 1-sigma (default 50); --missing: share of pulses lost (0)\n"
            "  --spurious-per-s     spurious PPS pulses a second (0); --no-pps-from/--until: an outage, seconds\n"
            "                       after the start\n");
}

int main(int argc, char **argv)
{
    const char *link_path = NULL, *truth_path = NULL, *table_path = NULL;
    double ppm = 20.0, wander = 1.0, jitter = 50.0, missing = 0.0, spurious = 0.0, duration = 0.0;
    double no_from = -1, no_until = -1;
    long long seed = 1;
    int have_offset = 0;
    int64_t gps_minus_mono = 0;
    static const struct option opts[] = {
        {"link", required_argument, NULL, 'l'}, {"truth", required_argument, NULL, 't'},
        {"gps-minus-mono-ns", required_argument, NULL, 'g'}, {"gps-host-table", required_argument, NULL, 'T'}, {"ppm", required_argument, NULL, 'p'},
        {"wander-ppm", required_argument, NULL, 'w'}, {"jitter-ns", required_argument, NULL, 'j'},
        {"missing", required_argument, NULL, 'm'}, {"spurious-per-s", required_argument, NULL, 's'},
        {"no-pps-from", required_argument, NULL, 'f'}, {"no-pps-until", required_argument, NULL, 'u'},
        {"seed", required_argument, NULL, 'S'}, {"duration", required_argument, NULL, 'd'},
        {"help", no_argument, NULL, 'h'}, {NULL, 0, NULL, 0}};
    int c;
    while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
        switch (c) {
        case 'l': link_path = optarg; break;
        case 't': truth_path = optarg; break;
        case 'T': table_path = optarg; break;
        case 'g': gps_minus_mono = strtoll(optarg, NULL, 10); have_offset = 1; break;
        case 'p': ppm = atof(optarg); break;
        case 'w': wander = atof(optarg); break;
        case 'j': jitter = atof(optarg); break;
        case 'm': missing = atof(optarg); break;
        case 's': spurious = atof(optarg); break;
        case 'f': no_from = atof(optarg); break;
        case 'u': no_until = atof(optarg); break;
        case 'S': seed = atoll(optarg); break;
        case 'd': duration = atof(optarg); break;
        case 'h': usage(); return 0;
        default: usage(); return 2;
        }
    }
    if (!link_path) {
        usage();
        return 2;
    }
    if (!have_offset) {
        /* GPS = UTC + 18 s, from the GPS epoch (Unix 315964800) */
        struct timespec rt;
        clock_gettime(CLOCK_REALTIME, &rt);
        int64_t gps_now = ((int64_t)rt.tv_sec - 315964800LL + 18) * 1000000000LL + rt.tv_nsec;
        gps_minus_mono = gps_now - mono_ns();
    }
    gps_map_t gmap = {.gps_minus_mono = gps_minus_mono};
    if (table_path && load_table(&gmap, table_path)) {
        fprintf(stderr, "sb_sim_pty: %s: no table of 'gps_second host_ns' lines\n", table_path);
        return 2;
    }
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) || unlockpt(master)) {
        perror("sb_sim_pty: pty");
        return 1;
    }
    const char *slave = ptsname(master);
    struct termios tio;
    int sfd = open(slave, O_RDWR | O_NOCTTY);
    if (sfd >= 0 && tcgetattr(sfd, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(sfd, TCSANOW, &tio);
    }
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    unlink(link_path);
    if (symlink(slave, link_path)) {
        fprintf(stderr, "sb_sim_pty: cannot link %s -> %s: %s\n", link_path, slave, strerror(errno));
        return 1;
    }
    FILE *truth = truth_path ? fopen(truth_path, "w") : NULL;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    static sb_sim_t s;
    sb_sim_init(&s, (uint64_t)seed, 84000000.0, ppm, wander);
    s.pps_jitter_ns = jitter;
    s.p_missing = missing;
    s.spurious_per_s = spurious;
    /* simulated time 0 is a whole GPS second, just ahead of now */
    int64_t gps_start = ((int64_t)(gps_of_mono(&gmap, mono_ns()) / 1e9) + 1) * 1000000000LL;
    if (no_from >= 0 && no_until > no_from) {
        s.outage_from_s = (int64_t)ceil(no_from);
        s.outage_until_s = (int64_t)ceil(no_until);
    }
    printf("sb_sim_pty: %s -> %s, simulated time 0 = GPS %lld ns\n", link_path, slave, (long long)gps_start);
    fflush(stdout);
    uint64_t written = 0;
    while (!stop) {
        int64_t t = (int64_t)(gps_of_mono(&gmap, mono_ns()) - (double)gps_start);   /* simulated time */
        if (duration > 0 && t > (int64_t)(duration * 1e9))
            break;
        if (t > 0)
            sb_sim_run_until(&s, t, 1000000);
        for (; truth && written < s.n_fired; written++) {
            uint64_t k = written % SB_SIM_FIRED_KEPT;
            int64_t gps_ns = llround(s.fired_true_ns[k]) + gps_start;
            fprintf(truth, "%u %lld %lld\n", s.fired_seq[k], (long long)gps_ns,
                    (long long)llround(mono_of_gps(&gmap, gps_ns)));
        }
        if (truth)
            fflush(truth);
        uint8_t buf[512];
        size_t n = sb_board_tx(&s.board, buf, sizeof(buf));
        if (n > 0 && write(master, buf, n) < 0 && errno != EAGAIN)
            break;
        ssize_t r = read(master, buf, sizeof(buf));
        if (r > 0)
            sb_board_rx(&s.board, buf, (size_t)r);
        struct timespec ts = {0, 500000};
        nanosleep(&ts, NULL);
    }
    unlink(link_path);
    if (truth)
        fclose(truth);
    if (sfd >= 0)
        close(sfd);
    close(master);
    return 0;
}
