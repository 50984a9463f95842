/* test_rs_lcm_guard: the C services' PPS decoding refuses every malformed pps_t (issue 14: LCM's C decoder
 * allocated a string's declared length, up to 2 GB, and leaked it when the bytes were not there; found by
 * fuzz_c_subscribers) and decodes every good one as LCM does. */
#include "rs_lcm_guard.h"
#include "rs_test.h"

#include <stdint.h>
#include <string.h>

static int encode(const char *source, unsigned char *buf, int cap)
{
    rigsync_pps_t m;
    memset(&m, 0, sizeof(m));
    m.header.t_ns = 123456789;
    m.header.seq = 7;
    m.edge_host_ns = 5000000000LL;
    m.gps_s = 1400000000;
    m.leap_s = 18;
    m.source = (char *)source;
    int n = rigsync_pps_t_encoded_size(&m);
    RS_CHECK(n <= cap && rigsync_pps_t_encode(buf, 0, cap, &m) == n);
    return n;
}

static void good_messages_decode_as_lcm_does(void)
{
    unsigned char buf[512];
    for (const char **s = (const char *[]){"", "fifo:/tmp/x", "gpiod:gpiochip0:17:falling", NULL}; *s; s++) {
        int n = encode(*s, buf, sizeof(buf));
        rigsync_pps_t p;
        RS_CHECK(rs_pps_decode_guarded(buf, n, &p) == 0);
        RS_CHECK(strcmp(p.source, *s) == 0 && p.gps_s == 1400000000 && p.edge_host_ns == 5000000000LL &&
                 p.header.seq == 7 && p.leap_s == 18);
        rigsync_pps_t_decode_cleanup(&p);
    }
}

static void malformed_messages_are_refused(void)
{
    unsigned char buf[512];
    const int n = encode("pps:/dev/pps0", buf, sizeof(buf));
    rigsync_pps_t p;
    for (int k = 0; k < n; k++)
        RS_CHECK_MSG(rs_pps_decode_guarded(buf, k, &p) == -1, "truncated to %d of %d bytes", k, n);
    const int at = n - 14 - 4; /* the string's length word: "pps:/dev/pps0" + NUL = 14 bytes */
    const int32_t lens[] = {0x7fffffff, 0, -1, 15, 13};
    for (size_t i = 0; i < sizeof(lens) / sizeof(lens[0]); i++) {
        unsigned char b[512];
        memcpy(b, buf, (size_t)n);
        b[at] = (unsigned char)(lens[i] >> 24);
        b[at + 1] = (unsigned char)(lens[i] >> 16);
        b[at + 2] = (unsigned char)(lens[i] >> 8);
        b[at + 3] = (unsigned char)lens[i];
        RS_CHECK_MSG(rs_pps_decode_guarded(b, n, &p) == -1, "string length %d", (int)lens[i]);
    }
    unsigned char b[512];
    memcpy(b, buf, (size_t)n);
    b[n - 1] = 'x'; /* no terminating NUL */
    RS_CHECK(rs_pps_decode_guarded(b, n, &p) == -1);
    memcpy(b, buf, (size_t)n);
    b[n - 5] = 0; /* a NUL inside the string: LCM's encoder would have cut it there */
    RS_CHECK(rs_pps_decode_guarded(b, n, &p) == -1);
    memcpy(b, buf, (size_t)n);
    b[0] ^= 1; /* another type's fingerprint */
    RS_CHECK(rs_pps_decode_guarded(b, n, &p) == -1);
    RS_CHECK(rs_pps_decode_guarded(NULL, 0, &p) == -1);
}

int main(void)
{
    RS_RUN(good_messages_decode_as_lcm_does);
    RS_RUN(malformed_messages_are_refused);
    RS_DONE();
}
