/* rs_log: one-line log messages on stderr, prefixed with the service name (journald picks them up). */
#ifndef RS_LOG_H
#define RS_LOG_H

#ifdef __cplusplus
extern "C" {
#endif

void rs_log_set_name(const char *name);
void rs_log_info(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
void rs_log_warn(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
void rs_log_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

#ifdef __cplusplus
}
#endif
#endif
