/* fuzz_rovins_ascii: any bytes into the PHINS ASCII sentence decoder and burst parser: no crash. */
#include "rovins_ascii.h"

#include <stddef.h>
#include <stdint.h>

static void on_burst(void *user, const rovins_nav_t *nav, int64_t t)
{
    (void)user;
    (void)t;
    if (nav->nblocks < 0 || nav->nblocks > ROVINS_MAX_BLOCKS)
        __builtin_trap();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static rovins_nav_t nav;
    const char *kind;
    char why[160];
    rovins_ascii_decode((const char *)data, size, &nav, &kind, why, sizeof(why));
    static rovins_ascii_parser_t p;
    rovins_ascii_parser_init(&p);
    size_t chunk = size ? (data[0] % 23) + 1 : 1;
    int64_t t = 0;
    for (size_t off = 0; off < size; off += chunk) {
        size_t n = size - off < chunk ? size - off : chunk;
        t += (data[off] & 1) ? 30000000 : 1000;
        rovins_ascii_parser_push(&p, data + off, n, t, on_burst, NULL, NULL);
    }
    rovins_ascii_parser_flush(&p, on_burst, NULL);
    return 0;
}
