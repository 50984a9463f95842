/* libFuzzer target: the fifo edge source's line parser (one CLOCK_MONOTONIC ns stamp per line), the input cut
 * into reads of the sizes its first bytes give, as a pipe delivers it. */
#include <stdint.h>
#include <string.h>

#include "pps_edge.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 2)
        return 0;
    pps_fifo_lines_t l;
    memset(&l, 0, sizeof(l));
    const int max = 1 + data[0] % 16;
    size_t chunk = 1 + data[1] % 64;
    data += 2;
    size -= 2;
    int64_t edges[16];
    while (size > 0) {
        size_t n = size < chunk ? size : chunk;
        int got = pps_fifo_lines_feed(&l, (const char *)data, n, edges, max);
        if (got < 0 || got > max || l.len >= sizeof(l.line))
            __builtin_trap();
        for (int i = 0; i < got; i++)
            if (edges[i] <= 0)
                __builtin_trap(); /* only positive stamps come out */
        data += n;
        size -= n;
        chunk = 1 + (chunk * 7) % 97;
    }
    return 0;
}
