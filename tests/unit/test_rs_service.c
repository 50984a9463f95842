/* Unit tests of the service core's loop (rs_service): timers, fds, open/close with back-off, HEALTH extras by
   name, the stop signals and sd_notify, with test drivers run in-process on memq:// LCM. */
#include "rs_service.h"
#include "rs_test.h"
#include "rs_time.h"

#include "rigsync_health_t.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#define MS 1000000LL

/* what the test drivers saw; one scenario at a time */
static struct {
    int scenario;
    lcm_t *lcm;
    int stop_sig;                 /* the signal the stop timer raises */
    int64_t stop_after_ns;
    int signalled;
    /* timers */
    int n20, n50, n_once;
    int64_t t20[128], t50[64], t_start;
    /* fds */
    int pipe_fd[2], hup_fd[2];
    int writes, reads, hups;
    char got[256];
    size_t got_len;
    /* open/close */
    int opens, closes, fini_after_close, fails_left, lost_at_open, loss_timer;
    int64_t t_open[16];
    /* health */
    int healths, healths_after_signal;
    rigsync_health_t last;        /* copied scalars; extras below */
    int nextra;
    char extra_names[8][64];
    int64_t extra_values[8];
    char status[128];
} g;

static const char *argv_memq[] = {"rigsync-test", "--lcm", "memq://", NULL};

static void on_health(const lcm_recv_buf_t *rbuf, const char *channel, const rigsync_health_t *h, void *user)
{
    (void)rbuf;
    (void)channel;
    (void)user;
    g.healths++;
    g.healths_after_signal += g.signalled;
    g.last = *h;
    g.nextra = h->nextra < 8 ? h->nextra : 8;
    for (int i = 0; i < g.nextra; i++) {
        snprintf(g.extra_names[i], sizeof(g.extra_names[i]), "%s", h->extra_names[i]);
        g.extra_values[i] = h->extra_values[i];
    }
    snprintf(g.status, sizeof(g.status), "%s", h->status);
    g.last.extra_names = NULL;
    g.last.extra_values = NULL;
    g.last.status = g.last.service = g.last.channel = g.last.device = NULL;
}

static void stop_timer(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)svc;
    (void)now_ns;
    (void)user;
    if (!g.signalled) {
        g.signalled = 1;
        raise(g.stop_sig);
    }
}

static int t_init(rs_service_t *svc, void *state)
{
    (void)state;
    g.lcm = rs_service_lcm(svc);
    rigsync_health_t_subscribe(g.lcm, "HEALTH", on_health, NULL);
    g.t_start = rs_time_monotonic_ns();
    rs_service_add_timer(svc, g.stop_after_ns, stop_timer, NULL);
    return 0;
}

static void t_fini(rs_service_t *svc, void *state)
{
    (void)svc;
    (void)state;
    g.fini_after_close = g.closes;
    /* the final HEALTH went out just before: hand it to our subscriber (memq delivers on handle) */
    while (lcm_handle_timeout(g.lcm, 0) > 0)
        ;
}

/* ---- timers ---- */

static void tick20(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)svc;
    (void)user;
    if (g.n20 < 128)
        g.t20[g.n20] = now_ns;
    g.n20++;
}

static void tick50(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)svc;
    (void)user;
    if (g.n50 < 64)
        g.t50[g.n50] = now_ns;
    g.n50++;
}

static int once_id;
static void tick_once(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)now_ns;
    (void)user;
    g.n_once++;
    rs_service_remove_timer(svc, once_id);
}

static int timers_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    (void)state;
    (void)err;
    (void)errlen;
    RS_CHECK(rs_service_add_timer(svc, 20 * MS, tick20, NULL) >= 0);
    RS_CHECK(rs_service_add_timer(svc, 50 * MS, tick50, NULL) >= 0);
    once_id = rs_service_add_timer(svc, 30 * MS, tick_once, NULL);
    RS_CHECK(once_id >= 0);
    RS_CHECK(rs_service_add_timer(svc, 0, tick50, NULL) == -1);
    return RS_OPEN_OK;
}

static const rs_driver_t timers_driver = {
    .name = "test", .summary = "timers", .default_channel = "TEST",
    .init = t_init, .open = timers_open, .fini = t_fini,
};

