/* Unit tests of the NMEA time-sentence parser: ZDA/RMC from several talkers, checksums, splits, junk. */
#include "pps_leap.h"
#include "pps_nmea.h"
#include "rs_test.h"

#include <stdio.h>
#include <string.h>

/* appends "*HH\r\n" to a sentence body "$..." */
static void with_checksum(char *out, size_t n, const char *body)
{
    uint8_t x = 0;
    for (const char *p = body + 1; *p; p++)
        x ^= (uint8_t)*p;
    snprintf(out, n, "%s*%02X\r\n", body, x);
}

typedef struct sink {
    pps_nmea_time_t t[64];
    int n;
} sink_t;

static void on_time(void *user, const pps_nmea_time_t *t)
{
    sink_t *s = user;
    if (s->n < 64)
        s->t[s->n++] = *t;
}

static void nmea_days_from_civil_matches_known_dates(void)
{
    RS_CHECK(pps_days_from_civil(1970, 1, 1) == 0);
    RS_CHECK(pps_days_from_civil(1980, 1, 6) * 86400 == PPS_GPS_EPOCH_UNIX_S);
    RS_CHECK(pps_days_from_civil(2000, 3, 1) == 11017);
    RS_CHECK(pps_days_from_civil(2024, 2, 29) == 19782);
    /* 2026-12-13 12:34:56 UTC is 1797165296 */
    RS_CHECK(pps_days_from_civil(2026, 12, 13) * 86400 + 12 * 3600 + 34 * 60 + 56 == 1797165296LL);
    RS_CHECK(pps_gps_from_utc_s(1797165296LL, 18) == 1797165296LL - 315964800LL + 18);
}

static void nmea_parses_zda_from_several_talkers(void)
{
    const char *talkers[] = {"GP", "GN", "GL", "GA", "BD", "GB"};
    for (int i = 0; i < 6; i++) {
        char body[96], s[128];
        snprintf(body, sizeof(body), "$%sZDA,123456.00,13,12,2026,00,00", talkers[i]);
        with_checksum(s, sizeof(s), body);
        pps_nmea_time_t t;
        RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 1);
        RS_CHECK(t.utc_s == 1797165296LL && t.frac_ns == 0 && t.valid);
        RS_CHECK(strcmp(t.talker, talkers[i]) == 0 && strcmp(t.kind, "ZDA") == 0);
    }
    /* a real u-blox ZDA with its own checksum */
    pps_nmea_time_t t;
    const char *ub = "$GPZDA,082710.00,16,09,2002,00,00*64";
    RS_CHECK(pps_nmea_parse(ub, strlen(ub), &t) == 1);
    RS_CHECK(t.utc_s == pps_days_from_civil(2002, 9, 16) * 86400 + 8 * 3600 + 27 * 60 + 10);
}

static void nmea_parses_rmc_with_status_and_two_digit_year(void)
{
    pps_nmea_time_t t;
    /* the NMEA reference RMC, checksum as published */
    const char *ref = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A";
    RS_CHECK(pps_nmea_parse(ref, strlen(ref), &t) == 1);
    RS_CHECK(t.valid && t.utc_s == pps_days_from_civil(1994, 3, 23) * 86400 + 12 * 3600 + 35 * 60 + 19);
    char s[160];
    with_checksum(s, sizeof(s), "$GNRMC,235959.50,V,,,,,,,311226,,,N,V");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 1);
    RS_CHECK(!t.valid && t.frac_ns == 500000000 && strcmp(t.talker, "GN") == 0 && strcmp(t.kind, "RMC") == 0);
    RS_CHECK(t.utc_s == pps_days_from_civil(2026, 12, 31) * 86400 + 86399);
    with_checksum(s, sizeof(s), "$GLRMC,000000.000,A,5130.0,N,00007.0,W,0.0,0.0,010126,,,A");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 1 && t.utc_s == pps_days_from_civil(2026, 1, 1) * 86400);
}

static void nmea_rejects_bad_and_missing_checksums(void)
{
    pps_nmea_time_t t;
    const char *bad = "$GPZDA,082710.00,16,09,2002,00,00*65";
    RS_CHECK(pps_nmea_parse(bad, strlen(bad), &t) == -1);
    const char *none = "$GPZDA,082710.00,16,09,2002,00,00";
    RS_CHECK(pps_nmea_parse(none, strlen(none), &t) == -1);
    const char *junk = "$GPZDA,082710.00,16,09,2002,00,00*6G";
    RS_CHECK(pps_nmea_parse(junk, strlen(junk), &t) == -1);
    char lower[128];
    with_checksum(lower, sizeof(lower), "$GPZDA,082710.00,16,09,2002,00,00");
    for (char *q = lower; *q; q++)
        if (q > strchr(lower, '*') && *q >= 'A' && *q <= 'F')
            *q = (char)(*q - 'A' + 'a');
    RS_CHECK(pps_nmea_parse(lower, strlen(lower) - 2, &t) == 1);
    /* a flipped digit in the time with the old checksum */
    const char *flip = "$GPZDA,082711.00,16,09,2002,00,00*64";
    RS_CHECK(pps_nmea_parse(flip, strlen(flip), &t) == -1);
}

