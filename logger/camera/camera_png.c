/* camera_png: grey PNG (8 or 16 bits) of a camera frame with libpng, written into a growing memory buffer. */
#include "camera_png.h"

#include "camera_frames.h"

#include <png.h>

#include <stdlib.h>
#include <string.h>

typedef struct png_sink {
    uint8_t *buf;
    size_t len, cap;
    int oom;
} png_sink_t;

static void png_sink_write(png_structp png, png_bytep data, png_size_t len)
{
    png_sink_t *s = png_get_io_ptr(png);
    if (s->oom)
        return;
    if (s->len + len > s->cap) {
        size_t cap = s->cap ? s->cap * 2 : 1 << 20;
        while (cap < s->len + len)
            cap *= 2;
        uint8_t *nb = realloc(s->buf, cap);
        if (!nb) {
            s->oom = 1;
            return;
        }
        s->buf = nb;
        s->cap = cap;
    }
    memcpy(s->buf + s->len, data, len);
    s->len += len;
}

static void png_sink_flush(png_structp png) { (void)png; }

/* libpng writes w x h grey rows (bits 8 or 16, big-endian samples) into the sink; 0 ok (own frame for setjmp) */
static int png_write_gray(png_sink_t *sink, const uint8_t *rows, int w, int h, int bits, int level)
{
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!info) {
        png_destroy_write_struct(&png, NULL);
        return -1;
    }
    if (setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        return -1;
    }
    png_set_write_fn(png, sink, png_sink_write, png_sink_flush);
    png_set_compression_level(png, level);
    png_set_filter(png, 0, PNG_FILTER_SUB);
    png_set_IHDR(png, info, (png_uint_32)w, (png_uint_32)h, bits, PNG_COLOR_TYPE_GRAY, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    size_t row_bytes = (size_t)w * (size_t)(bits / 8);
    for (int y = 0; y < h; y++)
        png_write_row(png, (png_const_bytep)(rows + (size_t)y * row_bytes));
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    return 0;
}

int camera_png_encode(camera_png_t *e, const uint8_t *data, size_t size, int w, int h, const char *pixel_format,
                      int level, const uint8_t **png, size_t *png_len)
{
    if (w <= 0 || h <= 0 || !pixel_format)
        return -1;
    int bits = 8;
    size_t npix = (size_t)w * (size_t)h;
    const uint8_t *rows8 = data;
    int packed = strcmp(pixel_format, "Mono12Packed") == 0;
    if (strcmp(pixel_format, "Mono8") == 0) {
        if (size < npix)
            return -1;
    } else if (packed || strcmp(pixel_format, "Mono10") == 0 || strcmp(pixel_format, "Mono12") == 0 ||
               strcmp(pixel_format, "Mono16") == 0) {
        bits = 16;
        if (e->unpack_cap < npix) {
            free(e->unpack);
            e->unpack = malloc(npix * 2);
            e->unpack_cap = e->unpack ? npix : 0;
            if (!e->unpack)
                return -1;
        }
        if (packed) {
            if (camera_unpack_mono12packed(data, size, e->unpack, npix) != npix)
                return -1;
        } else {
            if (size < npix * 2)
                return -1;
            memcpy(e->unpack, data, npix * 2);
        }
        for (size_t i = 0; i < npix; i++)  /* PNG samples are big-endian */
            e->unpack[i] = (uint16_t)((e->unpack[i] >> 8) | (e->unpack[i] << 8));
        rows8 = (const uint8_t *)e->unpack;
    } else {
        return -1;
    }
    png_sink_t sink = {.buf = e->out, .cap = e->out_cap};
    int rc = png_write_gray(&sink, rows8, w, h, bits, level);
    e->out = sink.buf;
    e->out_cap = sink.cap;
    if (rc != 0 || sink.oom)
        return -1;
    *png = sink.buf;
    *png_len = sink.len;
    return 0;
}

void camera_png_free(camera_png_t *e)
{
    free(e->out);
    free(e->unpack);
    memset(e, 0, sizeof(*e));
}
