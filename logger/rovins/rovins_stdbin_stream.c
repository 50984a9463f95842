/* rovins_stdbin_stream: the resyncing Std Bin stream parser (finds headers in any bytes, delivers whole frames, counts rejects). */
#include "rovins_stdbin.h"

#include <string.h>

/* ---- stream parser ---- */

void rovins_stdbin_parser_init(rovins_stdbin_parser_t *p)
{
    memset(p, 0, sizeof(*p));
}

void rovins_stdbin_parser_reset(rovins_stdbin_parser_t *p)
{
    p->len = 0;
    p->quiet_until = 0;
}

static void discard(rovins_stdbin_parser_t *p, size_t n, int *in_run)
{
    if (n == 0)
        return;
    if (!*in_run) {
        p->resyncs++;
        *in_run = 1;
    }
    p->bytes_discarded += n;
    memmove(p->buf, p->buf + n, p->len - n);
    p->len -= n;
    p->quiet_until = p->quiet_until > n ? p->quiet_until - n : 0;
}

static void consume(rovins_stdbin_parser_t *p, size_t n)
{
    memmove(p->buf, p->buf + n, p->len - n);
    p->len -= n;
    p->quiet_until = p->quiet_until > n ? p->quiet_until - n : 0;
}

/* offset of a later header in the buffer whose whole frame is there with a good checksum, 0 when none */
static size_t later_good_frame(const rovins_stdbin_parser_t *p)
{
    for (size_t j = 1; j + 5 <= p->len; j++) {
        const uint8_t *b = p->buf + j;
        int answer;
        if (b[0] == 'I' && b[1] == 'X')
            answer = 0;
        else if (b[0] == 'A' && b[1] == 'N')
            answer = 1;
        else
            continue;
        size_t hb = answer ? (b[2] >= 3 && b[2] <= 5 ? ROVINS_STDBIN_ANSWER_HEADER_BYTES : 0) : rovins_stdbin_header_bytes(b[2]);
        if (!hb || j + hb > p->len)
            continue;
        size_t off = answer ? 3 : (b[2] == 2 ? 11 : b[2] == 3 ? 15 : 17);
        size_t size = ((size_t)b[off] << 8) | b[off + 1];
        if (size < hb + ROVINS_STDBIN_CHECKSUM_BYTES || j + size > p->len)
            continue;
        uint32_t said = ((uint32_t)b[size - 4] << 24) | ((uint32_t)b[size - 3] << 16) | ((uint32_t)b[size - 2] << 8) | b[size - 1];
        if (said == rovins_stdbin_checksum(b, size - 4))
            return j;
    }
    return 0;
}

/* works on the buffer; 'fed' = bytes of the caller's data in the buffer's tail so far, for end offsets */
static void process(rovins_stdbin_parser_t *p, size_t data_pos, rovins_stdbin_frame_cb on_frame,
                    rovins_stdbin_reject_cb on_reject, void *user)
{
    int in_run = 0;
    for (;;) {
        /* find a header start */
        size_t i = 0;
        while (i + 1 < p->len && !((p->buf[i] == 'I' && p->buf[i + 1] == 'X') || (p->buf[i] == 'A' && p->buf[i + 1] == 'N')))
            i++;
        if (i + 1 >= p->len) {
            /* keep a last byte that may begin a header */
            size_t keep = (p->len > 0 && (p->buf[p->len - 1] == 'I' || p->buf[p->len - 1] == 'A')) ? 1 : 0;
            discard(p, p->len - keep, &in_run);
            return;
        }
        discard(p, i, &in_run);
        if (p->len < 3)
            return;
        int answer = p->buf[0] == 'A';
        int version = p->buf[2];
        size_t hb = answer ? ROVINS_STDBIN_ANSWER_HEADER_BYTES : rovins_stdbin_header_bytes(version);
        if ((answer && (version < 3 || version > 5)) || !hb) {
            discard(p, 1, &in_run);
            continue;
        }
        if (p->len < hb)
            return;
        size_t off = answer ? 3 : (version == 2 ? 11 : version == 3 ? 15 : 17);
        size_t size = ((size_t)p->buf[off] << 8) | p->buf[off + 1];
        size_t min = hb + ROVINS_STDBIN_CHECKSUM_BYTES;
        if (size < min || size > ROVINS_STDBIN_MAX_BYTES) {
            discard(p, 1, &in_run);
            continue;
        }
        if (p->len < size) {
            /* a look-alike header can claim a long frame; a whole good frame later in the buffer proves it false */
            size_t j = later_good_frame(p);
            if (j) {
                discard(p, j, &in_run);
                continue;
            }
            return;
        }
        int real = p->quiet_until == 0;   /* not a look-alike inside a frame already rejected */
        int st = rovins_stdbin_decode(p->buf, size, &p->nav, p->why, sizeof(p->why));
        if (st == ROVINS_STDBIN_BAD_CHECKSUM) {
            if (real) {
                p->checksum_errors++;
                if (on_reject)
                    on_reject(user, st, p->why);
                p->quiet_until = size;
            }
            discard(p, 1, &in_run);
            continue;
        }
        in_run = 0;
        if (st == ROVINS_STDBIN_ANSWER) {
            p->answers++;
            consume(p, size);
            continue;
        }
        if (st == ROVINS_STDBIN_OK || st == ROVINS_STDBIN_PARTIAL) {
            p->frames++;
            if (st == ROVINS_STDBIN_PARTIAL) {
                p->partial++;
                if (on_reject)
                    on_reject(user, st, p->why);
            }
            size_t end = data_pos - (p->len - size);
            consume(p, size);
            p->quiet_until = 0;
            if (on_frame)
                on_frame(user, &p->nav, st, end);
            continue;
        }
        /* checksum good but the content is inconsistent: the frame is whole, so skip it all */
        p->size_errors++;
        if (on_reject)
            on_reject(user, st, p->why);
        consume(p, size);
    }
}

void rovins_stdbin_parser_push(rovins_stdbin_parser_t *p, const uint8_t *data, size_t len,
                               rovins_stdbin_frame_cb on_frame, rovins_stdbin_reject_cb on_reject, void *user)
{
    size_t pos = 0;
    while (pos < len) {
        size_t space = sizeof(p->buf) - p->len;
        size_t n = len - pos < space ? len - pos : space;
        memcpy(p->buf + p->len, data + pos, n);
        p->len += n;
        pos += n;
        process(p, pos, on_frame, on_reject, user);
    }
}
