/* libFuzzer target: the sync board's frame parser (host side, rigsync-trigger) and the board's command input on any
   bytes: never a crash, never a frame that fails its own checks. */
#include "sb_board.h"
#include "sb_crc.h"
#include "sb_proto.h"

#include <stddef.h>
#include <stdint.h>
#include <string.h>

static sb_board_t board;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sb_parser_t p;
    sb_parser_init(&p);
    for (size_t i = 0; i < size; i++) {
        sb_frame_t f;
        if (sb_parser_feed(&p, data[i], &f)) {
            /* an accepted frame re-encodes to the same bytes (its CRC was right) */
            sb_trigger_t t;
            sb_command_t c;
            sb_reply_t r;
            uint8_t buf[SB_FRAME_MAX];
            size_t n = 0;
            if (sb_decode_trigger(&f, &t))
                n = sb_encode_trigger(&t, buf);
            else if (sb_decode_command(&f, &c))
                n = sb_encode_command(&c, buf);
            else if (sb_decode_reply(&f, &r))
                n = sb_encode_reply(&r, buf);
            else
                __builtin_trap();
            if (n != SB_HEADER_LEN + f.len + SB_CRC_LEN || memcmp(buf + SB_HEADER_LEN, f.payload, f.len) != 0)
                __builtin_trap();
        }
        if (p.len > sizeof(p.buf))
            __builtin_trap();
    }
    /* the board takes the same bytes as commands: whatever they set, it keeps running sanely */
    sb_board_init(&board, 84000000u);
    sb_arm_t arm;
    sb_board_poll(&board, 1000u, &arm);
    sb_board_rx(&board, data, size);
    for (uint32_t k = 0; k < 50; k++)
        if (sb_board_poll(&board, 1000u + k * 8400000u, &arm))
            sb_board_fired(&board);
    uint8_t out[256];
    while (sb_board_tx(&board, out, sizeof(out)) > 0) {
    }
    return 0;
}