static void timers_fire_at_their_period_never_early(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGTERM;
    g.stop_after_ns = 1000 * MS + 5 * MS;
    RS_CHECK(rs_service_main(&timers_driver, 3, (char **)argv_memq) == 0);
    /* about 1 s of a 20 ms and a 50 ms timer: a loaded machine may run late, never early nor twice */
    RS_CHECK_MSG(g.n20 >= 25 && g.n20 <= 50, "20 ms timer fired %d times in 1 s", g.n20);
    RS_CHECK_MSG(g.n50 >= 10 && g.n50 <= 20, "50 ms timer fired %d times in 1 s", g.n50);
    /* fixed-rate: tick i never before registration + (i + 1) periods (the registration came after t_start) */
    int early = 0;
    int n = g.n20 < 128 ? g.n20 : 128;
    for (int i = 0; i < n; i++)
        early += g.t20[i] < g.t_start + (i + 1) * 20 * MS;
    for (int i = 0; i < (g.n50 < 64 ? g.n50 : 64); i++)
        early += g.t50[i] < g.t_start + (i + 1) * 50 * MS;
    RS_CHECK_MSG(early == 0, "%d ticks came early", early);
    /* the typical interval is the period (the median: a starved process skips a few ticks, on purpose) */
    double gaps_ms[128];
    for (int i = 1; i < n; i++)
        gaps_ms[i - 1] = (g.t20[i] - g.t20[i - 1]) / 1e6;
    RS_CHECK_NEAR(rs_quantile(gaps_ms, n - 1, 0.5), 20.0, 2.0);
    RS_CHECK(g.n_once == 1);
}

/* ---- fds ---- */

static void on_pipe(rs_service_t *svc, int fd, short revents, void *user)
{
    (void)user;
    RS_CHECK(revents & POLLIN);
    char buf[64];
    ssize_t n = read(fd, buf, sizeof(buf));
    if (n > 0 && g.got_len + (size_t)n < sizeof(g.got)) {
        memcpy(g.got + g.got_len, buf, (size_t)n);
        g.got_len += (size_t)n;
    }
    if (++g.reads == 3)
        rs_service_remove_fd(svc, fd);   /* its own fd, inside its callback */
}

static void on_hup(rs_service_t *svc, int fd, short revents, void *user)
{
    (void)user;
    if (revents & POLLHUP) {
        g.hups++;
        rs_service_remove_fd(svc, fd);
    }
}

static void writer(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)svc;
    (void)now_ns;
    (void)user;
    if (g.writes < 6) {
        RS_CHECK(write(g.pipe_fd[1], "abc", 3) == 3);
        g.writes++;
    }
    if (g.writes == 2 && g.hup_fd[1] >= 0) {
        close(g.hup_fd[1]);
        g.hup_fd[1] = -1;
    }
}

static int fds_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    (void)state;
    (void)err;
    (void)errlen;
    RS_CHECK(pipe(g.pipe_fd) == 0 && pipe(g.hup_fd) == 0);
    RS_CHECK(rs_service_add_fd(svc, g.pipe_fd[0], on_pipe, NULL) == 0);
    RS_CHECK(rs_service_add_fd(svc, g.pipe_fd[0], on_pipe, NULL) == -1);   /* once only */
    RS_CHECK(rs_service_add_fd(svc, -1, on_pipe, NULL) == -1);
    RS_CHECK(rs_service_add_fd(svc, g.hup_fd[0], on_hup, NULL) == 0);
    rs_service_add_timer(svc, 30 * MS, writer, NULL);
    return RS_OPEN_OK;
}

static void fds_close(rs_service_t *svc, void *state)
{
    (void)state;
    rs_service_remove_fd(svc, g.pipe_fd[0]);
    close(g.pipe_fd[0]);
    close(g.pipe_fd[1]);
    close(g.hup_fd[0]);
    g.closes++;
}

static const rs_driver_t fds_driver = {
    .name = "test", .summary = "fds", .default_channel = "TEST",
    .init = t_init, .open = fds_open, .close = fds_close, .fini = t_fini,
};

