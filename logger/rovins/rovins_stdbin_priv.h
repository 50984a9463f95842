/* rovins_stdbin_priv.h: what the Std Bin files share inside the parser library: the big-endian reader and the block decoder. */
#ifndef ROVINS_STDBIN_PRIV_H
#define ROVINS_STDBIN_PRIV_H

#include "rovins_stdbin.h"

#include <string.h>

/* ---- big-endian reader ---- */

typedef struct rd {
    const uint8_t *p;
} rd_t;

static inline uint8_t rd_u8(rd_t *r) { return *r->p++; }
static inline uint16_t rd_u16(rd_t *r)
{
    uint16_t v = (uint16_t)((r->p[0] << 8) | r->p[1]);
    r->p += 2;
    return v;
}
static inline uint32_t rd_u32(rd_t *r)
{
    uint32_t v = ((uint32_t)r->p[0] << 24) | ((uint32_t)r->p[1] << 16) | ((uint32_t)r->p[2] << 8) | r->p[3];
    r->p += 4;
    return v;
}
static inline float rd_f32(rd_t *r)
{
    uint32_t u = rd_u32(r);
    float f;
    memcpy(&f, &u, sizeof(f));
    return f;
}
static inline double rd_f64(rd_t *r)
{
    uint64_t hi = rd_u32(r), lo = rd_u32(r);
    uint64_t u = (hi << 32) | lo;
    double d;
    memcpy(&d, &u, sizeof(d));
    return d;
}
static inline void rd_f32n(rd_t *r, float *out, int n)
{
    for (int i = 0; i < n; i++)
        out[i] = rd_f32(r);
}
static inline void rd_text(rd_t *r, char *out, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t c = rd_u8(r);
        out[i] = (c >= 0x20 && c < 0x7f) ? (char)c : (c == 0 ? '\0' : '?');
    }
    out[n] = '\0';
}

/* decodes the block of this mask kind and bit at r (its size already checked) into n and advances r past it */
void rovins_stdbin_decode_block(int mask_kind, int bit, rd_t *r, rovins_nav_t *n);

#endif
