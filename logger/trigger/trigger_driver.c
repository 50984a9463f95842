/* trigger_driver: rigsync-trigger, the sync board's telegrams (firmware/core/sb_proto.h) to trigger_t on TRIGGER,
   and the board's configuration from the command line (rate, pulse width, exposure, mid-exposure). */
#include "rs_log.h"
#include "rs_serial.h"
#include "rs_service.h"
#include "sb_proto.h"

#include "rigsync_trigger_t.h"

#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define NS_PER_S 1000000000LL
#define TRIGGER_DEFAULT_BAUD 115200

/*
 * Time of a trigger: the board's own, once it is LOCKED to PPS and its seconds are GPS seconds (the telegram's
 * SECOND_IS_GPS flag): t_ns = second * 1e9 + ns exactly, sync LOCKED (HOLDOVER when the board says so). The
 * board counts seconds from power-up; the service labels them: at the first LOCKED telegram while the host's
 * time base (PPS on LCM) is LOCKED, the GPS second of the edge is the one nearest to (host GPS time of the
 * telegram's arrival - its ns into the second), and SECOND_OFFSET tells the board (checked again every
 * telegram: a board that lost the offset, say after a reset, is told again). Until then, t_ns is the arrival
 * on the host base less the telegram's wire time (sync of the host time base).
 */
typedef struct trigger_state {
    rs_service_t *svc;
    const char *port_path;
    int baud;
    rs_serial_t *port;
    sb_parser_t parser;
    /* configuration to send at open (0 / unset: leave the board's) */
    int64_t rate_hz, width_us, exposure_us;
    int have_exposure, mid_exposure, stop;
    /* board */
    sb_reply_t last_reply;
    int have_reply;
    int64_t last_seq;          /* unwrapped, -1 before the first telegram */
    uint32_t last_seq_raw;
    int64_t ticks_hi;          /* unwrap of the 32-bit timer */
    uint32_t last_ticks;
    int have_ticks;
    int64_t offset_sent_at_ns; /* host time the last SECOND_OFFSET went out, 0: never */
    int32_t offset_sent;
    uint8_t last_flags;
    /* counters */
    int64_t telegrams, replies, refused, commands_sent, board_resets;
    uint64_t last_crc, last_bad, last_resyncs;
} trigger_state_t;

static const rs_option_t trigger_options[] = {
    {"port", "PATH", "serial port of the sync board (required)"},
    {"baud", "N", "baud rate (default 115200)"},
    {"rate", "HZ", "trigger rate, Hz, dividing the second (the board's default: 10)"},
    {"width-us", "N", "trigger pulse width, us (the board's default: 1000)"},
    {"exposure-us", "N", "the camera's exposure, us (for --mid-exposure)"},
    {"mid-exposure", NULL, "fire exposure/2 early so that the middle of the exposure lies on the PPS grid"},
    {"stop", NULL, "tell the board to stop triggering (and report only)"},
    {NULL, NULL, NULL},
};

static int parse_int(const char *name, const char *v, int64_t lo, int64_t hi, int64_t *out)
{
    char *end = NULL;
    errno = 0;
    long long x = strtoll(v ? v : "", &end, 10);
    if (!v || !*v || *end || errno || x < lo || x > hi) {
        fprintf(stderr, "rigsync-trigger: --%s wants a whole number in %lld .. %lld, not '%s'\n", name,
                (long long)lo, (long long)hi, v ? v : "");
        return -1;
    }
    *out = x;
    return 0;
}

static int trigger_option(rs_service_t *svc, void *state, const char *name, const char *value)
{
    trigger_state_t *st = state;
    (void)svc;
    int64_t v;
    if (strcmp(name, "port") == 0) {
        st->port_path = value;
        return 0;
    }
    if (strcmp(name, "baud") == 0) {
        if (parse_int(name, value, 1200, 4000000, &v))
            return -1;
        st->baud = (int)v;
        return 0;
    }
    if (strcmp(name, "rate") == 0) {
        if (parse_int(name, value, 1, 1000, &v))
            return -1;
        if (NS_PER_S % v != 0) {
            fprintf(stderr, "rigsync-trigger: --rate %lld does not divide the second (1, 2, 4, 5, 8, 10, 20, 25, ...)\n",
                    (long long)v);
            return -1;
        }
        st->rate_hz = v;
        return 0;
    }
    if (strcmp(name, "width-us") == 0)
        return parse_int(name, value, 1, 65535, &st->width_us);
    if (strcmp(name, "exposure-us") == 0) {
        st->have_exposure = 1;
        return parse_int(name, value, 0, 1000000, &st->exposure_us);
    }
    if (strcmp(name, "mid-exposure") == 0) {
        st->mid_exposure = 1;
        return 0;
    }
    if (strcmp(name, "stop") == 0) {
        st->stop = 1;
        return 0;
    }
    return -1;
}

