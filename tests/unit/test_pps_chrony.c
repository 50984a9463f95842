/* Unit tests of the chrony SOCK refclock feed: sample fields, and datagrams reaching a listening socket. */
#include "pps_chrony.h"
#include "rs_test.h"

#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

static void chrony_sample_carries_whole_offset_and_magic(void)
{
    /* the edge of 2026-12-13 12:34:56 UTC stamped 1.5 ms late by a system clock that is 0.5 s behind... */
    int64_t utc = 1797165296LL * 1000000000LL;
    int64_t real = utc - 500000000LL + 1500123;
    pps_chrony_sample_t s = pps_chrony_sample(real, utc);
    RS_CHECK(s.magic == 0x534f434b && s.pulse == 0 && s.leap == 0);
    RS_CHECK(s.tv.tv_sec == 1797165295 && s.tv.tv_usec == 501500);
    RS_CHECK_NEAR(s.offset, 0.4985, 1e-9);
    RS_CHECK(sizeof(s) == 40); /* the layout chrony reads on 64-bit Linux */
}

static void chrony_datagrams_reach_a_listener_and_absence_is_counted(void)
{
    char path[64];
    snprintf(path, sizeof(path), "/tmp/rs_test_chrony_%d.sock", (int)getpid());
    unlink(path);
    pps_chrony_t c;
    char err[128];
    RS_CHECK(pps_chrony_open(&c, path, err, sizeof(err)) == 0);
    pps_chrony_sample_t s = pps_chrony_sample(1000000000LL * 1797165296LL, 1000000000LL * 1797165296LL + 2000);
    RS_CHECK(pps_chrony_send(&c, &s) == 0 && c.failed == 1); /* chrony not there */
    int l = socket(AF_UNIX, SOCK_DGRAM, 0);
    struct sockaddr_un a;
    memset(&a, 0, sizeof(a));
    a.sun_family = AF_UNIX;
    strcpy(a.sun_path, path);
    RS_CHECK(bind(l, (struct sockaddr *)&a, sizeof(a)) == 0);
    RS_CHECK(pps_chrony_send(&c, &s) == 1 && c.sent == 1);
    pps_chrony_sample_t got;
    RS_CHECK(recv(l, &got, sizeof(got), 0) == (ssize_t)sizeof(got));
    RS_CHECK(got.magic == s.magic && got.tv.tv_sec == s.tv.tv_sec && got.offset == s.offset);
    close(l);
    unlink(path);
    pps_chrony_close(&c);
}

int main(void)
{
    RS_RUN(chrony_sample_carries_whole_offset_and_magic);
    RS_RUN(chrony_datagrams_reach_a_listener_and_absence_is_counted);
    RS_DONE();
}
