/* test_rovins_ascii: the PHINS ASCII parser on the real capture in tests/data, and on edge cases. */
#include "rs_test.h"
#include "rovins_ascii.h"

#include <errno.h>
#include <string.h>

#ifndef ROVINS_DATA_DIR
#error "ROVINS_DATA_DIR (the repository's tests/data) must be defined by the build"
#endif

#define MAXB 16
typedef struct collect {
    int n;
    rovins_nav_t nav[MAXB];
    int64_t t_first[MAXB];
    int rejects;
    char last_why[200];
} collect_t;

static void on_burst(void *user, const rovins_nav_t *nav, int64_t t_first)
{
    collect_t *c = user;
    if (c->n < MAXB) {
        c->nav[c->n] = *nav;
        c->t_first[c->n] = t_first;
    }
    c->n++;
}

static void on_reject(void *user, int status, const char *why)
{
    collect_t *c = user;
    (void)status;
    c->rejects++;
    snprintf(c->last_why, sizeof(c->last_why), "%s", why);
}

static char text[8192];
static size_t text_len;
static collect_t col;
static rovins_ascii_parser_t parser;

/* reads tests/data/phins-ascii/captures.nmea; a missing or empty file fails the case, naming the file, and gives 0 */
static size_t load(void)
{
    const char *path = ROVINS_DATA_DIR "/phins-ascii/captures.nmea";
    FILE *f = fopen(path, "rb");
    text_len = 0;
    text[0] = '\0';
    if (!f) {
        RS_CHECK_MSG(f != NULL, "reference data file %s: %s (tests/data/README.md lists it)", path, strerror(errno));
        return 0;
    }
    text_len = fread(text, 1, sizeof(text) - 1, f);
    fclose(f);
    text[text_len] = '\0';
    RS_CHECK_MSG(text_len > 0, "reference data file %s is empty", path);
    return text_len;
}

static void feed(const char *d, size_t n, size_t chunk)
{
    memset(&col, 0, sizeof(col));
    rovins_ascii_parser_init(&parser);
    parser.gap_ns = 0;
    for (size_t off = 0; off < n; off += chunk)
        rovins_ascii_parser_push(&parser, (const uint8_t *)d + off, n - off < chunk ? n - off : chunk, 0, on_burst,
                                 on_reject, &col);
    rovins_ascii_parser_flush(&parser, on_burst, &col);
}

static void rovins_ascii_checksum_is_xor_between_dollar_and_star(void)
{
    const char *body = "HEHDT,116.581,T";
    RS_CHECK(rovins_ascii_checksum(body, strlen(body)) == 0x25);
    rovins_nav_t nav;
    memset(&nav, 0, sizeof(nav));
    const char *kind;
    char why[160];
    const char *bad = "$PIXSE,LMNIN_,0.355,0.149,0.086,0.157,0.156,101702.016560,1*78";
    RS_CHECK(rovins_ascii_decode(bad, strlen(bad), &nav, &kind, why, sizeof(why)) == ROVINS_ASCII_BAD_CHECKSUM);
    RS_CHECK_MSG(strstr(why, "0x70") && strstr(why, "0x78"), "%s", why);
}