static int trigger_init(rs_service_t *svc, void *state)
{
    trigger_state_t *st = state;
    st->svc = svc;
    if (!st->port_path) {
        fprintf(stderr, "rigsync-trigger: --port PATH is required (the sync board's serial port)\n");
        return 2;
    }
    if (!st->baud)
        st->baud = TRIGGER_DEFAULT_BAUD;
    if (st->mid_exposure && !st->have_exposure) {
        fprintf(stderr, "rigsync-trigger: --mid-exposure needs --exposure-us\n");
        return 2;
    }
    sb_parser_init(&st->parser);
    st->last_seq = -1;
    return 0;
}

static void send_command(trigger_state_t *st, uint8_t cmd, uint32_t value)
{
    if (!st->port)
        return;
    uint8_t buf[SB_FRAME_MAX];
    sb_command_t c = {.cmd = cmd, .value = value};
    size_t n = sb_encode_command(&c, buf);
    ssize_t w = write(rs_serial_fd(st->port), buf, n);
    if (w != (ssize_t)n)
        rs_log_warn("sync board %s: command %u not written (%s)", st->port_path, cmd,
                    w < 0 ? strerror(errno) : "short write");
    else
        st->commands_sent++;
}

static const char *cmd_name(uint8_t cmd)
{
    static const char *names[] = {"?", "PING", "START", "STOP", "RATE_HZ", "WIDTH_US", "EXPOSURE_US",
                                  "MID_EXPOSURE", "SECOND_OFFSET", "STATUS"};
    return cmd < sizeof(names) / sizeof(names[0]) ? names[cmd] : "?";
}

/* host time base -> the GPS second of a board edge ns into its second, from the telegram's arrival */
static int label_second(trigger_state_t *st, int64_t t_edge_host_ns, uint32_t ns, int64_t *gps_second)
{
    int64_t g;
    double sigma;
    int sync = rs_timebase_map(rs_service_timebase(st->svc), t_edge_host_ns, &g, &sigma);
    if (sync != RIGSYNC_HEADER_T_SYNC_LOCKED)
        return 0;
    int64_t start = g - (int64_t)ns;   /* the GPS instant of the second's edge, roughly */
    *gps_second = (start + NS_PER_S / 2) / NS_PER_S;
    return 1;
}

