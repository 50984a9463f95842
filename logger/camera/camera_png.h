/* camera_png: lossless grey PNG encoding of Mono8/10/12/12Packed/16 frames into a reused buffer (no Aravis). */
#ifndef CAMERA_PNG_H
#define CAMERA_PNG_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* the encoder's buffers, kept across frames (zero-initialise; camera_png_free at the end) */
typedef struct camera_png {
    uint8_t *out;              /* the PNG file of the last frame */
    size_t out_cap;
    uint16_t *unpack;          /* 16-bit samples of the last deep frame */
    size_t unpack_cap;         /* pixels */
} camera_png_t;

/*
 * Encodes a w x h frame laid out as pixel_format (GenICam name: Mono8 -> 8-bit grey, Mono10/Mono12/Mono16
 * little-endian 16-bit words and Mono12Packed -> 16-bit grey) at zlib level 0..9. Returns 0 with *png and *png_len
 * pointing into the encoder's buffer (valid until the next call), -1 for another format, a short frame or no
 * memory.
 */
int camera_png_encode(camera_png_t *e, const uint8_t *data, size_t size, int w, int h, const char *pixel_format,
                      int level, const uint8_t **png, size_t *png_len);

void camera_png_free(camera_png_t *e);

#ifdef __cplusplus
}
#endif
#endif
