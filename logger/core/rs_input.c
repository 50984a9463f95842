/* rs_input: serial (libserialport), UDP and TCP byte sources behind one read call. */
#include "rs_input.h"
#include "rs_serial.h"
#include "rs_service.h"
#include "rs_time.h"

#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

/* longest a TCP connect may hold the service's loop: a server that drops our SYN is a failed open, retried later */
#define RS_INPUT_CONNECT_TIMEOUT_MS 300

struct rs_input {
    int kind;
    rs_serial_t *serial;
    int fd;
};

int rs_input_split_host_port(const char *s, char *host, size_t hostlen, char *port, size_t portlen)
{
    const char *colon = strrchr(s, ':');
    if (!colon) {
        snprintf(host, hostlen, "%s", "");
        snprintf(port, portlen, "%s", s);
    } else {
        size_t n = (size_t)(colon - s);
        if (n >= hostlen)
            return -1;
        memcpy(host, s, n);
        host[n] = 0;
        snprintf(port, portlen, "%s", colon + 1);
    }
    char *end;
    long p = strtol(port, &end, 10);
    return (*port && !*end && p > 0 && p < 65536) ? 0 : -1;
}

/* finishes a non-blocking connect: 0 when connected, -1 with errno (ETIMEDOUT after timeout_ms) */
static int connect_wait(int fd, int timeout_ms)
{
    int64_t deadline_ns = rs_time_monotonic_ns() + (int64_t)timeout_ms * 1000000;
    for (;;) {
        int64_t left_ms = (deadline_ns - rs_time_monotonic_ns()) / 1000000;
        if (left_ms <= 0) {
            errno = ETIMEDOUT;
            return -1;
        }
        struct pollfd pfd = {.fd = fd, .events = POLLOUT};
        int n = poll(&pfd, 1, (int)left_ms);
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0)
            return -1;
        if (n == 0) {
            errno = ETIMEDOUT;
            return -1;
        }
        int so_err = 0;
        socklen_t so_len = sizeof(so_err);
        if (getsockopt(fd, SOL_SOCKET, SO_ERROR, &so_err, &so_len) != 0)
            return -1;
        if (so_err != 0) {
            errno = so_err;
            return -1;
        }
        return 0;
    }
}

static int open_socket(const rs_input_spec_t *spec, char *err, size_t errlen)
{
    char host[256], port[16];
    if (rs_input_split_host_port(spec->path, host, sizeof(host), port, sizeof(port)) != 0) {
        snprintf(err, errlen, "'%s' is not [HOST:]PORT", spec->path);
        return -1;
    }
    int udp = spec->kind == RS_INPUT_UDP;
    struct addrinfo hints, *res = NULL;
    memset(&hints, 0, sizeof(hints));
    hints.ai_family = AF_INET;
    hints.ai_socktype = udp ? SOCK_DGRAM : SOCK_STREAM;
    hints.ai_flags = udp ? AI_PASSIVE : 0;
    int gai = getaddrinfo(host[0] ? host : (udp ? NULL : "127.0.0.1"), port, &hints, &res);
    if (gai != 0) {
        snprintf(err, errlen, "%s: %s", spec->path, gai_strerror(gai));
        return -1;
    }
    int fd = socket(res->ai_family, res->ai_socktype, res->ai_protocol);
    if (fd < 0) {
        snprintf(err, errlen, "socket: %s", strerror(errno));
        freeaddrinfo(res);
        return -1;
    }
    int one = 1;
    setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    int r = udp ? bind(fd, res->ai_addr, res->ai_addrlen) : connect(fd, res->ai_addr, res->ai_addrlen);
    freeaddrinfo(res);
    if (r != 0 && !udp && errno == EINPROGRESS) {
        r = connect_wait(fd, RS_INPUT_CONNECT_TIMEOUT_MS);
        if (r != 0 && errno == ETIMEDOUT) {
            snprintf(err, errlen, "cannot connect to TCP %s: no answer within %d ms", spec->path,
                     RS_INPUT_CONNECT_TIMEOUT_MS);
            close(fd);
            return -1;
        }
    }
    if (r != 0) {
        snprintf(err, errlen, "%s %s: %s", udp ? "cannot bind UDP" : "cannot connect to TCP", spec->path, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

rs_input_t *rs_input_open(const rs_input_spec_t *spec, char *err, size_t errlen)
{
    rs_input_t *in = calloc(1, sizeof(*in));
    if (!in) {
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    in->kind = spec->kind;
    in->fd = -1;
    if (spec->kind == RS_INPUT_SERIAL) {
        in->serial = rs_serial_open(spec->path, spec->baud, err, errlen);
        if (!in->serial) {
            free(in);
            return NULL;
        }
        in->fd = rs_serial_fd(in->serial);
    } else {
        in->fd = open_socket(spec, err, errlen);
        if (in->fd < 0) {
            free(in);
            return NULL;
        }
    }
    return in;
}

void rs_input_close(rs_input_t *in)
{
    if (!in)
        return;
    if (in->serial)
        rs_serial_close(in->serial);
    else if (in->fd >= 0)
        close(in->fd);
    free(in);
}

int rs_input_fd(const rs_input_t *in)
{
    return in->fd;
}

ssize_t rs_input_read(rs_input_t *in, uint8_t *buf, size_t len, int64_t *t_host_ns)
{
    if (in->serial)
        return rs_serial_read(in->serial, buf, len, t_host_ns);
    ssize_t n = recv(in->fd, buf, len, 0);
    *t_host_ns = rs_time_monotonic_ns();
    if (n > 0)
        return n;
    if (n < 0 && (errno == EAGAIN || errno == EINTR))
        return 0;
    if (n == 0 && in->kind == RS_INPUT_UDP)
        return 0;   /* an empty datagram */
    return -1;
}

const char *rs_input_describe(const rs_input_spec_t *spec)
{
    static char text[512];
    if (spec->kind == RS_INPUT_SERIAL)
        snprintf(text, sizeof(text), "serial %s at %d baud", spec->path ? spec->path : "?", spec->baud);
    else
        snprintf(text, sizeof(text), "%s %s", spec->kind == RS_INPUT_UDP ? "udp" : "tcp", spec->path ? spec->path : "?");
    return text;
}
