/* Unit tests of the edge sources: the fifo test source, spec dispatch, the PPS API stamp conversion. */
#include "pps_edge.h"
#include "rs_test.h"

#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static void edge_open_names_the_bad_spec(void)
{
    char err[256] = "";
    RS_CHECK(pps_edge_open("serial:/dev/ttyS0", err, sizeof(err)) == NULL);
    RS_CHECK(strstr(err, "serial:/dev/ttyS0") && strstr(err, "unknown kind"));
    RS_CHECK(pps_edge_open("", err, sizeof(err)) == NULL);
    RS_CHECK(pps_edge_open("fifo:", err, sizeof(err)) == NULL && strstr(err, "no path"));
    RS_CHECK(pps_edge_open("pps:/nonexistent/pps9", err, sizeof(err)) == NULL && strstr(err, "/nonexistent/pps9"));
    RS_CHECK(pps_edge_open("fifo:/etc/hostname", err, sizeof(err)) == NULL && strstr(err, "not a named pipe"));
}

static void edge_fifo_delivers_stamps_split_anyhow_and_skips_junk(void)
{
    char path[64];
    snprintf(path, sizeof(path), "/tmp/rs_test_pps_edge_%d.fifo", (int)getpid());
    unlink(path);
    char err[256] = "";
    pps_edge_t *e = pps_edge_open(strcat(strcpy((char[80]){0}, "fifo:"), path), err, sizeof(err));
    RS_CHECK_MSG(e != NULL, "%s", err);
    if (!e)
        return;
    struct stat st;
    RS_CHECK(stat(path, &st) == 0 && S_ISFIFO(st.st_mode)); /* created */
    RS_CHECK(strstr(pps_edge_describe(e), path) != NULL);
    int64_t got[16];
    RS_CHECK(pps_edge_read(e, got, 16, err, sizeof(err)) == 0); /* nothing yet */
    int w = open(path, O_WRONLY | O_NONBLOCK);
    RS_CHECK(w >= 0);
    const char *a = "1000000001\n2000000002\nju", *b = "nk\n-5\n30000000", *c = "03\n";
    RS_CHECK(write(w, a, strlen(a)) == (ssize_t)strlen(a));
    int n = pps_edge_read(e, got, 16, err, sizeof(err));
    RS_CHECK(n == 2 && got[0] == 1000000001LL && got[1] == 2000000002LL);
    RS_CHECK(write(w, b, strlen(b)) == (ssize_t)strlen(b));
    RS_CHECK(pps_edge_read(e, got, 16, err, sizeof(err)) == 0);
    RS_CHECK(write(w, c, strlen(c)) == (ssize_t)strlen(c));
    n = pps_edge_read(e, got, 16, err, sizeof(err));
    RS_CHECK(n == 1 && got[0] == 3000000003LL);
    /* the writer goes away and another comes: no end-of-file for the source */
    close(w);
    RS_CHECK(pps_edge_read(e, got, 16, err, sizeof(err)) == 0);
    w = open(path, O_WRONLY | O_NONBLOCK);
    RS_CHECK(write(w, "4000000004\n", 11) == 11);
    RS_CHECK(pps_edge_read(e, got, 16, err, sizeof(err)) == 1 && got[0] == 4000000004LL);
    close(w);
    pps_edge_close(e);
    unlink(path);
}

static void edge_ppsapi_converts_realtime_stamps_with_the_paired_reading(void)
{
    unsigned long last = 0;
    int have = 0;
    int64_t edge = 0;
    int64_t off = 1797000000LL * 1000000000LL; /* REALTIME - MONOTONIC */
    /* the stamp already there at start-up is old: not an edge */
    RS_CHECK(pps_ppsapi_convert(&last, &have, 7, off + 5000000000LL, off, &edge) == 0);
    /* same sequence again: nothing new */
    RS_CHECK(pps_ppsapi_convert(&last, &have, 7, off + 5000000000LL, off, &edge) == 0);
    RS_CHECK(pps_ppsapi_convert(&last, &have, 8, off + 6000000123LL, off, &edge) == 1);
    RS_CHECK(edge == 6000000123LL);
    /* NTP slewed REALTIME by 40 us meanwhile: the paired reading follows it */
    RS_CHECK(pps_ppsapi_convert(&last, &have, 9, off + 7000040123LL, off + 40000, &edge) == 1);
    RS_CHECK(edge == 7000000123LL);
}

int main(void)
{
    RS_RUN(edge_open_names_the_bad_spec);
    RS_RUN(edge_fifo_delivers_stamps_split_anyhow_and_skips_junk);
    RS_RUN(edge_ppsapi_converts_realtime_stamps_with_the_paired_reading);
    RS_DONE();
}
