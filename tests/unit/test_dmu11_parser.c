/* Unit tests of the DMU-11 frame codec and the resynchronising stream parser. */
#include "dmu11_parser.h"
#include "rs_test.h"

#include <string.h>

#define MAXS 256
static dmu11_sample_t got[MAXS];
static int ngot;

static void collect(void *user, const dmu11_sample_t *s, size_t end)
{
    (void)user;
    (void)end;
    if (ngot < MAXS)
        got[ngot++] = *s;
}

static dmu11_sample_t sample(uint16_t counter)
{
    dmu11_sample_t s;
    memset(&s, 0, sizeof(s));
    s.counter = counter;
    for (int i = 0; i < 3; i++) {
        s.rate_dps[i] = 0.125f * (float)(i + 1) + (float)counter * 1e-3f;
        s.accel_g[i] = (i == 2 ? -1.0f : 0.01f * (float)i);
        s.dtheta_deg[i] = s.rate_dps[i] / 200.0f;
        s.dvel_m_s[i] = s.accel_g[i] * 9.80665f / 200.0f;
    }
    s.aux_voltage_v = 4.75f;
    s.temperature_c = 31.5f;
    s.startup_flags = 0x0001;
    s.operation_flags = 0x8000;
    s.bit_flags = 0x0000;
    return s;
}

static void dmu11_frame_roundtrips_known_values(void)
{
    uint8_t f[DMU11_FRAME_BYTES];
    dmu11_sample_t s = sample(1234), d;
    dmu11_frame_encode(&s, f);
    RS_CHECK(f[0] == 0x55 && f[1] == 0xAA);
    RS_CHECK(f[2] == (1234 >> 8) && f[3] == (1234 & 0xff));
    /* all 34 words sum to zero */
    unsigned sum = 0;
    for (int i = 0; i < 34; i++)
        sum += (unsigned)((f[2 * i] << 8) | f[2 * i + 1]);
    RS_CHECK((sum & 0xffff) == 0);
    RS_CHECK(dmu11_frame_decode(f, &d) == DMU11_OK);
    RS_CHECK(memcmp(&s, &d, sizeof(s)) == 0);
}

static void dmu11_decode_reads_words_at_documented_offsets(void)
{
    /* a frame built by hand: X rate 1.0 deg/s at words 2-3 (0x3F800000), Z accel -1 g at words 12-13 */
    uint8_t f[DMU11_FRAME_BYTES];
    memset(f, 0, sizeof(f));
    f[0] = 0x55; f[1] = 0xAA;
    f[2] = 0x00; f[3] = 0x07;
    f[4] = 0x3F; f[5] = 0x80;            /* X rate = 1.0 */
    f[24] = 0xBF; f[25] = 0x80;          /* Z accel = -1.0 (word 12) */
    f[32] = 0x41; f[33] = 0xC8;          /* temperature = 25.0 (word 16) */
    f[64] = 0x12; f[65] = 0x34;          /* BIT word 32 */
    unsigned sum = 0;
    for (int i = 0; i < 33; i++)
        sum += (unsigned)((f[2 * i] << 8) | f[2 * i + 1]);
    uint16_t ck = (uint16_t)(0u - sum);
    f[66] = (uint8_t)(ck >> 8);
    f[67] = (uint8_t)ck;
    dmu11_sample_t d;
    RS_CHECK(dmu11_frame_decode(f, &d) == DMU11_OK);
    RS_CHECK(d.counter == 7);
    RS_CHECK(d.rate_dps[0] == 1.0f);
    RS_CHECK(d.accel_g[2] == -1.0f);
    RS_CHECK(d.temperature_c == 25.0f);
    RS_CHECK(d.bit_flags == 0x1234);
}

static void dmu11_parser_rejects_corrupt_checksum_keeps_neighbours(void)
{
    uint8_t stream[3 * DMU11_FRAME_BYTES];
    for (int i = 0; i < 3; i++) {
        dmu11_sample_t s = sample((uint16_t)(10 + i));
        dmu11_frame_encode(&s, stream + i * DMU11_FRAME_BYTES);
    }
    stream[DMU11_FRAME_BYTES + 20] ^= 0x40;   /* corrupt the middle frame */
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    dmu11_parser_push(&p, stream, sizeof(stream), collect, NULL);
    RS_CHECK(ngot == 2);
    RS_CHECK(ngot == 2 && got[0].counter == 10 && got[1].counter == 12);
    RS_CHECK(p.checksum_errors == 1);
}

