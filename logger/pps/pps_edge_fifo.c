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
    char line[64];
    size_t len;
    int overlong;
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
    int count = 0;
    for (ssize_t i = 0; i < n; i++) {
        char c = buf[i];
        if (c == '\n') {
            f->line[f->len] = 0;
            char *end;
            errno = 0;
            long long v = strtoll(f->line, &end, 10);
            /* a line that is not a positive ns stamp is ignored */
            if (!f->overlong && f->len > 0 && *end == 0 && errno == 0 && v > 0 && count < max)
                edge_ns[count++] = v;
            f->len = 0;
            f->overlong = 0;
        } else if (f->len < sizeof(f->line) - 1) {
            f->line[f->len++] = c;
        } else {
            f->overlong = 1; /* ignored up to its newline */
        }
    }
    return count;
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
