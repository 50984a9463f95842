/* pps_edge_ppsapi: the Linux PPS API (RFC 2783, timepps.h from pps-tools); REALTIME stamps made MONOTONIC. */
#define _GNU_SOURCE
#include "pps_edge.h"
#include "rs_time.h"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/timepps.h>
#include <unistd.h>

int pps_ppsapi_convert(unsigned long *last_seq, int *have_seq, unsigned long seq, int64_t real_ns,
                       int64_t realtime_minus_monotonic_ns, int64_t *edge_ns)
{
    if (*have_seq && seq == *last_seq)
        return 0;
    int first = !*have_seq;
    *last_seq = seq;
    *have_seq = 1;
    /* the stamp found at start-up belongs to an edge from before we looked */
    if (first)
        return 0;
    *edge_ns = real_ns - realtime_minus_monotonic_ns;
    return 1;
}

/*
 * The PPS device has no useful poll(), so a thread waits in time_pps_fetch
 * (1 s timeout) and writes each converted stamp into a pipe the main loop polls.
 */
typedef struct ppsapi_src {
    int dev_fd;
    pps_handle_t handle;
    int pipe_r, pipe_w;
    pthread_t thread;
    volatile int stop;
    volatile int failed;
    char path[256];
} ppsapi_src_t;

static void *fetch_loop(void *arg)
{
    ppsapi_src_t *s = arg;
    unsigned long last = 0;
    int have = 0;
    while (!s->stop) {
        pps_info_t info;
        struct timespec timeout = {1, 0};
        memset(&info, 0, sizeof(info));
        if (time_pps_fetch(s->handle, PPS_TSFMT_TSPEC, &info, &timeout) != 0) {
            if (errno == ETIMEDOUT || errno == EINTR)
                continue;
            s->failed = errno ? errno : EIO;
            close(s->pipe_w); /* the main loop sees end-of-file */
            s->pipe_w = -1;
            return NULL;
        }
        /* REALTIME - MONOTONIC right after the fetch: the kernel stamp is milliseconds old at most */
        int64_t off = rs_time_realtime_minus_monotonic_ns();
        int64_t real_ns = (int64_t)info.assert_timestamp.tv_sec * 1000000000LL + info.assert_timestamp.tv_nsec;
        int64_t edge;
        if (pps_ppsapi_convert(&last, &have, info.assert_sequence, real_ns, off, &edge))
            if (write(s->pipe_w, &edge, sizeof(edge)) != (ssize_t)sizeof(edge))
                continue;
    }
    return NULL;
}

static int pa_fd(void *impl) { return ((ppsapi_src_t *)impl)->pipe_r; }

static int pa_read(void *impl, int64_t *edge_ns, int max, char *err, size_t errlen)
{
    ppsapi_src_t *s = impl;
    int count = 0;
    while (count < max) {
        int64_t v;
        ssize_t n = read(s->pipe_r, &v, sizeof(v));
        if (n == (ssize_t)sizeof(v)) {
            edge_ns[count++] = v;
            continue;
        }
        if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) {
            snprintf(err, errlen, "pps:%s: time_pps_fetch failed: %s", s->path, strerror(s->failed ? s->failed : EIO));
            return count ? count : -1;
        }
        break;
    }
    return count;
}

static void pa_close(void *impl)
{
    ppsapi_src_t *s = impl;
    s->stop = 1;
    pthread_join(s->thread, NULL);
    time_pps_destroy(s->handle);
    close(s->dev_fd);
    close(s->pipe_r);
    if (s->pipe_w >= 0)
        close(s->pipe_w);
    free(s);
}

static const pps_edge_ops_t pa_ops = {pa_fd, pa_read, pa_close};

pps_edge_t *pps_edge_ppsapi_open(const char *path, char *err, size_t errlen)
{
    ppsapi_src_t *s = calloc(1, sizeof(*s));
    if (!s) {
        snprintf(err, errlen, "pps:%s: out of memory", path);
        return NULL;
    }
    snprintf(s->path, sizeof(s->path), "%s", path);
    s->dev_fd = open(path, O_RDWR | O_CLOEXEC);
    if (s->dev_fd < 0) {
        snprintf(err, errlen, "pps:%s: open: %s", path, strerror(errno));
        free(s);
        return NULL;
    }
    int mode = 0;
    if (time_pps_create(s->dev_fd, &s->handle) != 0 || time_pps_getcap(s->handle, &mode) != 0) {
        snprintf(err, errlen, "pps:%s: not a PPS device (time_pps_create: %s)", path, strerror(errno));
        close(s->dev_fd);
        free(s);
        return NULL;
    }
    if (!(mode & PPS_CAPTUREASSERT) || !(mode & PPS_TSFMT_TSPEC)) {
        snprintf(err, errlen, "pps:%s: the device cannot capture assert edges as timespecs", path);
        time_pps_destroy(s->handle);
        close(s->dev_fd);
        free(s);
        return NULL;
    }
    pps_params_t params;
    memset(&params, 0, sizeof(params));
    time_pps_getparams(s->handle, &params);
    params.mode |= PPS_CAPTUREASSERT | PPS_TSFMT_TSPEC;
    if (time_pps_setparams(s->handle, &params) != 0) {
        snprintf(err, errlen, "pps:%s: time_pps_setparams: %s (need write access to the device)", path, strerror(errno));
        time_pps_destroy(s->handle);
        close(s->dev_fd);
        free(s);
        return NULL;
    }
    int p[2];
    if (pipe2(p, O_CLOEXEC | O_NONBLOCK) != 0) {
        snprintf(err, errlen, "pps:%s: pipe: %s", path, strerror(errno));
        time_pps_destroy(s->handle);
        close(s->dev_fd);
        free(s);
        return NULL;
    }
    s->pipe_r = p[0];
    s->pipe_w = p[1];
    if (pthread_create(&s->thread, NULL, fetch_loop, s) != 0) {
        snprintf(err, errlen, "pps:%s: cannot start the fetch thread", path);
        close(p[0]);
        close(p[1]);
        time_pps_destroy(s->handle);
        close(s->dev_fd);
        free(s);
        return NULL;
    }
    char d[300];
    snprintf(d, sizeof(d), "pps:%s (CLOCK_REALTIME stamps converted to CLOCK_MONOTONIC)", path);
    return pps_edge_wrap(&pa_ops, s, d);
}
