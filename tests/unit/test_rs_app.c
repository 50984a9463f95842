/* Unit tests of the process plumbing: the PM QoS CPU wake-up latency request (through a file seam and, when
   this process may open it, the kernel's /dev/cpu_dma_latency) and the health tick. */
#include "rs_app.h"
#include "rs_test.h"

#include <dirent.h>
#include <fcntl.h>
#include <stdint.h>
#include <string.h>
#include <unistd.h>

/* how many of this process's descriptors point at path */
static int open_count(const char *path)
{
    char want[4096];
    if (!realpath(path, want))
        return -1;
    DIR *d = opendir("/proc/self/fd");
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        char link[300], target[4096];
        snprintf(link, sizeof(link), "/proc/self/fd/%s", e->d_name);
        ssize_t k = readlink(link, target, sizeof(target) - 1);
        if (k > 0) {
            target[k] = 0;
            if (strcmp(target, want) == 0)
                n++;
        }
    }
    closedir(d);
    return n;
}

static int32_t read_i32(const char *path)
{
    int32_t v = -1;
    int fd = open(path, O_RDONLY);
    if (fd >= 0) {
        if (read(fd, &v, sizeof(v)) != (ssize_t)sizeof(v))
            v = -1;
        close(fd);
    }
    return v;
}

static void cpu_latency_writes_the_value_and_holds_the_file(void)
{
    char path[] = "/tmp/rs_app_qos_XXXXXX";
    int fd = mkstemp(path);
    RS_CHECK(fd >= 0);
    close(fd);
    char err[256] = "";
    RS_CHECK(rs_app_cpu_latency(path, 25, err, sizeof(err)) == 0);
    RS_CHECK_MSG(read_i32(path) == 25, "file holds %d", read_i32(path));
    RS_CHECK(open_count(path) == 1);            /* the request lives as long as the descriptor */
    RS_CHECK(rs_app_cpu_latency(path, 0, err, sizeof(err)) == 0);
    RS_CHECK(read_i32(path) == 0);
    RS_CHECK(open_count(path) == 1);            /* a new request replaces the old one, no leak */
    rs_app_cpu_latency_release();
    RS_CHECK(open_count(path) == 0);
    unlink(path);
}

static void cpu_latency_errors_name_the_path(void)
{
    char err[256] = "";
    RS_CHECK(rs_app_cpu_latency("/nonexistent/cpu_dma_latency", 0, err, sizeof(err)) == -1);
    RS_CHECK_MSG(strstr(err, "/nonexistent/cpu_dma_latency") != NULL, "error was: %s", err);
    err[0] = 0;
    RS_CHECK(rs_app_cpu_latency("/dev/null", -5, err, sizeof(err)) == -1);
    RS_CHECK_MSG(strstr(err, "negative") != NULL, "error was: %s", err);
}

static void cpu_latency_reaches_the_kernel(void)
{
    char err[256] = "";
    int32_t before = read_i32(RS_APP_CPU_LATENCY_PATH);
    if (before < 0 || access(RS_APP_CPU_LATENCY_PATH, W_OK) != 0) {
        printf("skip cpu_latency_reaches_the_kernel: %s cannot be opened here (needs root and PM QoS)\n",
               RS_APP_CPU_LATENCY_PATH);
        return;
    }
    RS_CHECK(rs_app_cpu_latency(NULL, 3, err, sizeof(err)) == 0);
    int32_t held = read_i32(RS_APP_CPU_LATENCY_PATH);   /* the effective target: the lowest request */
    RS_CHECK_MSG(held <= 3, "kernel target %d us with our request of 3 us", held);
    rs_app_cpu_latency_release();
    int32_t after = read_i32(RS_APP_CPU_LATENCY_PATH);
    RS_CHECK_MSG(after == before || after < 3, "kernel target %d us after release (was %d)", after, before);
}

static void health_tick_fires_once_a_second_and_restarts_after_a_stall(void)
{
    int64_t next = 1000000000LL;
    RS_CHECK(!rs_app_health_due(&next, 999999999LL));
    RS_CHECK(rs_app_health_due(&next, 1000000000LL));
    RS_CHECK(next == 2000000000LL);
    RS_CHECK(!rs_app_health_due(&next, 1500000000LL));
    RS_CHECK(rs_app_health_due(&next, 9000000000LL));   /* a stall: one tick, then a second from now */
    RS_CHECK(next == 10000000000LL);
    RS_CHECK(!rs_app_health_due(&next, 9500000000LL));
}

int main(void)
{
    RS_RUN(cpu_latency_writes_the_value_and_holds_the_file);
    RS_RUN(cpu_latency_errors_name_the_path);
    RS_RUN(cpu_latency_reaches_the_kernel);
    RS_RUN(health_tick_fires_once_a_second_and_restarts_after_a_stall);
    RS_DONE();
}
