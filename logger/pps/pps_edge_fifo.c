/* pps_edge_fifo: the test edge source: a named pipe carrying one CLOCK_MONOTONIC ns stamp per line. */
#include "pps_edge.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

typedef struct fifo_src {
    int fd;
    pps_fifo_lines_t lines;
    char path[4096];
} fifo_src_t;

static int fifo_fd(void *impl) { return ((fifo_src_t *)impl)->fd; }

static void fifo_close(void *impl)
{
    fifo_src_t *f = impl;
    if (f->fd >= 0)
        close(f->fd);
    free(f);
}

int pps_fifo_lines_feed(pps_fifo_lines_t *l, const char *buf, size_t n, int64_t *edge_ns, int max)
{
    int count = 0;
    for (size_t i = 0; i < n; i++) {
        char c = buf[i];
        if (c == '\n') {
            l->line[l->len] = 0;
            char *end;
            errno = 0;
            long long v = strtoll(l->line, &end, 10);
            /* a line that is not a positive ns stamp is ignored (and so is a stamp past max) */
            if (!l->overlong && l->len > 0 && *end == 0 && errno == 0 && v > 0 && count < max)
                edge_ns[count++] = v;
            l->len = 0;
            l->overlong = 0;
        } else if (l->len < sizeof(l->line) - 1) {
            l->line[l->len++] = c;
        } else {
            l->overlong = 1; /* ignored up to its newline */
        }
    }
    return count;
}

static int fifo_read(void *impl, int64_t *edge_ns, int max, char *err, size_t errlen)
{
    fifo_src_t *f = impl;
    char buf[1024];
    ssize_t n = read(f->fd, buf, sizeof(buf));
    if (n < 0) {
        if (errno == EAGAIN || errno == EINTR)
            return 0;
        snprintf(err, errlen, "fifo %s: read: %s", f->path, strerror(errno));
        return -1;
    }
    return pps_fifo_lines_feed(&f->lines, buf, (size_t)n, edge_ns, max);
}

static const pps_edge_ops_t fifo_ops = {fifo_fd, fifo_read, fifo_close};

pps_edge_t *pps_edge_fifo_open(const char *path, char *err, size_t errlen)
{
    if (!*path) {
        snprintf(err, errlen, "fifo: no path given (fifo:PATH)");
        return NULL;
    }
    struct stat st;
    if (stat(path, &st) != 0) {
        if (mkfifo(path, 0660) != 0 && errno != EEXIST) {
            snprintf(err, errlen, "fifo %s: cannot create it: %s", path, strerror(errno));
            return NULL;
        }
    } else if (!S_ISFIFO(st.st_mode)) {
        snprintf(err, errlen, "fifo %s: exists and is not a named pipe", path);
        return NULL;
    }
    fifo_src_t *f = calloc(1, sizeof(*f));
    if (!f) {
        snprintf(err, errlen, "fifo %s: out of memory", path);
        return NULL;
    }
    snprintf(f->path, sizeof(f->path), "%s", path);
    /* read-write: the pipe never reports end-of-file when a writer comes and goes */
    f->fd = open(path, O_RDWR | O_NONBLOCK | O_CLOEXEC);
    if (f->fd < 0) {
        snprintf(err, errlen, "fifo %s: open: %s", path, strerror(errno));
        free(f);
        return NULL;
    }
    char d[160];
    snprintf(d, sizeof(d), "fifo:%s", path);
    return pps_edge_wrap(&fifo_ops, f, d);
}