static void fds_dispatch_reads_and_hangups_to_their_callbacks(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGINT;
    g.stop_after_ns = 400 * MS;
    RS_CHECK(rs_service_main(&fds_driver, 3, (char **)argv_memq) == 0);
    RS_CHECK(g.writes == 6);
    RS_CHECK_MSG(g.reads == 3, "%d reads: a removed fd must not be served again", g.reads);
    RS_CHECK(g.got_len == 9 && memcmp(g.got, "abcabcabc", 9) == 0);
    RS_CHECK(g.hups == 1);
    RS_CHECK(g.closes == 1 && g.fini_after_close == 1);
}

/* ---- HEALTH extras, and the stop signals ---- */

static void extras_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    (void)state;
    rs_service_health_extra(svc, "widgets", 42);
    rs_service_health_extra(svc, "gadget_offset_ns", -7000000000LL);
    rs_service_health_extra(svc, "widgets", 43);   /* the same name again: the last value */
    rs_service_health_extra(svc, "", 1);           /* no name: ignored */
    rs_service_counters(svc)->samples = 5;
    snprintf(status, len, "five widgets");
}

static int ok_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    (void)state;
    (void)err;
    (void)errlen;
    rs_service_set_device(svc, "test:device");
    g.opens++;
    return RS_OPEN_OK;
}

static void count_close(rs_service_t *svc, void *state)
{
    (void)svc;
    (void)state;
    g.closes++;
}

static const rs_driver_t extras_driver = {
    .name = "test", .summary = "health extras", .default_channel = "TEST",
    .init = t_init, .open = ok_open, .close = count_close, .health = extras_health, .fini = t_fini,
};

static void health_extras_appear_by_name_in_health_t(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGTERM;
    g.stop_after_ns = 1300 * MS;   /* one periodic HEALTH at 1 s, then the final one */
    RS_CHECK(rs_service_main(&extras_driver, 3, (char **)argv_memq) == 0);
    RS_CHECK_MSG(g.healths == 2, "%d HEALTH messages", g.healths);
    RS_CHECK(g.nextra == 2);
    RS_CHECK(strcmp(g.extra_names[0], "widgets") == 0 && g.extra_values[0] == 43);
    RS_CHECK(strcmp(g.extra_names[1], "gadget_offset_ns") == 0 && g.extra_values[1] == -7000000000LL);
    RS_CHECK(strcmp(g.status, "five widgets") == 0);
    RS_CHECK(g.last.samples == 5 && g.last.connected == 1 && g.last.reconnects == 0);
    RS_CHECK(g.last.header.seq == 1);
}

static void each_stop_signal_gives_a_final_health_and_exit_0(void)
{
    const int sigs[] = {SIGHUP, SIGTERM, SIGINT};
    for (int i = 0; i < 3; i++) {
        memset(&g, 0, sizeof(g));
        g.stop_sig = sigs[i];
        g.stop_after_ns = 100 * MS;
        int rc = rs_service_main(&extras_driver, 3, (char **)argv_memq);
        RS_CHECK_MSG(rc == 0, "signal %d: exit %d", sigs[i], rc);
        RS_CHECK_MSG(g.healths == 1 && g.healths_after_signal == 1, "signal %d: %d HEALTH, %d after the signal",
                     sigs[i], g.healths, g.healths_after_signal);
        RS_CHECK(g.nextra == 2 && g.extra_values[0] == 43);
        RS_CHECK(g.opens == 1 && g.closes == 1 && g.fini_after_close == 1);
    }
    /* the signals are blocked again outside the service, as before it ran */
    sigset_t now;
    sigprocmask(SIG_BLOCK, NULL, &now);
    RS_CHECK(!sigismember(&now, SIGHUP) && !sigismember(&now, SIGTERM));
}

/* ---- open with back-off; a lost device is closed and reopened ---- */

static void lose_device(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)now_ns;
    (void)user;
    rs_service_device_lost(svc, "test device unplugged");
    rs_service_device_lost(svc, "twice");   /* one loss */
}