static void dmu11_parser_resyncs_after_garbage_between_frames(void)
{
    uint8_t stream[1024];
    size_t n = 0;
    const uint8_t garbage[] = {0x55, 0x00, 0xAA, 0x55, 0x55, 0xAA, 0x01, 0x02, 0x55};
    for (int i = 0; i < 5; i++) {
        dmu11_sample_t s = sample((uint16_t)i);
        dmu11_frame_encode(&s, stream + n);
        n += DMU11_FRAME_BYTES;
        memcpy(stream + n, garbage, sizeof(garbage));
        n += sizeof(garbage);
    }
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    dmu11_parser_push(&p, stream, n, collect, NULL);
    RS_CHECK(ngot == 5);
    for (int i = 0; i < ngot; i++)
        RS_CHECK(got[i].counter == i);
    RS_CHECK(p.resyncs >= 4);
}

static void dmu11_parser_joins_frame_split_across_reads(void)
{
    uint8_t stream[2 * DMU11_FRAME_BYTES];
    for (int i = 0; i < 2; i++) {
        dmu11_sample_t s = sample((uint16_t)(100 + i));
        dmu11_frame_encode(&s, stream + i * DMU11_FRAME_BYTES);
    }
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    /* one byte at a time, then odd splits */
    for (size_t i = 0; i < DMU11_FRAME_BYTES; i++)
        dmu11_parser_push(&p, stream + i, 1, collect, NULL);
    RS_CHECK(ngot == 1);
    dmu11_parser_push(&p, stream + DMU11_FRAME_BYTES, 1, collect, NULL);
    dmu11_parser_push(&p, stream + DMU11_FRAME_BYTES + 1, 40, collect, NULL);
    RS_CHECK(ngot == 1);
    dmu11_parser_push(&p, stream + DMU11_FRAME_BYTES + 41, DMU11_FRAME_BYTES - 41, collect, NULL);
    RS_CHECK(ngot == 2);
    RS_CHECK(got[1].counter == 101);
    RS_CHECK(p.checksum_errors == 0 && p.bytes_discarded == 0);
}

static void dmu11_parser_drops_truncated_frame_keeps_next(void)
{
    uint8_t stream[3 * DMU11_FRAME_BYTES];
    size_t n = 0;
    dmu11_sample_t s0 = sample(1), s1 = sample(2), s2 = sample(3);
    dmu11_frame_encode(&s0, stream);
    n += DMU11_FRAME_BYTES;
    dmu11_frame_encode(&s1, stream + n);
    n += 30;                                  /* frame 2 cut after 30 bytes */
    dmu11_frame_encode(&s2, stream + n);
    n += DMU11_FRAME_BYTES;
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    dmu11_parser_push(&p, stream, n, collect, NULL);
    RS_CHECK(ngot == 2);
    RS_CHECK(ngot == 2 && got[0].counter == 1 && got[1].counter == 3);
    RS_CHECK(p.checksum_errors >= 1);
}

static void dmu11_parser_passes_counter_wrap(void)
{
    uint8_t f[DMU11_FRAME_BYTES];
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    uint16_t c = 65533;
    for (int i = 0; i < 6; i++, c++) {
        dmu11_sample_t s = sample(c);
        dmu11_frame_encode(&s, f);
        dmu11_parser_push(&p, f, sizeof(f), collect, NULL);
    }
    RS_CHECK(ngot == 6);
    RS_CHECK(got[2].counter == 65535 && got[3].counter == 0 && got[5].counter == 2);
}

static void dmu11_parser_survives_random_bytes(void)
{
    uint8_t buf[4096];
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    ngot = 0;
    rs_rng_seed(7);
    for (int round = 0; round < 200; round++) {
        size_t n = (size_t)(rs_rng_uniform() * sizeof(buf));
        for (size_t i = 0; i < n; i++)
            buf[i] = rs_rng_uniform() < 0.2 ? (rs_rng_uniform() < 0.5 ? 0x55 : 0xAA) : (uint8_t)(rs_rng_uniform() * 256);
        dmu11_parser_push(&p, buf, n, collect, NULL);
        RS_CHECK(p.len < sizeof(p.buf));
    }
    /* after all that noise a good frame still comes through */
    uint8_t f[DMU11_FRAME_BYTES];
    dmu11_sample_t s = sample(4242);
    dmu11_frame_encode(&s, f);
    int before = ngot;
    dmu11_parser_push(&p, f, sizeof(f), collect, NULL);
    dmu11_parser_push(&p, f, sizeof(f), collect, NULL);
    RS_CHECK(ngot - before >= 1);
    RS_CHECK(got[ngot - 1].counter == 4242);
}

int main(void)
{
    RS_RUN(dmu11_frame_roundtrips_known_values);
    RS_RUN(dmu11_decode_reads_words_at_documented_offsets);
    RS_RUN(dmu11_parser_rejects_corrupt_checksum_keeps_neighbours);
    RS_RUN(dmu11_parser_resyncs_after_garbage_between_frames);
    RS_RUN(dmu11_parser_joins_frame_split_across_reads);
    RS_RUN(dmu11_parser_drops_truncated_frame_keeps_next);
    RS_RUN(dmu11_parser_passes_counter_wrap);
    RS_RUN(dmu11_parser_survives_random_bytes);
    RS_DONE();
}
