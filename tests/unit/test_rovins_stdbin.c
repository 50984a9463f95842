/* test_rovins_stdbin: the Std Bin parser on the real captures in tests/data, and on damaged copies of them. */
#include "rs_test.h"
#include "rovins_stdbin.h"

#include <errno.h>
#include <stdint.h>
#include <string.h>

#ifndef ROVINS_DATA_DIR
#error "ROVINS_DATA_DIR (the repository's tests/data) must be defined by the build"
#endif

/* reads tests/data/ixblue-stdbin/NAME; a missing or empty file fails the case, naming the file, and gives 0
   (every caller then returns: the damaged-copy cases must not edit or feed a buffer that was never loaded) */
static size_t load(const char *name, uint8_t *buf, size_t cap)
{
    char path[512];
    snprintf(path, sizeof(path), "%s/ixblue-stdbin/%s", ROVINS_DATA_DIR, name);
    FILE *f = fopen(path, "rb");
    if (!f) {
        RS_CHECK_MSG(f != NULL, "reference data file %s: %s (tests/data/README.md lists it)", path, strerror(errno));
        return 0;
    }
    size_t n = fread(buf, 1, cap, f);
    fclose(f);
    RS_CHECK_MSG(n > 0, "reference data file %s is empty", path);
    return n;
}

#define MAXF 64
typedef struct collect {
    int n;
    rovins_nav_t nav[MAXF];
    int status[MAXF];
    size_t end[MAXF];
    int rejects;
    char last_why[200];
} collect_t;

static size_t feed_base;   /* offset of the chunk being pushed, for absolute end offsets */

