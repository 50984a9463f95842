/* dmu11_parser: Silicon Sensing DMU-11 68-byte frames: decode, encode (for simulators and tests), resync. */
#ifndef DMU11_PARSER_H
#define DMU11_PARSER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define DMU11_FRAME_BYTES 68
#define DMU11_HEADER 0x55AA

/* one frame, in the device's own units */
typedef struct dmu11_sample {
    uint16_t counter;            /* message counter, wraps at 65536 */
    float rate_dps[3];           /* x, y, z angular rate, deg/s */
    float accel_g[3];            /* x, y, z specific force, g */
    float aux_voltage_v;
    float temperature_c;         /* average IMU temperature, degC */
    float dtheta_deg[3];         /* x, y, z delta-angle, deg */
    float dvel_m_s[3];           /* x, y, z delta-velocity, m/s */
    uint16_t startup_flags;
    uint16_t operation_flags;
    uint16_t bit_flags;
} dmu11_sample_t;

enum { DMU11_OK = 0, DMU11_BAD_HEADER = -1, DMU11_BAD_CHECKSUM = -2 };

int  dmu11_frame_decode(const uint8_t frame[DMU11_FRAME_BYTES], dmu11_sample_t *out);
void dmu11_frame_encode(const dmu11_sample_t *s, uint8_t frame[DMU11_FRAME_BYTES]);

typedef void (*dmu11_sample_cb)(void *user, const dmu11_sample_t *s, size_t end_offset);

/* a streaming parser: never loses a good frame next to a bad one */
typedef struct dmu11_parser {
    uint8_t buf[4 * DMU11_FRAME_BYTES];
    size_t len;
    int synced;                  /* the last bytes consumed were a good frame */
    uint64_t frames;             /* good frames */
    uint64_t checksum_errors;    /* candidate frames with a header and a bad checksum */
    uint64_t resyncs;            /* runs of bytes discarded while searching for a header */
    uint64_t bytes_discarded;
} dmu11_parser_t;

void dmu11_parser_init(dmu11_parser_t *p);
/* feeds bytes; calls cb for every good frame, with the offset in data just past its last byte */
void dmu11_parser_push(dmu11_parser_t *p, const uint8_t *data, size_t len, dmu11_sample_cb cb, void *user);

#ifdef __cplusplus
}
#endif
#endif
