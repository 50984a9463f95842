/* rs_app: process plumbing every service shares: stop on SIGINT/SIGTERM/SIGHUP, systemd notifications, the 1 Hz tick. */
#ifndef RS_APP_H
#define RS_APP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* SIGINT, SIGTERM and SIGHUP ask the service to stop (rs_app_stopping; the call clears an earlier request),
   SIGPIPE is ignored. SIGHUP is a stop, not a reload: the configuration lives on the command line. */
void rs_app_handle_signals(void);
int  rs_app_stopping(void);
/* the signals rs_app_handle_signals catches, as a set (to block them around a ppoll) */
void rs_app_stop_signals(void *sigset);

/* systemd's watchdog interval for this process (WATCHDOG_USEC, when WATCHDOG_PID is unset or ours), ns; 0: none */
int64_t rs_app_watchdog_ns(void);

/* sd_notify("READY=1"), "WATCHDOG=1", "STOPPING=1"...: a no-op outside systemd */
void rs_app_notify(const char *state);

/*
 * The health tick: returns 1 (and pets the systemd watchdog) once *next_ns has passed, moving it on by
 * a second; after a stall it restarts from now rather than firing a burst.
 */
int rs_app_health_due(int64_t *next_ns, int64_t now_ns);

/*
 * Low-latency wake-ups: asks the kernel (PM QoS, /dev/cpu_dma_latency) to keep CPU idle-exit latency at or
 * below max_us for as long as the process runs (0: idle CPUs poll). The serial services take it as
 * --cpu-latency-us. path NULL means the real device; tests pass a file. Returns 0, or -1 with err filled.
 */
#define RS_APP_CPU_LATENCY_PATH "/dev/cpu_dma_latency"
int  rs_app_cpu_latency(const char *path, int32_t max_us, char *err, size_t errlen);
void rs_app_cpu_latency_release(void);

#ifdef __cplusplus
}
#endif
#endif
