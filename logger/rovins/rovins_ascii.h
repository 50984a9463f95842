/* rovins_ascii: PHINS-standard ASCII sentences ($HEHDT, $PIXSE,...): checksum, fields, bursts into one rovins_nav_t. */
#ifndef ROVINS_ASCII_H
#define ROVINS_ASCII_H

#include "rovins_nav.h"

#ifdef __cplusplus
extern "C" {
#endif

#define ROVINS_ASCII_MAX_LINE 200

enum {
    ROVINS_ASCII_OK = 0,
    ROVINS_ASCII_UNKNOWN = 1,        /* valid checksum, a sentence we do not decode */
    ROVINS_ASCII_BAD_CHECKSUM = -1,
    ROVINS_ASCII_BAD_FORMAT = -2,    /* no '$', no '*hh', or a field that does not parse */
};

/* XOR of the characters between '$' and '*' */
uint8_t rovins_ascii_checksum(const char *body, size_t len);

/*
 * Decodes one sentence (from '$' up to, not including, CR/LF) into nav,
 * adding to what a burst already holds. *kind gets the sentence name
 * ("HEHDT", "ATITUD", ...; static storage). why gets the reason on error.
 */
int rovins_ascii_decode(const char *line, size_t len, rovins_nav_t *nav, const char **kind, char *why, size_t whylen);

typedef void (*rovins_ascii_burst_cb)(void *user, const rovins_nav_t *nav, int64_t t_first_host_ns);
typedef void (*rovins_ascii_reject_cb)(void *user, int status, const char *why);

/*
 * A burst ends when a sentence repeats one already in it, when $HEHDT
 * starts the next, or on rovins_ascii_parser_flush (end of a datagram, end
 * of a file); when gap_ns is set, also when that long passed between two
 * reads. gap_ns is 0 by default: on a loaded host a reader that was not
 * scheduled for a while sees a gap between reads in the middle of a burst,
 * and a time gap split the burst in two (the first half without its TIME__).
 */
typedef struct rovins_ascii_parser {
    char line[ROVINS_ASCII_MAX_LINE + 1];
    size_t len;
    int in_line;
    int64_t gap_ns;                  /* time between reads that ends a burst (default 0: none, see above) */
    int64_t t_last_host_ns;
    int64_t t_first_host_ns;         /* host time of the read that completed the burst's first sentence */
    size_t first_sentence_bytes;     /* its length with CR LF, for its time on the wire */
    rovins_nav_t nav;                /* the burst being assembled */
    uint64_t seen;                   /* sentence kinds in the burst (bit per kind) */
    uint64_t sentences, unknown, checksum_errors, format_errors, bursts, overlong;
    char why[160];
} rovins_ascii_parser_t;

void rovins_ascii_parser_init(rovins_ascii_parser_t *p);
void rovins_ascii_parser_reset(rovins_ascii_parser_t *p);   /* drops a partial line and burst */
void rovins_ascii_parser_push(rovins_ascii_parser_t *p, const uint8_t *data, size_t len, int64_t t_host_ns,
                              rovins_ascii_burst_cb on_burst, rovins_ascii_reject_cb on_reject, void *user);
void rovins_ascii_parser_flush(rovins_ascii_parser_t *p, rovins_ascii_burst_cb on_burst, void *user);

#ifdef __cplusplus
}
#endif
#endif