static void on_frame(void *user, const rovins_nav_t *nav, int status, size_t end)
{
    collect_t *c = user;
    if (c->n < MAXF) {
        c->nav[c->n] = *nav;
        c->status[c->n] = status;
        c->end[c->n] = feed_base + end;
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

static uint8_t data[65536];
static collect_t col;
static rovins_stdbin_parser_t parser;

static void feed(const uint8_t *d, size_t n, size_t chunk)
{
    memset(&col, 0, sizeof(col));
    rovins_stdbin_parser_init(&parser);
    for (size_t off = 0; off < n; off += chunk) {
        feed_base = off;
        rovins_stdbin_parser_push(&parser, d + off, n - off < chunk ? n - off : chunk, on_frame, on_reject, &col);
    }
}

static void rovins_stdbin_decodes_v2_capture(void)
{
    size_t n = load("log_STDBIN_V2.log", data, sizeof(data));
    if (!n)
        return;
    RS_CHECK(n == 286);
    rovins_nav_t nav;
    char why[160];
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_OK);
    RS_CHECK(nav.version == 2);
    RS_CHECK(nav.nav_mask == 0x03E3FFFF);
    RS_CHECK(nav.ext_sensor_mask == 0);
    RS_CHECK(nav.validity_100us == 9215311);
    RS_CHECK(nav.counter == 2);
    RS_CHECK(nav.telegram_size == 286);
    RS_CHECK_NEAR(nav.heading_deg, 209.982, 1e-4);
    RS_CHECK_NEAR(nav.roll_deg, 0.016, 1e-6);
    RS_CHECK_NEAR(nav.pitch_deg, 0.206, 1e-6);
    RS_CHECK_NEAR(nav.lat_deg, 2.1332412116407853, 1e-15);
    RS_CHECK_NEAR(nav.lon_deg, 48.000037178805215, 1e-13);
    RS_CHECK_NEAR(nav.alt_m, 1.0547082, 1e-6);
    RS_CHECK(nav.day == 1 && nav.month == 1 && nav.year == 2006);
    RS_CHECK_NEAR(nav.cog_deg, 266.96848, 1e-4);
    RS_CHECK_NEAR(nav.sog_m_s, 0.027778123, 1e-8);
    RS_CHECK(nav.nblocks == 23);
    RS_CHECK(!(nav.have & ROVINS_HAVE_QUATERNION));
}

static void rovins_stdbin_decodes_v3_log_with_external_blocks(void)
{
    size_t n = load("log_STDBIN_V3.log", data, sizeof(data));
    if (!n)
        return;
    RS_CHECK(n == 12301);
    feed(data, n, n);
    RS_CHECK_MSG(col.n == 17, "%d frames", col.n);
    RS_CHECK(parser.checksum_errors == 0 && parser.resyncs == 0 && parser.size_errors == 0);
    int sizes_729 = 0;
    for (int i = 0; i < 17 && i < col.n; i++) {
        const rovins_nav_t *v = &col.nav[i];
        RS_CHECK(col.status[i] == ROVINS_STDBIN_OK);
        RS_CHECK(v->version == 3 && v->nav_mask == 0x7FE3FFFF && v->ext_nav_mask == 0x7);
        RS_CHECK(v->counter == 8u + (uint32_t)i);
        /* +10000 ticks a frame at 1 Hz; the capture has two frames one tick early */
        long long dv = (long long)v->validity_100us - (566983535LL + 10000LL * i);
        RS_CHECK_MSG(dv >= -1 && dv <= 0, "frame %d validity %u", i, v->validity_100us);
        sizes_729 += v->telegram_size == 729;
        RS_CHECK(v->day == 14 && v->month == 3 && v->year == 2019);
    }
    /* one frame lacks the two GNSS blocks and is 92 B shorter: the sizes still add up */
    RS_CHECK_MSG(sizes_729 == 16, "%d frames of 729 B", sizes_729);
    const rovins_nav_t *f = &col.nav[0];
    RS_CHECK(f->ext_sensor_mask == 0x5ED7);
    RS_CHECK(f->validity_100us == 566983535);
    RS_CHECK_NEAR(f->heading_deg, 0.0, 1e-9);
    RS_CHECK_NEAR(f->roll_deg, 0.809, 1e-6);
    RS_CHECK_NEAR(f->pitch_deg, -0.521, 1e-6);
    RS_CHECK_NEAR(f->lat_deg, 48.899099791755994, 1e-13);
    RS_CHECK_NEAR(f->lon_deg, 2.061999802664471, 1e-13);
    RS_CHECK_NEAR(f->alt_m, 3004.5398, 1e-3);
    RS_CHECK_NEAR(f->quat[0], 0.9999646544456482, 1e-7);
    RS_CHECK_NEAR(f->quat[1], -0.00706720445305109, 1e-9);
    RS_CHECK_NEAR(f->quat[2], 0.00454969797283411, 1e-9);
    RS_CHECK_NEAR(f->quat[3], -0.00003185356399626471, 1e-11);
    RS_CHECK(f->ext_sensor_have == 0x5ED7);
    RS_CHECK(f->ext.utc.validity_100us == 566980000);
    RS_CHECK(f->ext.utc.source == 0);
    RS_CHECK(f->ext.gnss[0].quality == 4);
    RS_CHECK_NEAR(f->ext.gnss[0].lat_deg, 48.89909998575846, 1e-13);
    RS_CHECK(strcmp(f->ext.usbl[0].beacon, "ABC") == 0);
    RS_CHECK(f->nblocks == 28 + 3 + 11);
    RS_CHECK(strcmp(f->blocks[f->nblocks - 1], "sensor.lbl1") == 0);
    rovins_flags_t fl;
    rovins_nav_flags(f, &fl);
    RS_CHECK(fl.pps_detected && fl.utc_detected);
}

static void rovins_stdbin_decodes_v3_old_v4_v5(void)
{
    rovins_nav_t nav;
    char why[160];
    size_t n = load("log_STDBIN_V3_old.log", data, sizeof(data));
    if (!n)
        return;
    RS_CHECK(n == 390);
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_OK);
    RS_CHECK(nav.ext_sensor_mask == 0 && nav.ext_sensor_have == 0);
    RS_CHECK(nav.validity_100us == 9215461 && nav.counter == 1);

    n = load("log_STDBIN_V4.log", data, sizeof(data));
    if (!n)
        return;
    RS_CHECK(n == 392);
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_OK);
    RS_CHECK(nav.version == 4 && nav.nav_data_size == 361);
    RS_CHECK(nav.validity_100us == 8715306 && nav.counter == 23);
    RS_CHECK_NEAR(nav.heading_deg, 357.428, 1e-4);
    RS_CHECK_NEAR(nav.roll_deg, -0.04, 1e-6);
    RS_CHECK_NEAR(nav.pitch_deg, 0.178, 1e-6);
    RS_CHECK_NEAR(nav.lat_deg, 2.133332706885363, 1e-14);
    RS_CHECK_NEAR(nav.lon_deg, 47.999999832595385, 1e-13);
    RS_CHECK_NEAR(nav.alt_m, 0.15949036, 1e-7);

    n = load("log_STDBIN_V5.log", data, sizeof(data));
    if (!n)
        return;
    RS_CHECK(n == 392);
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_OK);
    RS_CHECK(nav.version == 5 && nav.validity_100us == 8715456 && nav.counter == 22);
}