static int flaky_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    (void)state;
    if (g.opens < 16)
        g.t_open[g.opens] = rs_time_monotonic_ns();
    g.opens++;
    if (g.fails_left > 0) {
        g.fails_left--;
        snprintf(err, errlen, "test device not there yet");
        return RS_OPEN_RETRY;
    }
    if (!g.lost_at_open) {
        g.lost_at_open = 1;
        g.loss_timer = rs_service_add_timer(svc, 100 * MS, lose_device, NULL);
    }
    return RS_OPEN_OK;
}

static void flaky_close(rs_service_t *svc, void *state)
{
    (void)state;
    g.closes++;
    /* the loss timer was the device's: it goes with it */
    if (g.loss_timer >= 0)
        rs_service_remove_timer(svc, g.loss_timer);
    g.loss_timer = -1;
}

static const rs_driver_t flaky_driver = {
    .name = "test", .summary = "flaky device", .default_channel = "TEST",
    .init = t_init, .open = flaky_open, .close = flaky_close, .fini = t_fini,
};

static void open_retries_with_back_off_and_a_lost_device_reconnects(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGTERM;
    g.fails_left = 2;
    g.loss_timer = -1;
    g.stop_after_ns = 1300 * MS;
    RS_CHECK(rs_service_main(&flaky_driver, 3, (char **)argv_memq) == 0);
    /* fail, 250 ms, fail, 500 ms, open; 100 ms later lost: close, 250 ms, open again */
    RS_CHECK_MSG(g.opens == 4, "%d opens", g.opens);
    double gap1 = (g.t_open[1] - g.t_open[0]) / 1e6, gap2 = (g.t_open[2] - g.t_open[1]) / 1e6;
    RS_CHECK_MSG(gap1 >= 249 && gap1 < 500, "first retry after %.0f ms", gap1);
    RS_CHECK_MSG(gap2 >= 499 && gap2 < 800, "second retry after %.0f ms (back-off doubles)", gap2);
    double gap3 = (g.t_open[3] - g.t_open[2]) / 1e6;
    RS_CHECK_MSG(gap3 >= 349 && gap3 < 700, "reopen %.0f ms after the open (100 ms to the loss + 250 ms)", gap3);
    /* a close after each failed open and after the loss */
    RS_CHECK_MSG(g.closes == 4, "%d closes", g.closes);   /* and the one at teardown */
    RS_CHECK_MSG(g.last.reconnects == 1, "reconnects %lld", (long long)g.last.reconnects);
    RS_CHECK(g.last.connected == 1);
}

static int fatal_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    (void)svc;
    (void)state;
    g.opens++;
    snprintf(err, errlen, "test: bad device spec");
    return RS_OPEN_FATAL;
}

static const rs_driver_t fatal_driver = {
    .name = "test", .summary = "fatal", .default_channel = "TEST",
    .init = t_init, .open = fatal_open, .close = count_close, .fini = t_fini,
};

static void a_fatal_open_at_start_up_exits_1(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_after_ns = 10000 * MS;
    RS_CHECK(rs_service_main(&fatal_driver, 3, (char **)argv_memq) == 1);
    RS_CHECK(g.opens == 1 && g.closes == 1);
}

/* ---- the command line ---- */

static int opt_seen;
static int cli_option(rs_service_t *svc, void *state, const char *name, const char *value)
{
    (void)svc;
    (void)state;
    if (strcmp(name, "widget") == 0 && value && strcmp(value, "7") == 0) {
        opt_seen++;
        return 0;
    }
    if (strcmp(name, "flag") == 0 && !value) {
        opt_seen += 10;
        return 0;
    }
    return -1;
}

static const rs_option_t cli_options[] = {
    {"widget", "N", "a widget count"},
    {"flag", NULL, "a flag"},
    {NULL, NULL, NULL},
};

static void cli_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    (void)state;
    (void)status;
    (void)len;
    RS_CHECK(!rs_service_input_connected(svc));
    RS_CHECK(rs_service_baud(svc) == 4800);
}

static const rs_driver_t cli_driver = {
    .name = "test", .summary = "cli", .default_channel = "TEST", .default_baud = 9600,
    .inputs = RS_INPUT_SERIAL, .port_option = "nmea", .options = cli_options,
    .option = cli_option, .init = t_init, .health = cli_health, .fini = t_fini,
};

