/* sb_proto: the sync board's wire format (trigger telegrams, host commands, replies) and a resyncing parser. */
#ifndef SB_PROTO_H
#define SB_PROTO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Every frame, both directions, little-endian:
 *
 *   offset  size  field
 *   0       2     magic 0xA5 0x5C
 *   2       1     version (SB_PROTO_VERSION)
 *   3       1     type: 'T' trigger telegram, 'C' command (host -> board), 'R' reply (board -> host)
 *   4       1     payload length L (fixed per type)
 *   5       L     payload
 *   5+L     4     CRC-32 (sb_crc.h) of bytes 0 .. 4+L
 *
 * Anything between frames (the ASCII banner the board prints at reset, line noise) is skipped by the parser,
 * which resynchronises on the magic. One implementation: the firmware encodes with it, the host parses with it.
 */
#define SB_MAGIC0 0xA5u
#define SB_MAGIC1 0x5Cu
#define SB_PROTO_VERSION 1u
#define SB_HEADER_LEN 5u
#define SB_CRC_LEN 4u
#define SB_PAYLOAD_MAX 32u
#define SB_FRAME_MAX (SB_HEADER_LEN + SB_PAYLOAD_MAX + SB_CRC_LEN)

enum { SB_TYPE_TRIGGER = 'T', SB_TYPE_COMMAND = 'C', SB_TYPE_REPLY = 'R' };

/* trigger telegram flags */
enum {
    SB_FLAG_LOCKED = 1u << 0,       /* the timer was disciplined by PPS at this trigger */
    SB_FLAG_HOLDOVER = 1u << 1,     /* PPS was lost: the time is extrapolated at the last measured rate */
    SB_FLAG_SECOND_IS_GPS = 1u << 2,/* the host has set the second offset: second is the GPS second */
    SB_FLAG_MID_EXPOSURE = 1u << 3, /* the trigger fired exposure/2 early so that mid-exposure lies on the grid */
    SB_FLAG_RESTARTED = 1u << 4,    /* first trigger after power-up, start or a change of rate/exposure */
};

/* 'T': one per trigger fired, right after its rising edge (21 bytes of payload) */
typedef struct sb_trigger {
    uint32_t seq;          /* +1 per trigger fired since power-up, never reset (stop/start, holdover) */
    uint32_t second;       /* second of the rising edge: board count of PPS seconds + the host's offset */
    uint32_t ns;           /* ns into that second of the rising edge (0 .. 999999999) */
    uint32_t pps_count;    /* PPS edges accepted since power-up */
    uint32_t ticks;        /* board timer at the rising edge (free-running, wraps) */
    uint8_t  flags;        /* SB_FLAG_* */
} sb_trigger_t;
#define SB_TRIGGER_PAYLOAD 21u

/* 'C': host -> board (5 bytes of payload) */
enum {
    SB_CMD_PING = 1,        /* value ignored; the reply carries the state */
    SB_CMD_START = 2,       /* triggers from the next PPS second on */
    SB_CMD_STOP = 3,
    SB_CMD_RATE_HZ = 4,     /* value: triggers per second, divides 1e9, 1 .. 1000 */
    SB_CMD_WIDTH_US = 5,    /* value: trigger pulse width, 1 .. 65535 us, less than the period */
    SB_CMD_EXPOSURE_US = 6, /* value: exposure, 0 .. 1000000 us; with MID_EXPOSURE the trigger fires exposure/2 early */
    SB_CMD_MID_EXPOSURE = 7,/* value: 0 trigger on the grid, 1 mid-exposure on the grid */
    SB_CMD_SECOND_OFFSET = 8,/* value (int32): added to the board's second count (board second + offset = GPS) */
    SB_CMD_STATUS = 9,      /* like PING */
};
typedef struct sb_command {
    uint8_t  cmd;          /* SB_CMD_* */
    uint32_t value;
} sb_command_t;
#define SB_COMMAND_PAYLOAD 5u

/* 'R': board -> host, one per command (24 bytes of payload) */
enum { SB_OK = 0, SB_BAD_VALUE = 1, SB_UNKNOWN_COMMAND = 2 };
enum { SB_STATE_FREE = 0, SB_STATE_LOCKED = 1, SB_STATE_HOLDOVER = 2 };  /* = header_t SYNC_* */
typedef struct sb_reply {
    uint8_t  cmd;          /* the command answered */
    uint8_t  result;       /* SB_OK, SB_BAD_VALUE, SB_UNKNOWN_COMMAND */
    uint8_t  state;        /* SB_STATE_* of the timer discipline */
    uint8_t  running;      /* triggering */
    uint16_t rate_hz;
    uint16_t width_us;
    uint32_t exposure_us;
    int32_t  second_offset;
    uint32_t pps_count;
    uint32_t ticks_per_s;  /* the timer's measured rate, ticks per PPS second */
} sb_reply_t;
#define SB_REPLY_PAYLOAD 24u

/* encoders: write the whole frame into out (at least SB_FRAME_MAX bytes), return its length */
size_t sb_encode_trigger(const sb_trigger_t *t, uint8_t *out);
size_t sb_encode_command(const sb_command_t *c, uint8_t *out);
size_t sb_encode_reply(const sb_reply_t *r, uint8_t *out);

/* a frame the parser accepted: type and payload (CRC checked, version and length right for the type) */
typedef struct sb_frame {
    uint8_t type;
    uint8_t len;
    uint8_t payload[SB_PAYLOAD_MAX];
} sb_frame_t;

/* decoders of an accepted frame's payload: 1 when the frame is of that type, else 0 */
int sb_decode_trigger(const sb_frame_t *f, sb_trigger_t *t);
int sb_decode_command(const sb_frame_t *f, sb_command_t *c);
int sb_decode_reply(const sb_frame_t *f, sb_reply_t *r);

/*
 * Byte-stream parser: feed bytes, get frames. A frame whose version, type/length or CRC is wrong is dropped
 * and the search for the magic restarts at the byte after the rejected frame's first byte, so a frame that
 * began inside the bad one is still found. Never reads past its buffer, whatever the bytes.
 */
typedef struct sb_parser {
    uint8_t  buf[SB_FRAME_MAX];
    size_t   len;
    uint64_t frames;        /* frames accepted */
    uint64_t crc_errors;    /* frames dropped for their CRC */
    uint64_t bad_headers;   /* frames dropped for their version, type or length */
    uint64_t resyncs;       /* times bytes were skipped to find a magic */
    uint64_t skipped_bytes; /* bytes that were not part of an accepted frame */
} sb_parser_t;

void sb_parser_init(sb_parser_t *p);
/* feeds one byte: 1 and *out filled when a frame completes, else 0 */
int sb_parser_feed(sb_parser_t *p, uint8_t byte, sb_frame_t *out);

/* the payload length each type must have, 0 for an unknown type */
size_t sb_payload_len(uint8_t type);

#ifdef __cplusplus
}
#endif
#endif
