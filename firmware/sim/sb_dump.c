/* sb_dump: prints a sync board byte stream (file or stdin) as text: its banner lines and every decoded frame. */
#include "sb_proto.h"

#include <stdio.h>
#include <string.h>

int main(int argc, char **argv)
{
    FILE *in = stdin;
    if (argc > 1 && strcmp(argv[1], "-") != 0) {
        in = fopen(argv[1], "rb");
        if (!in) {
            fprintf(stderr, "sb_dump: cannot open %s\n", argv[1]);
            return 2;
        }
    }
    sb_parser_t p;
    sb_parser_init(&p);
    char text[256];
    size_t tn = 0;
    int c;
    while ((c = fgetc(in)) != EOF) {
        /* printable runs outside frames are the banner (or noise): shown as text lines */
        if (p.len == 0 && (c == '\n' || c == '\r' || (c >= 32 && c < 127 && c != SB_MAGIC0))) {
            if (c == '\n' || c == '\r') {
                if (tn > 0)
                    printf("text %.*s\n", (int)tn, text);
                tn = 0;
            } else if (tn < sizeof(text)) {
                text[tn++] = (char)c;
            }
        }
        sb_frame_t f;
        if (!sb_parser_feed(&p, (uint8_t)c, &f))
            continue;
        sb_trigger_t t;
        sb_command_t cmd;
        sb_reply_t r;
        if (sb_decode_trigger(&f, &t))
            printf("trigger seq %u second %u ns %u pps %u ticks %u flags 0x%02x\n", t.seq, t.second, t.ns,
                   t.pps_count, t.ticks, t.flags);
        else if (sb_decode_command(&f, &cmd))
            printf("command %u value %u\n", cmd.cmd, cmd.value);
        else if (sb_decode_reply(&f, &r))
            printf("reply cmd %u result %u state %u running %u rate %u width %u exposure %u offset %d pps %u "
                   "ticks_per_s %u\n", r.cmd, r.result, r.state, r.running, r.rate_hz, r.width_us, r.exposure_us,
                   r.second_offset, r.pps_count, r.ticks_per_s);
    }
    printf("frames %llu crc_errors %llu bad_headers %llu skipped_bytes %llu\n", (unsigned long long)p.frames,
           (unsigned long long)p.crc_errors, (unsigned long long)p.bad_headers, (unsigned long long)p.skipped_bytes);
    return 0;
}