static void on_telegram(trigger_state_t *st, const sb_trigger_t *t, int64_t t_host_ns)
{
    rs_service_t *svc = st->svc;
    rs_counters_t *cnt = rs_service_counters(svc);
    st->telegrams++;
    /* sequence: strictly increasing u32; a step back means the board restarted */
    int64_t seq;
    if (st->last_seq < 0) {
        seq = t->seq;
    } else {
        uint32_t step = t->seq - st->last_seq_raw;
        if (step == 0 || step > 0x80000000u) {
            st->board_resets++;
            rs_log_warn("sync board %s: sequence went from %u to %u: the board restarted", st->port_path,
                        st->last_seq_raw, t->seq);
            seq = st->last_seq + 1;   /* ours goes on: never a seq twice */
            st->have_ticks = 0;
            st->offset_sent_at_ns = 0;
        } else {
            seq = st->last_seq + step;
            if (step > 1)
                cnt->dropped += step - 1;   /* telegrams lost on the link */
        }
    }
    st->last_seq = seq;
    st->last_seq_raw = t->seq;
    if (!st->have_ticks) {
        st->ticks_hi = 0;
        st->have_ticks = 1;
    } else if (t->ticks < st->last_ticks) {
        st->ticks_hi += 1LL << 32;
    }
    st->last_ticks = t->ticks;

    rigsync_trigger_t m;
    memset(&m, 0, sizeof(m));
    int64_t wire = rs_serial_wire_ns(SB_HEADER_LEN + SB_TRIGGER_PAYLOAD + SB_CRC_LEN, st->baud);
    int locked = (t->flags & (SB_FLAG_LOCKED | SB_FLAG_HOLDOVER)) != 0;
    int gps = (t->flags & SB_FLAG_SECOND_IS_GPS) != 0;
    int64_t second = t->second, label;
    if (locked && label_second(st, t_host_ns - wire, t->ns, &label) && (!gps || label != second)) {
        /* the board's seconds are not (or no longer) GPS seconds: board second + offset = GPS second */
        int32_t board_offset = gps ? (st->offset_sent_at_ns ? st->offset_sent : st->last_reply.second_offset) : 0;
        int32_t offset = (int32_t)(board_offset + (label - second));
        if (st->offset_sent_at_ns == 0 || t_host_ns - st->offset_sent_at_ns > 2 * NS_PER_S) {
            send_command(st, SB_CMD_SECOND_OFFSET, (uint32_t)offset);
            st->offset_sent = offset;
            st->offset_sent_at_ns = t_host_ns;
            rs_log_info("sync board %s: its second %lld is GPS second %lld: second offset %d sent", st->port_path,
                        (long long)second - board_offset, (long long)label, offset);
        }
        second = label;
        gps = 1;
    }
    m.header.t_host_ns = t_host_ns;
    m.header.t_dev = st->ticks_hi + t->ticks;
    if (locked && gps) {
        m.header.seq = rs_service_next_seq(svc);
        m.header.t_ns = second * NS_PER_S + (int64_t)t->ns;
        m.header.sync = (t->flags & SB_FLAG_HOLDOVER) ? RIGSYNC_HEADER_T_SYNC_HOLDOVER : RIGSYNC_HEADER_T_SYNC_LOCKED;
        m.header.t_sigma_ns = (t->flags & SB_FLAG_HOLDOVER) ? 10000.0f : 300.0f;
    } else {
        /* not on GPS: the host's estimate of the edge (arrival less the telegram's time on the wire) */
        rs_service_stamp_host(svc, st->ticks_hi + t->ticks, t_host_ns, t_host_ns - wire, &m.header);
    }
    m.trigger_seq = seq;
    m.pps_count = t->pps_count;
    m.offset_from_pps_ns = (int32_t)t->ns;
    m.rate_hz = st->have_reply ? (float)st->last_reply.rate_hz : (st->rate_hz > 0 ? (float)st->rate_hz : 0.0f);
    st->last_flags = t->flags;
    rigsync_trigger_t_publish(rs_service_lcm(svc), rs_service_channel(svc), &m);
    cnt->samples++;
}

static void on_reply(trigger_state_t *st, const sb_reply_t *r)
{
    st->replies++;
    st->last_reply = *r;
    st->have_reply = 1;
    if (r->result != SB_OK) {
        st->refused++;
        rs_log_error("sync board %s refused %s: %s", st->port_path, cmd_name(r->cmd),
                     r->result == SB_BAD_VALUE ? "bad value" : "unknown command");
    }
}

static void on_port(rs_service_t *svc, int fd, short revents, void *user)
{
    trigger_state_t *st = user;
    (void)fd;
    (void)revents;
    uint8_t buf[512];
    int64_t t_host_ns;
    ssize_t n = rs_serial_read(st->port, buf, sizeof(buf), &t_host_ns);
    if (n < 0) {
        rs_service_device_lost(svc, "the sync board's port went away");
        return;
    }
    rs_service_counters(svc)->bytes += n;
    for (ssize_t i = 0; i < n; i++) {
        sb_frame_t f;
        if (!sb_parser_feed(&st->parser, buf[i], &f))
            continue;
        sb_trigger_t t;
        sb_reply_t r;
        if (sb_decode_trigger(&f, &t))
            on_telegram(st, &t, t_host_ns);
        else if (sb_decode_reply(&f, &r))
            on_reply(st, &r);
        else
            rs_service_counters(svc)->errors++;   /* a command echoed back? not from a board */
    }
    rs_counters_t *c = rs_service_counters(svc);
    c->checksum_errors += (int64_t)(st->parser.crc_errors - st->last_crc);
    c->errors += (int64_t)(st->parser.bad_headers - st->last_bad);
    c->resyncs += (int64_t)(st->parser.resyncs - st->last_resyncs);
    st->last_crc = st->parser.crc_errors;
    st->last_bad = st->parser.bad_headers;
    st->last_resyncs = st->parser.resyncs;
}

