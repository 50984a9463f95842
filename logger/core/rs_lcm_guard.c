/* rs_lcm_guard: layout checks before LCM's generated C decoders (see rs_lcm_guard.h). */
#include "rs_lcm_guard.h"

#include <string.h>

static int32_t be32(const unsigned char *p)
{
    return (int32_t)((uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]);
}

int rs_pps_decode_guarded(const void *buf, int len, rigsync_pps_t *out)
{
    /* pps_t's one variable field is its last, the string source: the fixed part, its length, its bytes + NUL */
    static int fixed = -1;
    if (fixed < 0) {
        rigsync_pps_t empty;
        memset(&empty, 0, sizeof(empty));
        empty.source = (char *)"";
        fixed = rigsync_pps_t_encoded_size(&empty) - 5; /* less the string's length word and its NUL */
    }
    const unsigned char *b = buf;
    if (!b || len < fixed + 5)
        return -1;
    const int32_t slen = be32(b + fixed);
    if (slen != len - fixed - 4 || b[len - 1] != 0 || memchr(b + fixed + 4, 0, (size_t)slen) != b + len - 1)
        return -1;
    memset(out, 0, sizeof(*out));
    if (rigsync_pps_t_decode(buf, 0, len, out) != len) {
        rigsync_pps_t_decode_cleanup(out);
        return -1;
    }
    return 0;
}