static void rovins_stdbin_finds_two_frames_behind_garbage(void)
{
    uint8_t v4[400], v5[400];
    size_t n4 = load("log_STDBIN_V4.log", v4, sizeof(v4)), n5 = load("log_STDBIN_V5.log", v5, sizeof(v5));
    if (!n4 || !n5)
        return;
    /* garbage that includes look-alike header starts */
    static const uint8_t junk[] = {0x00, 'I', 'X', 0x09, 0xff, 'A', 'N', 0x01, 'I', 'X', 0x04, 0x00, 0x13, '$', 'I'};
    size_t n = 0;
    memcpy(data + n, junk, sizeof(junk)); n += sizeof(junk);
    memcpy(data + n, v4, n4); n += n4;
    memcpy(data + n, v5, n5); n += n5;
    size_t chunks[] = {n, 1, 3, 64};
    for (int c = 0; c < 4; c++) {
        feed(data, n, chunks[c]);
        RS_CHECK_MSG(col.n == 2, "chunk %zu: %d frames", chunks[c], col.n);
        RS_CHECK(col.nav[0].counter == 23 && col.nav[1].counter == 22);
        RS_CHECK(col.end[0] == sizeof(junk) + n4);
        RS_CHECK(col.end[1] == n);
        RS_CHECK(parser.checksum_errors == 0);
        RS_CHECK(parser.resyncs >= 1);
        RS_CHECK(parser.bytes_discarded == sizeof(junk));
    }
}

static void rovins_stdbin_rejects_bad_checksum_and_keeps_next_frame(void)
{
    size_t n = load("log_STDBIN_V3.log", data, sizeof(data));
    if (!n)
        return;
    data[100] ^= 0x40;                       /* one bit in frame 1's payload */
    feed(data, n, 97);
    RS_CHECK_MSG(col.n == 16, "%d frames", col.n);
    RS_CHECK(parser.checksum_errors == 1);
    RS_CHECK(col.nav[0].counter == 9);       /* frame 2 kept */
    RS_CHECK(strstr(col.last_why, "checksum") != NULL);

    /* a bad checksum in the trailing u32 itself */
    n = load("log_STDBIN_V3.log", data, sizeof(data));
    if (!n)
        return;
    data[728] ^= 1;
    feed(data, n, n);
    RS_CHECK(col.n == 16 && parser.checksum_errors == 1 && col.nav[0].counter == 9);
}

/* rewrites the checksum after an edit */
static void fix_checksum(uint8_t *f, size_t size)
{
    uint32_t s = rovins_stdbin_checksum(f, size - 4);
    f[size - 4] = (uint8_t)(s >> 24); f[size - 3] = (uint8_t)(s >> 16);
    f[size - 2] = (uint8_t)(s >> 8); f[size - 1] = (uint8_t)s;
}

static void rovins_stdbin_rejects_blocks_that_do_not_add_up(void)
{
    rovins_nav_t nav;
    char why[160];
    size_t n = load("log_STDBIN_V3_old.log", data, sizeof(data));
    if (!n)
        return;
    data[6] &= (uint8_t)~0x01;               /* drop nav bit 0 from the mask: 12 B unaccounted */
    fix_checksum(data, n);
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_BAD_SIZE);
    RS_CHECK_MSG(strstr(why, "378") && strstr(why, "390"), "%s", why);

    n = load("log_STDBIN_V4.log", data, sizeof(data));
    if (!n)
        return;
    data[16] += 1;                           /* nav-data size 362 instead of 361 */
    fix_checksum(data, n);
    RS_CHECK(rovins_stdbin_decode(data, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_BAD_SIZE);
    RS_CHECK_MSG(strstr(why, "navigation data size"), "%s", why);

    feed(data, n, n);
    RS_CHECK(col.n == 0 && parser.size_errors == 1 && parser.checksum_errors == 0);
}