static void the_cli_takes_the_drivers_options_and_port_name(void)
{
    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGTERM;
    g.stop_after_ns = 150 * MS;
    const char *ok[] = {"rigsync-test", "--lcm", "memq://", "--nmea", "/nonexistent/tty", "--nmea-baud", "4800",
                        "--widget", "7", "--flag", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 10, (char **)ok) == 0);
    RS_CHECK(opt_seen == 11);
    RS_CHECK(g.healths == 1 && g.last.connected == 0);
    const char *port[] = {"rigsync-test", "--lcm", "memq://", "--port", "/dev/null", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 5, (char **)port) == 2);
    const char *none[] = {"rigsync-test", "--lcm", "memq://", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 3, (char **)none) == 2);
    const char *bad[] = {"rigsync-test", "--nmea", "/dev/null", "--widget", "8", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 5, (char **)bad) == 2);
    const char *baud[] = {"rigsync-test", "--nmea", "/dev/null", "--nmea-baud", "fast", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 5, (char **)baud) == 2);
    const char *ver[] = {"rigsync-test", "--version", NULL};
    RS_CHECK(rs_service_main(&cli_driver, 2, (char **)ver) == 0);
}

/* ---- sd_notify: READY, WATCHDOG at half of WATCHDOG_USEC, STOPPING ---- */

static void watchdog_pets_at_half_the_interval_systemd_gives(void)
{
    char path[64] = "/tmp/rs_notify_XXXXXX";
    RS_CHECK(mkdtemp(path) != NULL);
    char sock_path[100];
    snprintf(sock_path, sizeof(sock_path), "%s/notify", path);
    int s = socket(AF_UNIX, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    snprintf(a.sun_path, sizeof(a.sun_path), "%s", sock_path);
    RS_CHECK(bind(s, (struct sockaddr *)&a, sizeof(a)) == 0);
    setenv("NOTIFY_SOCKET", sock_path, 1);
    setenv("WATCHDOG_USEC", "200000", 1);   /* few messages: a datagram socket queues 10 at most */
    char pid[32];
    snprintf(pid, sizeof(pid), "%ld", (long)getpid());
    setenv("WATCHDOG_PID", pid, 1);

    memset(&g, 0, sizeof(g));
    g.stop_sig = SIGTERM;
    g.stop_after_ns = 520 * MS;
    RS_CHECK(rs_service_main(&extras_driver, 3, (char **)argv_memq) == 0);
    unsetenv("NOTIFY_SOCKET");
    unsetenv("WATCHDOG_USEC");
    unsetenv("WATCHDOG_PID");

    int ready = 0, pets = 0, stopping = 0, order_ok = 1;
    char msg[256];
    ssize_t n;
    while ((n = recv(s, msg, sizeof(msg) - 1, 0)) > 0) {
        msg[n] = 0;
        if (strstr(msg, "READY=1"))
            ready++;
        if (strstr(msg, "WATCHDOG=1")) {
            pets++;
            order_ok &= ready == 1 && !stopping;
        }
        if (strstr(msg, "STOPPING=1"))
            stopping++;
    }
    close(s);
    unlink(sock_path);
    rmdir(path);
    RS_CHECK(ready == 1 && stopping == 1 && order_ok);
    /* 0.52 s at one pet per 100 ms (a late loop skips one; at the full interval there would be 2) */
    RS_CHECK_MSG(pets >= 3 && pets <= 5, "%d watchdog pets", pets);
}

int main(void)
{
    RS_RUN(timers_fire_at_their_period_never_early);
    RS_RUN(fds_dispatch_reads_and_hangups_to_their_callbacks);
    RS_RUN(health_extras_appear_by_name_in_health_t);
    RS_RUN(each_stop_signal_gives_a_final_health_and_exit_0);
    RS_RUN(open_retries_with_back_off_and_a_lost_device_reconnects);
    RS_RUN(a_fatal_open_at_start_up_exits_1);
    RS_RUN(the_cli_takes_the_drivers_options_and_port_name);
    RS_RUN(watchdog_pets_at_half_the_interval_systemd_gives);
    RS_DONE();
}