static void rovins_ascii_decodes_capture_into_bursts(void)
{
    if (!load())
        return;
    size_t chunks[] = {text_len, 1, 17};
    for (int c = 0; c < 3; c++) {
        feed(text, text_len, chunks[c]);
        RS_CHECK_MSG(col.n == 3, "chunk %zu: %d bursts", chunks[c], col.n);
        RS_CHECK(parser.checksum_errors == 1);     /* the LMNIN_ line, deliberately wrong */
        RS_CHECK(parser.format_errors == 0);
        RS_CHECK(parser.sentences == 33);
    }
    const rovins_nav_t *a = &col.nav[0];
    RS_CHECK(a->nblocks == 13);
    RS_CHECK_NEAR(a->heading_deg, 116.581, 1e-4);
    RS_CHECK_NEAR(a->roll_deg, -1.641, 1e-6);
    RS_CHECK_NEAR(a->pitch_deg, -0.490, 1e-6);
    RS_CHECK_NEAR(a->lat_deg, 53.10245714, 1e-12);
    RS_CHECK_NEAR(a->lon_deg, 8.83994382, 1e-12);
    RS_CHECK_NEAR(a->alt_m, -0.115, 1e-6);
    RS_CHECK_NEAR(a->v_east_m_s, -0.802, 1e-6);
    RS_CHECK_NEAR(a->v_north_m_s, -1.243, 1e-6);
    RS_CHECK(a->utm_letter == 'U' && a->utm_zone == 32);
    RS_CHECK_NEAR(a->utm_east_m, 489284.019, 1e-6);
    RS_CHECK_NEAR(a->utm_north_m, 5883680.109, 1e-6);
    RS_CHECK_NEAR(a->rt_heave_m, 0.014, 1e-6);
    RS_CHECK_NEAR(a->utc_time_of_day_s, 33 * 60 + 56.016693, 1e-6);
    RS_CHECK(a->validity_100us == 20360167);
    RS_CHECK_NEAR(a->heading_sd_deg, 1.997, 1e-6);
    RS_CHECK_NEAR(a->north_sd_m, 20563.20, 1e-2);
    RS_CHECK_NEAR(a->v_up_sd_m_s, 10.002, 1e-5);
    RS_CHECK(a->algo_status[0] == 0x45 && a->algo_status[1] == 0x4000);
    RS_CHECK(a->system_status[0] == 0 && a->system_status[1] == 0);
    RS_CHECK(a->ht_status == 0xFFFD5551u);
    rovins_flags_t fl;
    rovins_nav_flags(a, &fl);
    RS_CHECK(fl.navigation && fl.fine_alignment && !fl.alignment);

    const rovins_nav_t *b = &col.nav[1];
    RS_CHECK(b->nblocks == 8);
    RS_CHECK_NEAR(b->heading_deg, 41.87, 1e-4);
    RS_CHECK_NEAR(b->pitch_deg, -15.705, 1e-5);
    RS_CHECK_NEAR(b->alt_m, -731.923, 1e-3);
    RS_CHECK_NEAR(b->depth_m, 732.811, 1e-9);
    RS_CHECK_NEAR(b->depth_time_of_day_s, 8 * 3600 + 58 * 60 + 32.643253, 1e-6);
    RS_CHECK(b->utm_letter == 'S' && b->utm_zone == 33);

    const rovins_nav_t *c3 = &col.nav[2];
    RS_CHECK(c3->nblocks == 12);
    RS_CHECK(!(c3->have & ROVINS_HAVE_HEADING));
    RS_CHECK_NEAR(c3->roll_deg, 1.129, 1e-6);
    RS_CHECK(c3->system_status[1] == 0x00200000u);
    RS_CHECK(c3->algo_status[0] == 0x42);
    rovins_nav_flags(c3, &fl);
    RS_CHECK(fl.alignment && !fl.navigation);
}

static void sentence(char *out, size_t len, const char *body)
{
    snprintf(out, len, "$%s*%02X\r\n", body, rovins_ascii_checksum(body, strlen(body)));
}

static void rovins_ascii_survives_noise_and_bad_fields(void)
{
    char in[512], s1[64], s2[64], s3[64], s4[64];
    sentence(s1, sizeof(s1), "HEHDT,12.5,T");
    sentence(s2, sizeof(s2), "PIXSE,ATITUD,abc,1.0");      /* good checksum, junk field */
    sentence(s3, sizeof(s3), "PIXSE,ATITUD,1.000,2.000");
    sentence(s4, sizeof(s4), "GPGGA,1,2");                  /* not ours */
    snprintf(in, sizeof(in), "\x01\xff garbage %s%s$HEHDT,1%s%s$PIXSE,TIME__,12*00\r\n", s1, s2, s3, s4);
    feed(in, strlen(in), 5);
    RS_CHECK_MSG(parser.format_errors == 2, "%llu", (unsigned long long)parser.format_errors); /* junk field, cut short */
    RS_CHECK(parser.checksum_errors == 1);
    RS_CHECK(parser.unknown == 1);
    RS_CHECK(col.n == 1);
    RS_CHECK(col.nav[0].nblocks == 2);
    RS_CHECK_NEAR(col.nav[0].heading_deg, 12.5, 1e-6);
    RS_CHECK_NEAR(col.nav[0].pitch_deg, 2.0, 1e-6);
}