static void rovins_stdbin_stops_at_an_unknown_block(void)
{
    rovins_nav_t nav;
    char why[160];
    size_t n = load("log_STDBIN_V3.log", data, sizeof(data));
    if (!n)
        return;
    n = 729;
    data[12] |= 0x80;                        /* external sensor bit 23: not described, so unknowable */
    fix_checksum(data, n);
    int st = rovins_stdbin_decode(data, n, &nav, why, sizeof(why));
    RS_CHECK(st == ROVINS_STDBIN_PARTIAL);
    RS_CHECK_MSG(strstr(why, "external sensor block (bit 23)") && strstr(why, "unknowable"), "%s", why);
    /* nav and extended nav blocks decoded, no guessing past the unknown one */
    RS_CHECK(nav.have & ROVINS_HAVE_QUATERNION);
    RS_CHECK(nav.nblocks == 28 + 3 + 11);
    RS_CHECK(nav.ext.gnss[0].quality == 4);

    /* nav bit 31 is not defined: nothing after it is believed */
    n = load("log_STDBIN_V3_old.log", data, sizeof(data));
    if (!n)
        return;
    data[3] |= 0x80;
    fix_checksum(data, n);
    st = rovins_stdbin_decode(data, n, &nav, why, sizeof(why));
    RS_CHECK(st == ROVINS_STDBIN_PARTIAL);
    RS_CHECK(nav.nblocks == 28);
    RS_CHECK(!(nav.have & ROVINS_HAVE_ROT_ACCEL));
    RS_CHECK_MSG(strstr(why, "navigation block (bit 31)"), "%s", why);
}

static void rovins_stdbin_handles_answer_and_truncation(void)
{
    uint8_t an[16] = {'A', 'N', 3, 0, 12, 0x10, 0x20, 0x30};
    fix_checksum(an, 12);
    rovins_nav_t nav;
    char why[160];
    RS_CHECK(rovins_stdbin_decode(an, 12, &nav, why, sizeof(why)) == ROVINS_STDBIN_ANSWER);
    size_t n = load("log_STDBIN_V2.log", data + 12, sizeof(data) - 12);
    if (!n)
        return;
    memcpy(data, an, 12);
    feed(data, n + 12, 5);
    RS_CHECK(col.n == 1 && parser.answers == 1 && parser.resyncs == 0);
    RS_CHECK(rovins_stdbin_decode(data + 12, 200, &nav, why, sizeof(why)) == ROVINS_STDBIN_TRUNCATED);
    data[12 + 2] = 7;
    RS_CHECK(rovins_stdbin_decode(data + 12, n, &nav, why, sizeof(why)) == ROVINS_STDBIN_BAD_VERSION);
    RS_CHECK(rovins_stdbin_header_bytes(2) == 21 && rovins_stdbin_header_bytes(3) == 25 &&
             rovins_stdbin_header_bytes(4) == 27 && rovins_stdbin_header_bytes(5) == 27);
}

int main(void)
{
    RS_RUN(rovins_stdbin_decodes_v2_capture);
    RS_RUN(rovins_stdbin_decodes_v3_log_with_external_blocks);
    RS_RUN(rovins_stdbin_decodes_v3_old_v4_v5);
    RS_RUN(rovins_stdbin_finds_two_frames_behind_garbage);
    RS_RUN(rovins_stdbin_rejects_bad_checksum_and_keeps_next_frame);
    RS_RUN(rovins_stdbin_rejects_blocks_that_do_not_add_up);
    RS_RUN(rovins_stdbin_stops_at_an_unknown_block);
    RS_RUN(rovins_stdbin_handles_answer_and_truncation);
    RS_DONE();
}
