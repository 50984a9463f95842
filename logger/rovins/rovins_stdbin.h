/* rovins_stdbin: iXblue Std Bin (V2..V5) navigation telegrams: frame decode with size checks, and a resyncing stream parser. */
#ifndef ROVINS_STDBIN_H
#define ROVINS_STDBIN_H

#include "rovins_nav.h"

#ifdef __cplusplus
extern "C" {
#endif

#define ROVINS_STDBIN_MAX_BYTES 2048   /* larger than any telegram the block table allows */
#define ROVINS_STDBIN_CHECKSUM_BYTES 4
#define ROVINS_STDBIN_ANSWER_HEADER_BYTES 5

enum {
    ROVINS_STDBIN_OK = 0,
    ROVINS_STDBIN_PARTIAL = 1,        /* header and the blocks before an unknown one decoded; the rest unknowable */
    ROVINS_STDBIN_ANSWER = 2,         /* a valid 'A','N' answer frame (no navigation data) */
    ROVINS_STDBIN_BAD_HEADER = -1,
    ROVINS_STDBIN_BAD_VERSION = -2,
    ROVINS_STDBIN_TRUNCATED = -3,     /* fewer bytes than the telegram size says */
    ROVINS_STDBIN_BAD_CHECKSUM = -4,
    ROVINS_STDBIN_BAD_SIZE = -5,      /* the blocks do not add up to the telegram (or nav-data) size */
};

/* header size of a navigation telegram of this version, 0 when the version is not 2..5 */
size_t rovins_stdbin_header_bytes(int version);

/* plain byte sum of data[0..len) as the trailing u32 carries it */
uint32_t rovins_stdbin_checksum(const uint8_t *data, size_t len);

/*
 * Decodes one whole frame of len bytes (len must be at least the telegram
 * size). Returns a ROVINS_STDBIN_* code; on anything but OK, why gets a
 * reason naming the offset and the numbers involved.
 */
int rovins_stdbin_decode(const uint8_t *frame, size_t len, rovins_nav_t *out, char *why, size_t whylen);

/* name of a block ("attitude_heading", "ext.gnss1", ...), NULL when the protocol defines no such bit */
const char *rovins_stdbin_block_name(int mask_kind, int bit);
enum { ROVINS_MASK_NAV = 0, ROVINS_MASK_EXT_NAV = 1, ROVINS_MASK_EXT_SENSOR = 2 };
/* size in bytes of a block, 0 when unknown */
size_t rovins_stdbin_block_bytes(int mask_kind, int bit);

/* a frame the stream parser rejected or could only partly decode */
typedef void (*rovins_stdbin_frame_cb)(void *user, const rovins_nav_t *nav, int status, size_t end_offset);
typedef void (*rovins_stdbin_reject_cb)(void *user, int status, const char *why);

typedef struct rovins_stdbin_parser {
    uint8_t buf[2 * ROVINS_STDBIN_MAX_BYTES];
    size_t len;
    size_t quiet_until;              /* candidates starting before this offset are inside a rejected frame */
    uint64_t frames;                 /* navigation frames delivered (OK or PARTIAL) */
    uint64_t partial;                /* of which PARTIAL */
    uint64_t answers;                /* 'A','N' answer frames */
    uint64_t checksum_errors;        /* frames with a good header and a bad checksum */
    uint64_t size_errors;            /* frames whose blocks do not add up */
    uint64_t resyncs;                /* runs of bytes discarded while searching for a header */
    uint64_t bytes_discarded;
    rovins_nav_t nav;                /* scratch for the last decode */
    char why[160];                   /* reason of the last rejection */
} rovins_stdbin_parser_t;

void rovins_stdbin_parser_init(rovins_stdbin_parser_t *p);
void rovins_stdbin_parser_reset(rovins_stdbin_parser_t *p);   /* drops a partial frame */
/*
 * Feeds bytes; calls on_frame for every navigation frame that decodes (OK or
 * PARTIAL, with the offset in data just past it) and on_reject (may be NULL)
 * for every candidate rejected with a reason.
 */
void rovins_stdbin_parser_push(rovins_stdbin_parser_t *p, const uint8_t *data, size_t len,
                               rovins_stdbin_frame_cb on_frame, rovins_stdbin_reject_cb on_reject, void *user);

#ifdef __cplusplus
}
#endif
#endif
