/* dmu11_parser: DMU-11 frame decoding and a resynchronising stream parser. */
#include "dmu11_parser.h"

#include <string.h>

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)((p[0] << 8) | p[1]);
}

static float get_f32(const uint8_t *p)
{
    uint32_t u = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
    float f;
    memcpy(&f, &u, sizeof(f));
    return f;
}

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

static void put_f32(uint8_t *p, float f)
{
    uint32_t u;
    memcpy(&u, &f, sizeof(u));
    p[0] = (uint8_t)(u >> 24);
    p[1] = (uint8_t)(u >> 16);
    p[2] = (uint8_t)(u >> 8);
    p[3] = (uint8_t)u;
}

static uint16_t sum_words(const uint8_t *frame, int nwords)
{
    uint16_t sum = 0;
    for (int i = 0; i < nwords; i++)
        sum = (uint16_t)(sum + get_u16(frame + 2 * i));
    return sum;
}

int dmu11_frame_decode(const uint8_t frame[DMU11_FRAME_BYTES], dmu11_sample_t *s)
{
    if (get_u16(frame) != DMU11_HEADER)
        return DMU11_BAD_HEADER;
    if (sum_words(frame, 34) != 0)
        return DMU11_BAD_CHECKSUM;
    s->counter = get_u16(frame + 2);
    for (int i = 0; i < 3; i++) {
        s->rate_dps[i] = get_f32(frame + 4 + 8 * i);     /* words 2-3, 6-7, 10-11 */
        s->accel_g[i] = get_f32(frame + 8 + 8 * i);      /* words 4-5, 8-9, 12-13 */
        s->dtheta_deg[i] = get_f32(frame + 36 + 8 * i);  /* words 18-19, 22-23, 26-27 */
        s->dvel_m_s[i] = get_f32(frame + 40 + 8 * i);    /* words 20-21, 24-25, 28-29 */
    }
    s->aux_voltage_v = get_f32(frame + 28);              /* words 14-15 */
    s->temperature_c = get_f32(frame + 32);              /* words 16-17 */
    s->startup_flags = get_u16(frame + 60);              /* word 30 */
    s->operation_flags = get_u16(frame + 62);            /* word 31 */
    s->bit_flags = get_u16(frame + 64);                  /* word 32 */
    return DMU11_OK;
}

void dmu11_frame_encode(const dmu11_sample_t *s, uint8_t frame[DMU11_FRAME_BYTES])
{
    put_u16(frame, DMU11_HEADER);
    put_u16(frame + 2, s->counter);
    for (int i = 0; i < 3; i++) {
        put_f32(frame + 4 + 8 * i, s->rate_dps[i]);
        put_f32(frame + 8 + 8 * i, s->accel_g[i]);
        put_f32(frame + 36 + 8 * i, s->dtheta_deg[i]);
        put_f32(frame + 40 + 8 * i, s->dvel_m_s[i]);
    }
    put_f32(frame + 28, s->aux_voltage_v);
    put_f32(frame + 32, s->temperature_c);
    put_u16(frame + 60, s->startup_flags);
    put_u16(frame + 62, s->operation_flags);
    put_u16(frame + 64, s->bit_flags);
    put_u16(frame + 66, (uint16_t)(0u - sum_words(frame, 33)));
}

void dmu11_parser_init(dmu11_parser_t *p)
{
    memset(p, 0, sizeof(*p));
}

static void discard(dmu11_parser_t *p, size_t n)
{
    if (n == 0)
        return;
    if (p->synced || p->frames == 0)
        p->resyncs++;
    p->synced = 0;
    p->bytes_discarded += n;
    memmove(p->buf, p->buf + n, p->len - n);
    p->len -= n;
}

void dmu11_parser_push(dmu11_parser_t *p, const uint8_t *data, size_t len, dmu11_sample_cb cb, void *user)
{
    size_t used = 0;
    while (used < len) {
        size_t room = sizeof(p->buf) - p->len;
        size_t take = len - used < room ? len - used : room;
        memcpy(p->buf + p->len, data + used, take);
        p->len += take;
        used += take;
        for (;;) {
            /* find a header */
            size_t i = 0;
            while (i + 1 < p->len && !(p->buf[i] == 0x55 && p->buf[i + 1] == 0xAA))
                i++;
            if (i + 1 >= p->len && !(p->len > 0 && p->buf[p->len - 1] == 0x55 && i == p->len - 1))
                i = p->len;     /* no header start at all */
            discard(p, i);
            if (p->len < DMU11_FRAME_BYTES)
                break;
            dmu11_sample_t s;
            if (dmu11_frame_decode(p->buf, &s) == DMU11_OK) {
                p->frames++;
                p->synced = 1;
                memmove(p->buf, p->buf + DMU11_FRAME_BYTES, p->len - DMU11_FRAME_BYTES);
                p->len -= DMU11_FRAME_BYTES;
                /* bytes of this push still in the buffer come after the frame's end */
                if (cb)
                    cb(user, &s, used - p->len);
            } else {
                /* bad checksum: the header may be a coincidence; look again one byte on */
                p->checksum_errors++;
                discard(p, 1);
            }
        }
    }
}