static void nmea_rejects_malformed_fields_and_ignores_other_sentences(void)
{
    const char *bodies[] = {
        "$GPZDA,256000.00,16,09,2002,00,00", /* hour 25 */
        "$GPZDA,082710.00,32,09,2002,00,00", /* day 32 */
        "$GPZDA,082710.00,16,13,2002,00,00", /* month 13 */
        "$GPZDA,0827,16,09,2002,00,00",      /* short time */
        "$GPZDA,082710.0x,16,09,2002,00,00", /* junk fraction */
        "$GPZDA,,,,,,",                       /* empty (no time yet) */
        "$GPRMC,123519,X,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W", /* status X */
        "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,2303,003.1,W",   /* short date */
        "$GP,ZDA",
    };
    for (size_t i = 0; i < sizeof(bodies) / sizeof(bodies[0]); i++) {
        char s[160];
        pps_nmea_time_t t;
        with_checksum(s, sizeof(s), bodies[i]);
        RS_CHECK_MSG(pps_nmea_parse(s, strlen(s) - 2, &t) == -2, "%s", bodies[i]);
    }
    char s[160];
    pps_nmea_time_t t;
    with_checksum(s, sizeof(s), "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 0);
    with_checksum(s, sizeof(s),
                  "$PUBX,00,073731.00,4717.113,N,00833.915,E,546.589,G3,2.1,2.0,0.0,77.52,0.0,,0.9,1.0,0.8,5,0,0");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 0);
}

static void nmea_pubx04_gives_time_and_gps_minus_utc_unless_it_is_the_firmware_default(void)
{
    char s[160];
    pps_nmea_time_t t;
    with_checksum(s, sizeof(s), "$PUBX,04,073731.00,091202,113851.00,1196,15D,1930035,-2660.664,43,");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 1);
    RS_CHECK(strcmp(t.kind, "P04") == 0 && t.valid && t.gps_utc_s == 15 && !t.gps_utc_known);
    RS_CHECK(t.utc_s == pps_days_from_civil(2002, 12, 9) * 86400 + 7 * 3600 + 37 * 60 + 31);
    with_checksum(s, sizeof(s), "$PUBX,04,235960.00,311216,604799.00,1929,17,1930035,-2660.664,43,");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == 1);
    RS_CHECK(t.gps_utc_s == 17 && t.gps_utc_known && t.leap_second);
    RS_CHECK(t.utc_s == pps_days_from_civil(2017, 1, 1) * 86400);
    with_checksum(s, sizeof(s), "$PUBX,04,073731.00,091202,113851.00,1196,1X,1930035,-2660.664,43,");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == -2);
    with_checksum(s, sizeof(s), "$PUBX,04,073731.00,0912,113851.00,1196,18,1930035,-2660.664,43,");
    RS_CHECK(pps_nmea_parse(s, strlen(s) - 2, &t) == -2);
}

static void leap_file_gives_gps_minus_utc_at_each_utc_second(void)
{
    const char *text = "# a leap-second list\n#$\t3960835200\n#@\t3991593600\n"
                       "2272060800\t10\t# 1 Jan 1972\n3644697600\t36\t# 1 Jul 2015\n"
                       "3692217600\t37\t# 1 Jan 2017\n";
    pps_leap_t l;
    char err[256];
    RS_CHECK(pps_leap_parse(&l, text, "list", err, sizeof(err)) == 0);
    RS_CHECK(l.n == 3 && l.expires_utc_s == 3991593600LL - PPS_NTP_MINUS_UNIX_S);
    int64_t jan2017 = pps_days_from_civil(2017, 1, 1) * 86400;
    RS_CHECK(pps_leap_gps_utc(&l, jan2017 - 1) == 17);
    RS_CHECK(pps_leap_gps_utc(&l, jan2017) == 18);
    RS_CHECK(pps_leap_gps_utc(&l, 0) == -1);
    RS_CHECK(pps_leap_parse(&l, "3692217600 x\n", "bad.list", err, sizeof(err)) == -1);
    RS_CHECK_MSG(strstr(err, "bad.list:1") != NULL, "%s", err);
    RS_CHECK(pps_leap_parse(&l, "# nothing\n", "empty.list", err, sizeof(err)) == -1);
    RS_CHECK(pps_leap_parse(&l, "3692217600 37\n3644697600 36\n", "order.list", err, sizeof(err)) == -1);
    RS_CHECK(pps_leap_load(&l, "/nonexistent/leap.list", err, sizeof(err)) == -1 && strstr(err, "/nonexistent"));
}

