/* sb_board: trigger schedule on the disciplined timer, telegrams and the host command set of the sync board. */
#include "sb_board.h"

#include <string.h>

#define NS_PER_S 1000000000LL

static void tx_put(sb_board_t *b, const uint8_t *data, size_t n)
{
    if (b->tx_len + n > SB_TX_BYTES) {
        b->tx_overflows++;   /* the host is not reading: drop the whole frame, never half of it */
        return;
    }
    for (size_t i = 0; i < n; i++)
        b->tx[(b->tx_head + b->tx_len + i) % SB_TX_BYTES] = data[i];
    b->tx_len += n;
}

size_t sb_board_tx(sb_board_t *b, uint8_t *out, size_t max)
{
    size_t n = b->tx_len < max ? b->tx_len : max;
    for (size_t i = 0; i < n; i++)
        out[i] = b->tx[(b->tx_head + i) % SB_TX_BYTES];
    b->tx_head = (b->tx_head + n) % SB_TX_BYTES;
    b->tx_len -= n;
    return n;
}

void sb_board_init(sb_board_t *b, uint32_t timer_nominal_hz)
{
    memset(b, 0, sizeof(*b));
    sb_clock_init(&b->clock, timer_nominal_hz);
    sb_parser_init(&b->rx);
    b->rate_hz = SB_DEFAULT_RATE_HZ;
    b->width_us = SB_DEFAULT_WIDTH_US;
    b->running = 1;
    b->restart_flag = 1;
    tx_put(b, (const uint8_t *)SB_BANNER, sizeof(SB_BANNER) - 1);
}

static int64_t period_ns(const sb_board_t *b) { return NS_PER_S / b->rate_hz; }

static int64_t shift_ns(const sb_board_t *b) { return b->mid_exposure ? (int64_t)b->exposure_us * 500 : 0; }

/* the trigger instant of a grid point, board time (second, ns in [0, 1e9)) */
static void grid_time(const sb_board_t *b, int64_t second, uint32_t index, int64_t *s_out, int64_t *ns_out)
{
    int64_t ns = (int64_t)index * period_ns(b) - shift_ns(b);
    while (ns < 0) {
        ns += NS_PER_S;
        second--;
    }
    *s_out = second;
    *ns_out = ns;
}

/* the first grid point whose trigger lies after board time (second, ns) */
static void schedule_after(sb_board_t *b, int64_t second, int64_t ns)
{
    /* grid point g's trigger is at g - shift: the first with g > (second, ns) + shift */
    int64_t t = ns + shift_ns(b);
    second += t / NS_PER_S;
    t %= NS_PER_S;
    int64_t idx = t / period_ns(b) + 1;
    if (idx >= b->rate_hz) {
        idx = 0;
        second++;
    }
    b->next_second = second;
    b->next_index = (uint32_t)idx;
    b->scheduled = 1;
}

/* the next trigger starts a fresh grid at the next second's edge (start, change of rate or exposure) */
static void schedule_next_second(sb_board_t *b)
{
    int64_t s, ns;
    sb_clock_time_at(&b->clock, b->clock.now, &s, &ns);
    b->next_second = s + 1;
    b->next_index = 0;
    /* with the mid-exposure shift the first trigger lies before that edge: still ahead of now? */
    int64_t ts, tns;
    grid_time(b, b->next_second, 0, &ts, &tns);
    if (sb_clock_ticks_at(&b->clock, ts, tns) <= b->clock.now)
        b->next_second++;
    b->scheduled = 1;
    b->restart_flag = 1;
}

static void advance(sb_board_t *b)
{
    if (++b->next_index >= b->rate_hz) {
        b->next_index = 0;
        b->next_second++;
    }
}

