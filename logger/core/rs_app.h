/* rs_app: process plumbing every service shares: stop on SIGINT/SIGTERM, systemd notifications, the 1 Hz tick. */
#ifndef RS_APP_H
#define RS_APP_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* SIGINT and SIGTERM ask the service to stop (rs_app_stopping), SIGPIPE is ignored */
void rs_app_handle_signals(void);
int  rs_app_stopping(void);

/* sd_notify("READY=1"), "WATCHDOG=1", "STOPPING=1"...: a no-op outside systemd */
void rs_app_notify(const char *state);

/*
 * The health tick: returns 1 (and pets the systemd watchdog) once *next_ns has passed, moving it on by
 * a second; after a stall it restarts from now rather than firing a burst.
 */
int rs_app_health_due(int64_t *next_ns, int64_t now_ns);

#ifdef __cplusplus
}
#endif
#endif