static void nmea_stream_handles_sentences_split_at_every_byte(void)
{
    char a[128], b[128], stream[512];
    with_checksum(a, sizeof(a), "$GNZDA,101010.00,13,12,2026,00,00");
    with_checksum(b, sizeof(b), "$GPRMC,101011.00,A,5130.0,N,00007.0,W,0.0,0.0,131226,,,A");
    snprintf(stream, sizeof(stream), "%s$GPGSV,1,1,00*79\r\n%s", a, b);
    size_t n = strlen(stream);
    for (size_t cut1 = 0; cut1 <= n; cut1++) {
        size_t cut2 = cut1 + (n - cut1) / 2;
        pps_nmea_t p;
        sink_t s = {.n = 0};
        pps_nmea_init(&p);
        pps_nmea_push(&p, (const uint8_t *)stream, cut1, on_time, &s);
        pps_nmea_push(&p, (const uint8_t *)stream + cut1, cut2 - cut1, on_time, &s);
        pps_nmea_push(&p, (const uint8_t *)stream + cut2, n - cut2, on_time, &s);
        RS_CHECK(s.n == 2 && p.checksum_errors == 0 && p.malformed == 0 && p.sentences == 3);
        if (s.n == 2)
            RS_CHECK(s.t[1].utc_s == s.t[0].utc_s + 1);
    }
    /* byte by byte, LF-only line ends */
    pps_nmea_t p;
    sink_t s = {.n = 0};
    pps_nmea_init(&p);
    for (size_t i = 0; i < strlen(a); i++)
        if (a[i] != '\r')
            pps_nmea_push(&p, (const uint8_t *)a + i, 1, on_time, &s);
    RS_CHECK(s.n == 1);
}

static void nmea_stream_recovers_from_junk_truncation_and_overlong_lines(void)
{
    char a[128], stream[1024];
    with_checksum(a, sizeof(a), "$GPZDA,101010.00,13,12,2026,00,00");
    char longline[300];
    memset(longline, 'A', sizeof(longline));
    longline[0] = '$';
    longline[sizeof(longline) - 1] = 0;
    /* junk, a sentence cut by another '$', a bad checksum, binary bytes, an overlong line, then a good one */
    size_t n = 0;
    memcpy(stream, "\xff\x00junk", 6);
    n = 6;
    n += (size_t)snprintf(stream + n, sizeof(stream) - n, "$GPZDA,1010$GPZDA,101010.00,13,12,2026,00,00*00\r\n\x01\xb5\x62%s\r\n%s",
                          longline, a);
    pps_nmea_t p;
    sink_t s = {.n = 0};
    pps_nmea_init(&p);
    pps_nmea_push(&p, (const uint8_t *)stream, n, on_time, &s);
    RS_CHECK(s.n == 1 && p.checksum_errors == 1 && p.malformed >= 2);
    /* random bytes never crash and never deliver a time */
    rs_rng_seed(5);
    uint8_t rnd[4096];
    for (size_t i = 0; i < sizeof(rnd); i++)
        rnd[i] = (uint8_t)(rs_rng_uniform() * 256);
    sink_t s2 = {.n = 0};
    pps_nmea_push(&p, rnd, sizeof(rnd), on_time, &s2);
    RS_CHECK(s2.n == 0);
}

int main(void)
{
    RS_RUN(nmea_pubx04_gives_time_and_gps_minus_utc_unless_it_is_the_firmware_default);
    RS_RUN(leap_file_gives_gps_minus_utc_at_each_utc_second);
    RS_RUN(nmea_days_from_civil_matches_known_dates);
    RS_RUN(nmea_parses_zda_from_several_talkers);
    RS_RUN(nmea_parses_rmc_with_status_and_two_digit_year);
    RS_RUN(nmea_rejects_bad_and_missing_checksums);
    RS_RUN(nmea_rejects_malformed_fields_and_ignores_other_sentences);
    RS_RUN(nmea_stream_handles_sentences_split_at_every_byte);
    RS_RUN(nmea_stream_recovers_from_junk_truncation_and_overlong_lines);
    RS_DONE();
}