int sb_board_poll(sb_board_t *b, uint32_t timer_now, sb_arm_t *arm)
{
    int64_t now = sb_clock_now(&b->clock, timer_now);
    if (!b->running || b->armed)
        return 0;
    if (!b->scheduled)
        schedule_next_second(b);
    int64_t lead = sb_clock_ticks_for_us(&b->clock, SB_ARM_LEAD_US);
    int64_t margin = sb_clock_ticks_for_us(&b->clock, SB_ARM_MARGIN_US);
    int64_t s, ns, at;
    grid_time(b, b->next_second, b->next_index, &s, &ns);
    at = sb_clock_ticks_at(&b->clock, s, ns);
    if (at - now < margin || at - now > 4 * (int64_t)sb_clock_ticks_per_s(&b->clock)) {
        /* too late for this one (or the model jumped): the first grid point after now + margin */
        int64_t ns_now, s_now;
        sb_clock_time_at(&b->clock, now + margin, &s_now, &ns_now);
        schedule_after(b, s_now, ns_now);
        b->skipped++;
        grid_time(b, b->next_second, b->next_index, &s, &ns);
        at = sb_clock_ticks_at(&b->clock, s, ns);
    }
    if (at - now > lead)
        return 0;
    sb_trigger_t *t = &b->armed_telegram;
    t->seq = b->seq;
    t->second = (uint32_t)(s + b->second_offset);
    t->ns = (uint32_t)ns;
    t->pps_count = b->clock.pps_accepted;
    t->ticks = (uint32_t)at;
    t->flags = (uint8_t)((b->clock.state == SB_CLOCK_LOCKED ? SB_FLAG_LOCKED : 0) |
                         (b->clock.state == SB_CLOCK_HOLDOVER ? SB_FLAG_HOLDOVER : 0) |
                         (b->second_set ? SB_FLAG_SECOND_IS_GPS : 0) | (b->mid_exposure ? SB_FLAG_MID_EXPOSURE : 0) |
                         (b->restart_flag ? SB_FLAG_RESTARTED : 0));
    arm->rise_ticks = (uint32_t)at;
    arm->fall_ticks = (uint32_t)(at + sb_clock_ticks_for_us(&b->clock, b->width_us));
    b->armed = 1;
    return 1;
}

void sb_board_pps(sb_board_t *b, uint32_t capture)
{
    sb_clock_pps(&b->clock, capture);
}

void sb_board_fired(sb_board_t *b)
{
    if (!b->armed)
        return;
    uint8_t frame[SB_FRAME_MAX];
    tx_put(b, frame, sb_encode_trigger(&b->armed_telegram, frame));
    b->armed = 0;
    b->seq++;
    b->triggers++;
    b->restart_flag = 0;
    advance(b);
}

static int rate_ok(uint32_t rate_hz, uint32_t width_us)
{
    return rate_hz >= 1 && rate_hz <= 1000 && NS_PER_S % rate_hz == 0 && (int64_t)width_us * 1000 < NS_PER_S / rate_hz;
}

void sb_board_command(sb_board_t *b, const sb_command_t *cmd, sb_reply_t *r)
{
    uint8_t result = SB_OK;
    uint32_t v = cmd->value;
    b->commands++;
    switch (cmd->cmd) {
    case SB_CMD_PING:
    case SB_CMD_STATUS: break;
    case SB_CMD_START:
        if (!b->running) {
            b->running = 1;
            if (!b->armed)
                schedule_next_second(b);
        }
        break;
    case SB_CMD_STOP: b->running = 0; break;
    case SB_CMD_RATE_HZ:
        if (!rate_ok(v, b->width_us)) {
            result = SB_BAD_VALUE;
            break;
        }
        b->rate_hz = (uint16_t)v;
        b->scheduled = 0;   /* from the next second (scheduled on the next poll, after any armed trigger) */
        break;
    case SB_CMD_WIDTH_US:
        if (v < 1 || v > 65535 || !rate_ok(b->rate_hz, v)) {
            result = SB_BAD_VALUE;
            break;
        }
        b->width_us = (uint16_t)v;
        break;
    case SB_CMD_EXPOSURE_US:
        if (v > 1000000) {
            result = SB_BAD_VALUE;
            break;
        }
        b->exposure_us = v;
        b->scheduled = 0;
        break;
    case SB_CMD_MID_EXPOSURE:
        if (v > 1) {
            result = SB_BAD_VALUE;
            break;
        }
        b->mid_exposure = (int)v;
        b->scheduled = 0;
        break;
    case SB_CMD_SECOND_OFFSET:
        b->second_offset = (int32_t)v;
        b->second_set = 1;
        break;
    default: result = SB_UNKNOWN_COMMAND;
    }
    if (result != SB_OK)
        b->bad_commands++;
    memset(r, 0, sizeof(*r));
    r->cmd = cmd->cmd;
    r->result = result;
    r->state = (uint8_t)b->clock.state;
    r->running = (uint8_t)b->running;
    r->rate_hz = b->rate_hz;
    r->width_us = b->width_us;
    r->exposure_us = b->exposure_us;
    r->second_offset = b->second_offset;
    r->pps_count = b->clock.pps_accepted;
    r->ticks_per_s = sb_clock_ticks_per_s(&b->clock);
}

void sb_board_rx(sb_board_t *b, const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        sb_frame_t f;
        sb_command_t cmd;
        if (sb_parser_feed(&b->rx, data[i], &f) && sb_decode_command(&f, &cmd)) {
            sb_reply_t r;
            uint8_t frame[SB_FRAME_MAX];
            sb_board_command(b, &cmd, &r);
            tx_put(b, frame, sb_encode_reply(&r, frame));
        }
    }
}
