/* rs_app: signals, sd_notify and the health tick shared by every service's main loop. */
#include "rs_app.h"

#include <signal.h>
#include <string.h>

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
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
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
