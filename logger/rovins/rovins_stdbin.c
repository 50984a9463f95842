/* rovins_stdbin: iXblue Std Bin frame decoding: header, telegram size and checksum checks, then the blocks in mask order. */
#include "rovins_stdbin_priv.h"

#include <stdio.h>

size_t rovins_stdbin_header_bytes(int version)
{
    switch (version) {
    case 2: return 21;
    case 3: return 25;
    case 4:
    case 5: return 27;
    default: return 0;
    }
}

uint32_t rovins_stdbin_checksum(const uint8_t *data, size_t len)
{
    uint32_t s = 0;
    for (size_t i = 0; i < len; i++)
        s += data[i];
    return s;
}

static const char *kind_name(int kind)
{
    static const char *names[] = {"navigation", "extended navigation", "external sensor"};
    return names[kind];
}

int rovins_stdbin_decode(const uint8_t *f, size_t len, rovins_nav_t *n, char *why, size_t whylen)
{
    char dummy[8];
    if (!why || !whylen) {
        why = dummy;
        whylen = sizeof(dummy);
    }
    why[0] = '\0';
    memset(n, 0, sizeof(*n));
    n->protocol = ROVINS_PROTO_STDBIN;
    n->utc_time_of_day_s = -1.0;
    if (len < 3) {
        snprintf(why, whylen, "frame of %zu B is shorter than any header", len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    if (f[0] == 'A' && f[1] == 'N') {
        if (f[2] < 3 || f[2] > 5) {
            snprintf(why, whylen, "answer frame version %u is not 3..5", f[2]);
            return ROVINS_STDBIN_BAD_VERSION;
        }
        if (len < ROVINS_STDBIN_ANSWER_HEADER_BYTES) {
            snprintf(why, whylen, "answer header needs 5 B, have %zu", len);
            return ROVINS_STDBIN_TRUNCATED;
        }
        size_t size = ((size_t)f[3] << 8) | f[4];
        n->version = f[2];
        n->telegram_size = (uint16_t)size;
        if (size < ROVINS_STDBIN_ANSWER_HEADER_BYTES + ROVINS_STDBIN_CHECKSUM_BYTES || size > ROVINS_STDBIN_MAX_BYTES) {
            snprintf(why, whylen, "answer size %zu B is outside 9..%d", size, ROVINS_STDBIN_MAX_BYTES);
            return ROVINS_STDBIN_BAD_SIZE;
        }
        if (len < size) {
            snprintf(why, whylen, "answer of %zu B, have %zu", size, len);
            return ROVINS_STDBIN_TRUNCATED;
        }
        rd_t r = {f + size - 4};
        uint32_t said = rd_u32(&r), sum = rovins_stdbin_checksum(f, size - 4);
        if (said != sum) {
            snprintf(why, whylen, "answer checksum: computed 0x%08x, frame says 0x%08x", sum, said);
            return ROVINS_STDBIN_BAD_CHECKSUM;
        }
        return ROVINS_STDBIN_ANSWER;
    }
    if (f[0] != 'I' || f[1] != 'X') {
        snprintf(why, whylen, "frame starts 0x%02x 0x%02x, not 'I','X' or 'A','N'", f[0], f[1]);
        return ROVINS_STDBIN_BAD_HEADER;
    }
    int version = f[2];
    size_t hb = rovins_stdbin_header_bytes(version);
    if (!hb) {
        snprintf(why, whylen, "Std Bin version %d is not 2..5", version);
        return ROVINS_STDBIN_BAD_VERSION;
    }
    if (len < hb) {
        snprintf(why, whylen, "V%d header needs %zu B, have %zu", version, hb, len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    rd_t r = {f + 3};
    n->version = version;
    n->nav_mask = rd_u32(&r);
    if (version >= 3)
        n->ext_nav_mask = rd_u32(&r);
    n->ext_sensor_mask = rd_u32(&r);
    if (version >= 4)
        n->nav_data_size = rd_u16(&r);
    n->telegram_size = rd_u16(&r);
    n->validity_100us = rd_u32(&r);
    n->counter = rd_u32(&r);
    size_t size = n->telegram_size;
    if (size < hb + ROVINS_STDBIN_CHECKSUM_BYTES || size > ROVINS_STDBIN_MAX_BYTES) {
        snprintf(why, whylen, "telegram size %zu B is outside %zu..%d for V%d", size,
                 hb + ROVINS_STDBIN_CHECKSUM_BYTES, ROVINS_STDBIN_MAX_BYTES, version);
        return ROVINS_STDBIN_BAD_SIZE;
    }
    if (len < size) {
        snprintf(why, whylen, "telegram of %zu B, have %zu", size, len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    {
        rd_t c = {f + size - 4};
        uint32_t said = rd_u32(&c), sum = rovins_stdbin_checksum(f, size - 4);
        if (said != sum) {
            snprintf(why, whylen, "checksum: computed 0x%08x, frame says 0x%08x (counter %u)", sum, said, n->counter);
            return ROVINS_STDBIN_BAD_CHECKSUM;
        }
    }

    /* sizes first: a frame whose blocks do not add up is rejected before any block is believed */
    uint32_t masks[3] = {n->nav_mask, version >= 3 ? n->ext_nav_mask : 0, n->ext_sensor_mask};
    size_t sum_blocks = 0, sum_nav = 0;
    int unknown_kind = -1, unknown_bit = -1;
    for (int k = 0; k < 3 && unknown_kind < 0; k++) {
        for (int b = 0; b < 32; b++) {
            if (!(masks[k] & (1u << b)))
                continue;
            size_t bb = rovins_stdbin_block_bytes(k, b);
            if (!bb) {
                unknown_kind = k;
                unknown_bit = b;
                break;
            }
            sum_blocks += bb;
            if (k < 2)
                sum_nav += bb;
        }
    }
    size_t body = size - hb - ROVINS_STDBIN_CHECKSUM_BYTES;
    if (unknown_kind < 0) {
        if (sum_blocks != body) {
            snprintf(why, whylen, "blocks add up to %zu B (header %zu + blocks %zu + checksum 4), telegram size says %zu B",
                     hb + sum_blocks + 4, hb, sum_blocks, size);
            return ROVINS_STDBIN_BAD_SIZE;
        }
        if (version >= 4 && sum_nav != n->nav_data_size) {
            snprintf(why, whylen, "navigation blocks add up to %zu B, navigation data size says %u B",
                     sum_nav, n->nav_data_size);
            return ROVINS_STDBIN_BAD_SIZE;
        }
    } else if (sum_blocks > body) {
        snprintf(why, whylen, "known blocks need %zu B, telegram has %zu B for blocks", sum_blocks, body);
        return ROVINS_STDBIN_BAD_SIZE;
    }

    r.p = f + hb;
    for (int k = 0; k < 3; k++) {
        for (int b = 0; b < 32; b++) {
            if (!(masks[k] & (1u << b)))
                continue;
            if (k == unknown_kind && b == unknown_bit) {
                snprintf(why, whylen, "unknown %s block (bit %d) at offset %zu: the remaining blocks are unknowable",
                         kind_name(k), b, (size_t)(r.p - f));
                return ROVINS_STDBIN_PARTIAL;
            }
            rovins_stdbin_decode_block(k, b, &r, n);
            if (n->nblocks < ROVINS_MAX_BLOCKS)
                n->blocks[n->nblocks++] = rovins_stdbin_block_name(k, b);
        }
    }
    return ROVINS_STDBIN_OK;
}

