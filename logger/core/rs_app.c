/* rs_app: signals, sd_notify, the watchdog interval and the health tick shared by every service's main loop. */
#include "rs_app.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#ifdef RS_HAVE_SYSTEMD
#include <systemd/sd-daemon.h>
#endif

static volatile sig_atomic_t rs_app_stop = 0;

static void on_signal(int sig)
{
    (void)sig;
    rs_app_stop = 1;
}

void rs_app_handle_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    rs_app_stop = 0;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
}

void rs_app_stop_signals(void *sigset)
{
    sigset_t *set = sigset;
    sigemptyset(set);
    sigaddset(set, SIGINT);
    sigaddset(set, SIGTERM);
    sigaddset(set, SIGHUP);
}

int64_t rs_app_watchdog_ns(void)
{
    const char *usec = getenv("WATCHDOG_USEC");
    const char *pid = getenv("WATCHDOG_PID");
    if (!usec || !*usec)
        return 0;
    if (pid && *pid && strtol(pid, NULL, 10) != (long)getpid())
        return 0;   /* meant for another process (we were started by a child of the unit's main process) */
    char *end;
    long long us = strtoll(usec, &end, 10);
    if (*end || us <= 0)
        return 0;
    return us * 1000LL;
}

int rs_app_stopping(void)
{
    return rs_app_stop != 0;
}

void rs_app_notify(const char *state)
{
#ifdef RS_HAVE_SYSTEMD
    sd_notify(0, state);
#else
    (void)state;
#endif
}

int rs_app_health_due(int64_t *next_ns, int64_t now_ns)
{
    if (now_ns < *next_ns)
        return 0;
    rs_app_notify("WATCHDOG=1");
    *next_ns += 1000000000LL;
    if (*next_ns < now_ns)
        *next_ns = now_ns + 1000000000LL;
    return 1;
}

/*
 * A PM QoS request (Documentation/power/pm_qos_interface.rst): while the file stays open, the kernel keeps
 * every CPU out of idle states whose exit latency exceeds the value written. A sleeping CPU that must be
 * woken for a serial byte costs tens of microseconds (an IPI, and in a VM a trip through the hypervisor);
 * that wake-up lands in every timestamp's transport delay, so the passive sync's lower envelope is only
 * as good as the fastest wake-ups it sees. The price is power: idle CPUs poll instead of sleeping.
 */
static int rs_app_qos_fd = -1;

int rs_app_cpu_latency(const char *path, int32_t max_us, char *err, size_t errlen)
{
    if (!path)
        path = RS_APP_CPU_LATENCY_PATH;
    if (max_us < 0) {
        snprintf(err, errlen, "cpu latency: %d us is negative", (int)max_us);
        return -1;
    }
    int fd = open(path, O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, errlen, "cpu latency: cannot open %s: %s%s", path, strerror(errno),
                 errno == EACCES || errno == EPERM ? " (it needs root, or a udev rule granting the service's group write access)" : "");
        return -1;
    }
    ssize_t n = write(fd, &max_us, sizeof(max_us));
    if (n != (ssize_t)sizeof(max_us)) {
        snprintf(err, errlen, "cpu latency: writing %s: %s", path, n < 0 ? strerror(errno) : "short write");
        close(fd);
        return -1;
    }
    if (rs_app_qos_fd >= 0)
        close(rs_app_qos_fd);     /* the new request replaces the old one */
    rs_app_qos_fd = fd;
    return 0;
}

void rs_app_cpu_latency_release(void)
{
    if (rs_app_qos_fd >= 0)
        close(rs_app_qos_fd);
    rs_app_qos_fd = -1;
}
