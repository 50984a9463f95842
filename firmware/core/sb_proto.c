/* sb_proto: encoding, decoding and the resynchronising byte parser of the sync board's frames. */
#include "sb_proto.h"

#include "sb_crc.h"

#include <string.h>

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

size_t sb_payload_len(uint8_t type)
{
    switch (type) {
    case SB_TYPE_TRIGGER: return SB_TRIGGER_PAYLOAD;
    case SB_TYPE_COMMAND: return SB_COMMAND_PAYLOAD;
    case SB_TYPE_REPLY: return SB_REPLY_PAYLOAD;
    default: return 0;
    }
}

/* header + payload (already at out + SB_HEADER_LEN) + CRC */
static size_t finish(uint8_t *out, uint8_t type, size_t len)
{
    out[0] = SB_MAGIC0;
    out[1] = SB_MAGIC1;
    out[2] = SB_PROTO_VERSION;
    out[3] = type;
    out[4] = (uint8_t)len;
    put_u32(out + SB_HEADER_LEN + len, sb_crc32(out, SB_HEADER_LEN + len));
    return SB_HEADER_LEN + len + SB_CRC_LEN;
}

size_t sb_encode_trigger(const sb_trigger_t *t, uint8_t *out)
{
    uint8_t *p = out + SB_HEADER_LEN;
    put_u32(p + 0, t->seq);
    put_u32(p + 4, t->second);
    put_u32(p + 8, t->ns);
    put_u32(p + 12, t->pps_count);
    put_u32(p + 16, t->ticks);
    p[20] = t->flags;
    return finish(out, SB_TYPE_TRIGGER, SB_TRIGGER_PAYLOAD);
}

size_t sb_encode_command(const sb_command_t *c, uint8_t *out)
{
    uint8_t *p = out + SB_HEADER_LEN;
    p[0] = c->cmd;
    put_u32(p + 1, c->value);
    return finish(out, SB_TYPE_COMMAND, SB_COMMAND_PAYLOAD);
}

size_t sb_encode_reply(const sb_reply_t *r, uint8_t *out)
{
    uint8_t *p = out + SB_HEADER_LEN;
    p[0] = r->cmd;
    p[1] = r->result;
    p[2] = r->state;
    p[3] = r->running;
    put_u16(p + 4, r->rate_hz);
    put_u16(p + 6, r->width_us);
    put_u32(p + 8, r->exposure_us);
    put_u32(p + 12, (uint32_t)r->second_offset);
    put_u32(p + 16, r->pps_count);
    put_u32(p + 20, r->ticks_per_s);
    return finish(out, SB_TYPE_REPLY, SB_REPLY_PAYLOAD);
}

int sb_decode_trigger(const sb_frame_t *f, sb_trigger_t *t)
{
    if (f->type != SB_TYPE_TRIGGER || f->len != SB_TRIGGER_PAYLOAD)
        return 0;
    const uint8_t *p = f->payload;
    t->seq = get_u32(p + 0);
    t->second = get_u32(p + 4);
    t->ns = get_u32(p + 8);
    t->pps_count = get_u32(p + 12);
    t->ticks = get_u32(p + 16);
    t->flags = p[20];
    return 1;
}

int sb_decode_command(const sb_frame_t *f, sb_command_t *c)
{
    if (f->type != SB_TYPE_COMMAND || f->len != SB_COMMAND_PAYLOAD)
        return 0;
    c->cmd = f->payload[0];
    c->value = get_u32(f->payload + 1);
    return 1;
}

int sb_decode_reply(const sb_frame_t *f, sb_reply_t *r)
{
    if (f->type != SB_TYPE_REPLY || f->len != SB_REPLY_PAYLOAD)
        return 0;
    const uint8_t *p = f->payload;
    r->cmd = p[0];
    r->result = p[1];
    r->state = p[2];
    r->running = p[3];
    r->rate_hz = get_u16(p + 4);
    r->width_us = get_u16(p + 6);
    r->exposure_us = get_u32(p + 8);
    r->second_offset = (int32_t)get_u32(p + 12);
    r->pps_count = get_u32(p + 16);
    r->ticks_per_s = get_u32(p + 20);
    return 1;
}

void sb_parser_init(sb_parser_t *p)
{
    memset(p, 0, sizeof(*p));
}

/* drops the first byte of the buffer and everything up to the next possible magic */
static void parser_resync(sb_parser_t *p)
{
    size_t i = 1;
    while (i < p->len && !(p->buf[i] == SB_MAGIC0 && (i + 1 == p->len || p->buf[i + 1] == SB_MAGIC1)))
        i++;
    p->skipped_bytes += i;
    p->resyncs++;
    memmove(p->buf, p->buf + i, p->len - i);
    p->len -= i;
}

/*
 * Checks the buffered bytes from the start: 1 a whole good frame (filled in *out, buffer emptied of it),
 * 0 need more bytes, -1 the buffer cannot start a frame (resync).
 */
static int parser_check(sb_parser_t *p, sb_frame_t *out)
{
    if (p->len >= 1 && p->buf[0] != SB_MAGIC0)
        return -1;
    if (p->len >= 2 && p->buf[1] != SB_MAGIC1)
        return -1;
    if (p->len >= 5) {
        size_t want = sb_payload_len(p->buf[3]);
        if (p->buf[2] != SB_PROTO_VERSION || want == 0 || p->buf[4] != want) {
            p->bad_headers++;
            return -1;
        }
        size_t total = SB_HEADER_LEN + want + SB_CRC_LEN;
        if (p->len < total)
            return 0;
        if (sb_crc32(p->buf, SB_HEADER_LEN + want) != get_u32(p->buf + SB_HEADER_LEN + want)) {
            p->crc_errors++;
            return -1;
        }
        out->type = p->buf[3];
        out->len = (uint8_t)want;
        memcpy(out->payload, p->buf + SB_HEADER_LEN, want);
        p->frames++;
        /* bytes after it (found behind a rejected frame) stay for the next call */
        memmove(p->buf, p->buf + total, p->len - total);
        p->len -= total;
        return 1;
    }
    return 0;
}

int sb_parser_feed(sb_parser_t *p, uint8_t byte, sb_frame_t *out)
{
    if (p->len >= sizeof(p->buf))   /* cannot happen (a frame completes or fails by then); keeps the bound */
        parser_resync(p);
    p->buf[p->len++] = byte;
    for (;;) {
        int r = parser_check(p, out);
        if (r >= 0)
            return r;
        /* the bytes after the bad start may hold a complete frame already: look again after the resync */
        parser_resync(p);
        if (p->len == 0)
            return 0;
    }
}
