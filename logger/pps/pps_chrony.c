/* pps_chrony: SOCK refclock samples over a Unix datagram socket. */
#include "pps_chrony.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

pps_chrony_sample_t pps_chrony_sample(int64_t edge_realtime_ns, int64_t edge_utc_ns)
{
    pps_chrony_sample_t s;
    memset(&s, 0, sizeof(s));
    int64_t sec = edge_realtime_ns / 1000000000LL, ns = edge_realtime_ns % 1000000000LL;
    if (ns < 0) {
        ns += 1000000000LL;
        sec--;
    }
    s.tv.tv_sec = (time_t)sec;
    s.tv.tv_usec = (suseconds_t)(ns / 1000);
    /* against the microsecond-truncated tv, so that no sub-us part is lost */
    int64_t tv_ns = sec * 1000000000LL + (ns / 1000) * 1000;
    s.offset = (double)(edge_utc_ns - tv_ns) * 1e-9;
    s.pulse = 0;
    s.leap = 0;
    s.magic = PPS_CHRONY_MAGIC;
    return s;
}

int pps_chrony_open(pps_chrony_t *c, const char *path, char *err, size_t errlen)
{
    memset(c, 0, sizeof(*c));
    if (strlen(path) >= sizeof(c->path)) {
        snprintf(err, errlen, "chrony socket path '%s' is too long", path);
        c->fd = -1;
        return -1;
    }
    snprintf(c->path, sizeof(c->path), "%s", path);
    c->fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (c->fd < 0) {
        snprintf(err, errlen, "chrony socket: %s", strerror(errno));
        return -1;
    }
    return 0;
}

int pps_chrony_send(pps_chrony_t *c, const pps_chrony_sample_t *s)
{
    struct sockaddr_un a;
    memset(&a, 0, sizeof(a));
    a.sun_family = AF_UNIX;
    memcpy(a.sun_path, c->path, strlen(c->path));
    if (sendto(c->fd, s, sizeof(*s), 0, (struct sockaddr *)&a, sizeof(a)) != (ssize_t)sizeof(*s)) {
        c->failed++;
        return 0;
    }
    c->sent++;
    return 1;
}

void pps_chrony_close(pps_chrony_t *c)
{
    if (c->fd >= 0)
        close(c->fd);
    c->fd = -1;
}