static void rovins_ascii_gap_ends_a_burst(void)
{
    char a[64], b[64];
    snprintf(a, sizeof(a), "$HEHDT,10.0,T*%02X\r\n", rovins_ascii_checksum("HEHDT,10.0,T", 12));
    snprintf(b, sizeof(b), "$PIXSE,ATITUD,1.0,2.0*%02X\r\n", rovins_ascii_checksum("PIXSE,ATITUD,1.0,2.0", 20));
    memset(&col, 0, sizeof(col));
    rovins_ascii_parser_init(&parser);
    parser.gap_ns = 20000000;                /* asked for: a time gap is no burst boundary by default */
    rovins_ascii_parser_push(&parser, (const uint8_t *)a, strlen(a), 1000000000, on_burst, on_reject, &col);
    rovins_ascii_parser_push(&parser, (const uint8_t *)b, strlen(b), 1005000000, on_burst, on_reject, &col);
    RS_CHECK(col.n == 0);
    rovins_ascii_parser_push(&parser, (const uint8_t *)b, strlen(b), 1100000000, on_burst, on_reject, &col);
    RS_CHECK(col.n == 1);
    RS_CHECK(col.n == 1 && col.nav[0].nblocks == 2 && col.t_first[0] == 1000000000);
}

static void rovins_ascii_reader_stall_mid_burst_keeps_the_burst_whole(void)
{
    /* the reader got the heading, then was not scheduled for 100 ms: the rest of the burst comes in one read, and
       the next burst's heading after it. One burst each, with all their sentences (a gap between reads is no
       burst boundary: on a loaded host it is the reader's stall, not the line's idle time) */
    char h[64], a[64], t[64], rest[256];
    sentence(h, sizeof(h), "HEHDT,10.0,T");
    sentence(a, sizeof(a), "PIXSE,ATITUD,1.000,2.000");
    sentence(t, sizeof(t), "PIXSE,TIME__,101702.016560");
    snprintf(rest, sizeof(rest), "%s%s", a, t);
    memset(&col, 0, sizeof(col));
    rovins_ascii_parser_init(&parser);
    rovins_ascii_parser_push(&parser, (const uint8_t *)h, strlen(h), 1000000000, on_burst, on_reject, &col);
    rovins_ascii_parser_push(&parser, (const uint8_t *)rest, strlen(rest), 1100000000, on_burst, on_reject, &col);
    RS_CHECK_MSG(col.n == 0, "%d bursts before the next heading", col.n);
    rovins_ascii_parser_push(&parser, (const uint8_t *)h, strlen(h), 1200000000, on_burst, on_reject, &col);
    RS_CHECK_MSG(col.n == 1, "%d bursts", col.n);
    RS_CHECK(col.nav[0].nblocks == 3);
    RS_CHECK(col.nav[0].have & ROVINS_HAVE_UTC);
    RS_CHECK(col.t_first[0] == 1000000000);
}

int main(void)
{
    RS_RUN(rovins_ascii_checksum_is_xor_between_dollar_and_star);
    RS_RUN(rovins_ascii_decodes_capture_into_bursts);
    RS_RUN(rovins_ascii_survives_noise_and_bad_fields);
    RS_RUN(rovins_ascii_gap_ends_a_burst);
    RS_RUN(rovins_ascii_reader_stall_mid_burst_keeps_the_burst_whole);
    RS_DONE();
}
