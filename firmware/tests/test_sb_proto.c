/* test_sb_proto: CRC-32 check value, telegram/command/reply round trips, the parser's resync, error detection. */
#include "sb_crc.h"
#include "sb_proto.h"
#include "sb_crystal.h"
#include "sb_test.h"

#include <string.h>

static void crc32_has_the_standard_check_value(void)
{
    SB_CHECK(sb_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u, "crc %08x", sb_crc32((const uint8_t *)"123456789", 9));
    SB_CHECK(sb_crc32(NULL, 0) == 0, "empty");
}

static void telegram_command_and_reply_round_trip(void)
{
    sb_rng_t rng = {.s = 5};
    for (int i = 0; i < 1000; i++) {
        uint8_t buf[SB_FRAME_MAX];
        sb_trigger_t t = {.seq = (uint32_t)(sb_rng_uniform(&rng) * 4294967295.0), .second = 1400000000u + (uint32_t)i,
                          .ns = (uint32_t)(sb_rng_uniform(&rng) * 1e9), .pps_count = (uint32_t)i * 7u,
                          .ticks = (uint32_t)(sb_rng_uniform(&rng) * 4294967295.0), .flags = (uint8_t)(i & 0x1f)};
        size_t n = sb_encode_trigger(&t, buf);
        SB_CHECK(n == SB_HEADER_LEN + SB_TRIGGER_PAYLOAD + SB_CRC_LEN, "length %zu", n);
        sb_parser_t p;
        sb_parser_init(&p);
        sb_frame_t f;
        int got = 0;
        for (size_t k = 0; k < n; k++)
            got += sb_parser_feed(&p, buf[k], &f);
        sb_trigger_t u;
        SB_CHECK(got == 1 && sb_decode_trigger(&f, &u), "telegram %d not parsed", i);
        SB_CHECK(memcmp(&t, &u, sizeof(t)) == 0 || (t.seq == u.seq && t.second == u.second && t.ns == u.ns &&
                                                      t.pps_count == u.pps_count && t.ticks == u.ticks && t.flags == u.flags),
                 "telegram %d differs after the round trip", i);
        sb_command_t c = {.cmd = (uint8_t)(i % 10), .value = (uint32_t)i * 1000003u}, c2;
        n = sb_encode_command(&c, buf);
        got = 0;
        for (size_t k = 0; k < n; k++)
            got += sb_parser_feed(&p, buf[k], &f);
        SB_CHECK(got == 1 && sb_decode_command(&f, &c2) && c2.cmd == c.cmd && c2.value == c.value, "command %d", i);
        SB_CHECK(!sb_decode_trigger(&f, &u), "a command decoded as a telegram");
        sb_reply_t r = {.cmd = 4, .result = 1, .state = 2, .running = 1, .rate_hz = 25, .width_us = 500,
                        .exposure_us = 2000u + (uint32_t)i, .second_offset = -i, .pps_count = 77, .ticks_per_s = 84000123u},
                   r2;
        n = sb_encode_reply(&r, buf);
        got = 0;
        for (size_t k = 0; k < n; k++)
            got += sb_parser_feed(&p, buf[k], &f);
        SB_CHECK(got == 1 && sb_decode_reply(&f, &r2) && r2.cmd == r.cmd && r2.result == r.result &&
                     r2.state == r.state && r2.running == r.running && r2.rate_hz == r.rate_hz &&
                     r2.width_us == r.width_us && r2.exposure_us == r.exposure_us &&
                     r2.second_offset == r.second_offset && r2.pps_count == r.pps_count &&
                     r2.ticks_per_s == r.ticks_per_s,
                 "reply %d", i);
    }
}

/* a stream of telegrams with garbage, banners and corrupted frames between them, fed in random chunks */
static void parser_finds_every_good_frame_among_garbage_and_corrupt_ones(void)
{
    static uint8_t stream[200000];
    size_t len = 0;
    sb_rng_t rng = {.s = 9};
    const char *banner = "rigsync sync board, protocol 1\r\n";
    memcpy(stream, banner, strlen(banner));
    len = strlen(banner);
    uint32_t want = 0;
    for (uint32_t i = 0; i < 3000; i++) {
        uint8_t buf[SB_FRAME_MAX];
        sb_trigger_t t = {.seq = i, .second = i / 10, .ns = (i % 10) * 100000000u, .flags = 1};
        size_t n = sb_encode_trigger(&t, buf);
        double u = sb_rng_uniform(&rng);
        if (u < 0.1) {
            /* corrupt one byte: must be dropped */
            buf[(size_t)(sb_rng_uniform(&rng) * (double)n)] ^= (uint8_t)(1u + sb_rng_uniform(&rng) * 254);
        } else if (u < 0.15) {
            n = (size_t)(sb_rng_uniform(&rng) * (double)n);   /* cut short: the next frame must still be found */
        } else {
            want++;
        }
        memcpy(stream + len, buf, n);
        len += n;
        if (sb_rng_uniform(&rng) < 0.1) {
            /* garbage, with magic bytes in it */
            int g = (int)(sb_rng_uniform(&rng) * 40);
            for (int k = 0; k < g; k++)
                stream[len++] = sb_rng_uniform(&rng) < 0.2 ? SB_MAGIC0 : (uint8_t)(sb_rng_uniform(&rng) * 256);
        }
    }
    sb_parser_t p;
    sb_parser_init(&p);
    uint32_t got = 0, last_seq = 0;
    int ordered = 1;
    for (size_t k = 0; k < len; k++) {
        sb_frame_t f;
        sb_trigger_t t;
        if (sb_parser_feed(&p, stream[k], &f) && sb_decode_trigger(&f, &t)) {
            if (got > 0 && t.seq <= last_seq)
                ordered = 0;
            last_seq = t.seq;
            got++;
        }
    }
    /* a corrupt frame could in principle hide a good one only by a CRC collision (2^-32) */
    SB_CHECK(got == want, "%u of %u good frames found", got, want);
    SB_CHECK(ordered, "frames out of order");
    SB_CHECK(p.crc_errors + p.bad_headers > 0 && p.resyncs > 0, "no error counted");
    printf("  parser: %u frames, %llu CRC errors, %llu bad headers, %llu resyncs, %llu bytes skipped\n", got,
           (unsigned long long)p.crc_errors, (unsigned long long)p.bad_headers, (unsigned long long)p.resyncs,
           (unsigned long long)p.skipped_bytes);
}

