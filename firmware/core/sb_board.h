/* sb_board: the sync board's logic (trigger schedule on the PPS grid, telegrams, host commands); plain C. */
#ifndef SB_BOARD_H
#define SB_BOARD_H

#include "sb_clock.h"
#include "sb_proto.h"

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Everything the board does but touch hardware. A port (firmware/port/stm32f4) or a simulator (firmware/sim)
 * calls it from its main loop and interrupts:
 *
 *   sb_board_poll(timer now)   often (every few ms at least, every 25 s at the very least): returns a trigger
 *                              to arm when the next one is less than SB_ARM_LEAD_US away; the port programs its
 *                              output compare to raise the trigger line at rise_ticks and drop it at fall_ticks
 *   sb_board_pps(capture)      the PPS edge's input capture
 *   sb_board_fired()           the armed trigger's rising edge happened: its telegram is queued
 *   sb_board_rx(bytes)         bytes from the host (commands); replies are queued
 *   sb_board_tx(buffer)        bytes to send to the host (banner, telegrams, replies)
 *
 * Schedule: N triggers a second (N divides 1e9), the first of each second on the PPS edge (ns 0 of the
 * board's second), the k-th at k * 1e9 / N ns; with mid-exposure on, each fires exposure / 2 early so that
 * the middle of the exposure lies on the grid. A trigger is armed from the model at most SB_ARM_LEAD_US
 * before it, so the latest PPS correction is in it. A grid point that is already too close or past (the
 * model jumped at lock) is skipped. START begins at the next second's edge; a change of rate, exposure or
 * mid-exposure takes effect at the next second. The sequence goes on across stop/start and holdover.
 * The board starts triggering at power-up at SB_DEFAULT_RATE_HZ.
 */
#define SB_BANNER "rigsync sync board, protocol 1\r\n"
#define SB_DEFAULT_RATE_HZ 10u
#define SB_DEFAULT_WIDTH_US 1000u
#define SB_ARM_LEAD_US 10000u      /* arm a trigger this long before it */
#define SB_ARM_MARGIN_US 20u       /* closer than this to now: too late to arm, skipped */
#define SB_TX_BYTES 1024u

typedef struct sb_arm {
    uint32_t rise_ticks;    /* timer value at which the trigger line goes high */
    uint32_t fall_ticks;    /* and low again */
} sb_arm_t;

typedef struct sb_board {
    sb_clock_t clock;
    /* configuration */
    uint16_t rate_hz;
    uint16_t width_us;
    uint32_t exposure_us;
    int      mid_exposure;
    int32_t  second_offset;
    int      second_set;
    int      running;
    /* schedule */
    uint32_t seq;             /* of the next trigger */
    int      scheduled;       /* next_second/next_index are valid */
    int64_t  next_second;     /* grid point of the next trigger: board second and index in it */
    uint32_t next_index;
    int      restart_flag;    /* the next trigger is the first after power-up, start or a change */
    int      armed;
    sb_trigger_t armed_telegram;
    /* host link */
    sb_parser_t rx;
    uint8_t  tx[SB_TX_BYTES];
    size_t   tx_head, tx_len;
    /* counters */
    uint32_t triggers, skipped, tx_overflows, commands, bad_commands;
} sb_board_t;

void sb_board_init(sb_board_t *b, uint32_t timer_nominal_hz);
int sb_board_poll(sb_board_t *b, uint32_t timer_now, sb_arm_t *arm);
void sb_board_pps(sb_board_t *b, uint32_t capture);
void sb_board_fired(sb_board_t *b);
void sb_board_rx(sb_board_t *b, const uint8_t *data, size_t n);
size_t sb_board_tx(sb_board_t *b, uint8_t *out, size_t max);
/* runs one command (what sb_board_rx does for each command frame), fills the reply */
void sb_board_command(sb_board_t *b, const sb_command_t *cmd, sb_reply_t *reply);

#ifdef __cplusplus
}
#endif
#endif
