/* fuzz_rovins_stdbin: any bytes into the Std Bin frame decoder and the stream parser, in odd chunks: no crash. */
#include "rovins_stdbin.h"

#include <stddef.h>
#include <stdint.h>

static void on_frame(void *user, const rovins_nav_t *nav, int status, size_t end)
{
    size_t *len = user;
    if (end > *len || nav->nblocks > ROVINS_MAX_BLOCKS || (status != 0 && status != 1))
        __builtin_trap();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static rovins_nav_t nav;
    char why[160];
    rovins_stdbin_decode(data, size, &nav, why, sizeof(why));
    static rovins_stdbin_parser_t p;
    rovins_stdbin_parser_init(&p);
    size_t chunk = size ? (data[0] % 37) + 1 : 1;
    for (size_t off = 0; off < size; off += chunk) {
        size_t n = size - off < chunk ? size - off : chunk;
        rovins_stdbin_parser_push(&p, data + off, n, on_frame, NULL, &n);
    }
    return 0;
}
