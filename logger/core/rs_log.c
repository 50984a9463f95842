/* rs_log: stderr logging with syslog-style priority prefixes that journald understands. */
#include "rs_log.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

static const char *rs_log_name = "rigsync";

void rs_log_set_name(const char *name)
{
    rs_log_name = name;
}

static void rs_log_v(const char *prio, const char *level, const char *fmt, va_list ap)
{
    /* under systemd the <N> prefix sets the journal priority; on a terminal it is noise */
    const char *p = getenv("JOURNAL_STREAM") ? prio : "";
    fprintf(stderr, "%s%s: %s", p, rs_log_name, level);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    fflush(stderr);
}

void rs_log_info(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    rs_log_v("<6>", "", fmt, ap);
    va_end(ap);
}

void rs_log_warn(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    rs_log_v("<4>", "warning: ", fmt, ap);
    va_end(ap);
}

void rs_log_error(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    rs_log_v("<3>", "error: ", fmt, ap);
    va_end(ap);
}
