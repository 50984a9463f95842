/* libFuzzer target: the DMU-11 stream parser on any bytes, split at fuzzer-chosen points. */
#include "dmu11_parser.h"

#include <stddef.h>
#include <stdint.h>

static void sink(void *user, const dmu11_sample_t *s, size_t end)
{
    (void)end;
    *(volatile uint16_t *)user = s->counter;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    dmu11_parser_t p;
    dmu11_parser_init(&p);
    volatile uint16_t last = 0;
    size_t i = 0;
    /* the first byte picks the chunk size, so frames split across reads get explored */
    size_t chunk = size ? (size_t)data[0] % 97 + 1 : 1;
    while (i < size) {
        size_t n = size - i < chunk ? size - i : chunk;
        dmu11_parser_push(&p, data + i, n, sink, (void *)&last);
        if (p.len >= sizeof(p.buf))
            __builtin_trap();
        i += n;
    }
    return 0;
}