/* is the frame still accepted after flipping the bits in mask (over the frame's bytes)? */
static int still_accepted(const uint8_t *frame, size_t n, const uint8_t *flip)
{
    uint8_t buf[SB_FRAME_MAX];
    for (size_t i = 0; i < n; i++)
        buf[i] = frame[i] ^ flip[i];
    /* the magic, version, type and length bytes are checked before the CRC: what gets through must pass it */
    return sb_crc32(buf, n - SB_CRC_LEN) ==
           ((uint32_t)buf[n - 4] | ((uint32_t)buf[n - 3] << 8) | ((uint32_t)buf[n - 2] << 16) | ((uint32_t)buf[n - 1] << 24));
}

static void crc_catches_every_single_bit_and_burst_error_of_the_test_set(void)
{
    sb_rng_t rng = {.s = 77};
    uint64_t tried = 0, missed = 0;
    for (int fr = 0; fr < 8; fr++) {
        uint8_t frame[SB_FRAME_MAX];
        sb_trigger_t t = {.seq = (uint32_t)(sb_rng_uniform(&rng) * 4e9), .second = 1234567u + (uint32_t)fr,
                          .ns = (uint32_t)(sb_rng_uniform(&rng) * 1e9), .flags = 3};
        size_t n = sb_encode_trigger(&t, frame);
        size_t bits = n * 8;
        uint8_t flip[SB_FRAME_MAX];
        /* every single-bit error */
        for (size_t b = 0; b < bits; b++) {
            memset(flip, 0, sizeof(flip));
            flip[b / 8] = (uint8_t)(1u << (b % 8));
            tried++;
            missed += (uint64_t)still_accepted(frame, n, flip);
        }
        /* bursts of 2 .. 32 bits at every position: the first and last bits flipped, the ones between random
           (64 patterns each) and all flipped */
        for (size_t blen = 2; blen <= 32; blen++)
            for (size_t start = 0; start + blen <= bits; start++)
                for (int pat = 0; pat < 65; pat++) {
                    memset(flip, 0, sizeof(flip));
                    for (size_t k = 0; k < blen; k++) {
                        int on = k == 0 || k == blen - 1 || pat == 64 || sb_rng_uniform(&rng) < 0.5;
                        size_t b = start + k;
                        if (on)
                            flip[b / 8] |= (uint8_t)(1u << (b % 8));
                    }
                    tried++;
                    missed += (uint64_t)still_accepted(frame, n, flip);
                }
    }
    printf("  CRC: %llu single-bit and burst errors (up to 32 bits) tried, %llu undetected\n",
           (unsigned long long)tried, (unsigned long long)missed);
    SB_CHECK(missed == 0, "%llu errors got through", (unsigned long long)missed);
}

static void parser_survives_random_bytes(void)
{
    sb_rng_t rng = {.s = 3};
    sb_parser_t p;
    sb_parser_init(&p);
    uint64_t frames = 0;
    for (int i = 0; i < 2000000; i++) {
        sb_frame_t f;
        uint8_t b = sb_rng_uniform(&rng) < 0.05 ? SB_MAGIC0 : (sb_rng_uniform(&rng) < 0.05 ? SB_MAGIC1 : (uint8_t)(sb_rng_uniform(&rng) * 256));
        frames += (uint64_t)sb_parser_feed(&p, b, &f);
        SB_CHECK(p.len <= sizeof(p.buf), "buffer overrun");
    }
    SB_CHECK(frames == 0, "%llu frames out of random bytes", (unsigned long long)frames);
}

int main(void)
{
    SB_RUN(crc32_has_the_standard_check_value);
    SB_RUN(telegram_command_and_reply_round_trip);
    SB_RUN(parser_finds_every_good_frame_among_garbage_and_corrupt_ones);
    SB_RUN(crc_catches_every_single_bit_and_burst_error_of_the_test_set);
    SB_RUN(parser_survives_random_bytes);
    SB_DONE();
}