static int trigger_open(rs_service_t *svc, void *state, char *err, size_t errlen)
{
    trigger_state_t *st = state;
    st->port = rs_serial_open(st->port_path, st->baud, err, errlen);
    if (!st->port) /* a path that is no serial port is an error at start-up (the core exits 1), not a retry */
        return rs_serial_not_a_port(st->port_path) ? RS_OPEN_FATAL : RS_OPEN_RETRY;
    if (rs_service_add_fd(svc, rs_serial_fd(st->port), on_port, st) != 0) {
        snprintf(err, errlen, "cannot watch %s", st->port_path);
        rs_serial_close(st->port);
        st->port = NULL;
        return RS_OPEN_RETRY;
    }
    rs_service_set_device(svc, st->port_path);
    /* a partial frame from before a loss must not join bytes from after it */
    st->parser.len = 0;
    st->offset_sent_at_ns = 0;
    /* the configuration (the rate before the width: a width is checked against the period), then the state;
     * each command is answered */
    if (st->have_exposure) {
        send_command(st, SB_CMD_EXPOSURE_US, (uint32_t)st->exposure_us);
        send_command(st, SB_CMD_MID_EXPOSURE, (uint32_t)st->mid_exposure);
    }
    if (st->rate_hz > 0)
        send_command(st, SB_CMD_RATE_HZ, (uint32_t)st->rate_hz);
    if (st->width_us > 0)
        send_command(st, SB_CMD_WIDTH_US, (uint32_t)st->width_us);
    send_command(st, st->stop ? SB_CMD_STOP : SB_CMD_START, 0);
    send_command(st, SB_CMD_STATUS, 0);
    return RS_OPEN_OK;
}

static void trigger_close(rs_service_t *svc, void *state)
{
    trigger_state_t *st = state;
    if (!st->port)
        return;
    rs_service_remove_fd(svc, rs_serial_fd(st->port));
    rs_serial_close(st->port);
    st->port = NULL;
}

static void trigger_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    trigger_state_t *st = state;
    static const char *states[] = {"FREE", "LOCKED", "HOLDOVER"};
    const char *bs = st->have_reply && st->last_reply.state <= 2 ? states[st->last_reply.state] : "unknown";
    snprintf(status, len, "board %s, %u Hz, %lld telegrams, last seq %lld%s", bs,
             st->have_reply ? st->last_reply.rate_hz : 0u, (long long)st->telegrams, (long long)st->last_seq,
             (st->last_flags & SB_FLAG_SECOND_IS_GPS) ? ", GPS seconds" : "");
    rs_service_health_extra(svc, "telegrams", st->telegrams);
    rs_service_health_extra(svc, "replies", st->replies);
    rs_service_health_extra(svc, "refused_commands", st->refused);
    rs_service_health_extra(svc, "board_resets", st->board_resets);
    rs_service_health_extra(svc, "board_state", st->have_reply ? st->last_reply.state : -1);
    rs_service_health_extra(svc, "board_pps_count", st->have_reply ? st->last_reply.pps_count : 0);
    rs_service_health_extra(svc, "board_ticks_per_s", st->have_reply ? st->last_reply.ticks_per_s : 0);
    rs_service_health_extra(svc, "gps_seconds", (st->last_flags & SB_FLAG_SECOND_IS_GPS) != 0);
    /* the status reply keeps board_state and its counters fresh */
    send_command(st, SB_CMD_STATUS, 0);
}

const rs_driver_t trigger_driver = {
    .name = "trigger",
    .summary = "The rigsync sync board: a telegram per camera trigger (GPS time, sequence) to trigger_t messages.",
    .default_channel = "TRIGGER",
    .inputs = 0,
    .options = trigger_options,
    .state_size = sizeof(trigger_state_t),
    .option = trigger_option,
    .init = trigger_init,
    .open = trigger_open,
    .close = trigger_close,
    .health = trigger_health,
};
