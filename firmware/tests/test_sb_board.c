/* test_sb_board: the sync board's core on a simulated crystal and PPS: trigger phase vs true GPS time, sequence,
   holdover, missing and spurious pulses, stop/start, mid-exposure shift, commands. */
#include "sb_board.h"
#include "sb_proto.h"
#include "sb_sim.h"
#include "sb_test.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define S 1000000000LL
#define MS 1000000LL
#define TIMER_HZ 84000000.0   /* the STM32F4 port's TIM2 */

/* what the host saw of one trigger, with the simulator's truth beside it */
typedef struct seen {
    sb_trigger_t tel;
    double t_true_ns;      /* true rising edge */
    double err_ns;         /* true - reported, whole seconds of label offset removed */
    int64_t offset_s;      /* the board's second label minus the true second */
} seen_t;

typedef struct host {
    sb_parser_t p;
    seen_t *seen;
    size_t n, cap;
    uint64_t replies;
    sb_reply_t last_reply;
    int banner;
} host_t;

static void host_drain(host_t *h, sb_sim_t *s)
{
    uint8_t buf[512];
    size_t n;
    while ((n = sb_board_tx(&s->board, buf, sizeof(buf))) > 0)
        for (size_t i = 0; i < n; i++) {
            sb_frame_t f;
            if (h->p.frames == 0 && h->p.skipped_bytes == 0 && buf[i] == 'r')
                h->banner = 1;
            if (!sb_parser_feed(&h->p, buf[i], &f))
                continue;
            sb_trigger_t t;
            if (sb_decode_trigger(&f, &t)) {
                if (h->n == h->cap) {
                    h->cap = h->cap ? 2 * h->cap : 1024;
                    h->seen = realloc(h->seen, h->cap * sizeof(seen_t));
                }
                seen_t *e = &h->seen[h->n++];
                e->tel = t;
                e->t_true_ns = NAN;
                if (sb_sim_fired_time(s, t.seq, &e->t_true_ns)) {
                    double reported = (double)t.second * 1e9 + (double)t.ns;
                    double d = e->t_true_ns - reported;
                    e->offset_s = -(int64_t)llround(d / 1e9);
                    e->err_ns = d + (double)e->offset_s * 1e9;
                }
            } else if (sb_decode_reply(&f, &h->last_reply)) {
                h->replies++;
            }
        }
}

/* runs the world and the host together, 1 ms polls */
static void run(host_t *h, sb_sim_t *s, int64_t until_ns)
{
    while (s->t_ns < until_ns) {
        int64_t step = s->t_ns + 100 * MS < until_ns ? s->t_ns + 100 * MS : until_ns;
        sb_sim_run_until(s, step, MS);
        host_drain(h, s);
    }
}

static void command(host_t *h, sb_sim_t *s, uint8_t cmd, uint32_t value)
{
    uint8_t buf[SB_FRAME_MAX];
    sb_command_t c = {.cmd = cmd, .value = value};
    size_t n = sb_encode_command(&c, buf);
    uint64_t before = h->replies;
    sb_board_rx(&s->board, buf, n);
    host_drain(h, s);
    SB_CHECK(h->replies == before + 1 && h->last_reply.cmd == cmd, "no reply to command %u", cmd);
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void phase_stats(const char *what, const double *v, size_t n, double *p99, double *max)
{
    double *a = malloc((n ? n : 1) * sizeof(double));
    for (size_t i = 0; i < n; i++)
        a[i] = fabs(v[i]);
    qsort(a, n, sizeof(double), cmp_double);
    *p99 = n ? a[(size_t)floor(0.99 * (double)(n - 1))] : 0;
    *max = n ? a[n - 1] : 0;
    printf("  %s: %zu triggers, |phase error| p99 %.0f ns, max %.0f ns\n", what, n, *p99, *max);
    free(a);
}

/* +-30 ppm crystals with 1 ppm of slow wander, 50 ns PPS jitter, 3 % missing and 0.03/s spurious pulses, a 40 s
   PPS outage, a stop/start: 15 minutes of 10 Hz triggers per crystal */
static void trigger_phase_within_1us_of_gps_after_lock_on_a_wandering_crystal(void)
{
    static const double ppm[] = {-30.0, -12.5, 0.0, 17.0, 30.0};
    size_t nlocked_all = 0, cap = 0;
    double *errs = NULL, hold_max = 0;
    for (size_t x = 0; x < sizeof(ppm) / sizeof(ppm[0]); x++) {
        static sb_sim_t s;
        sb_sim_init(&s, 1000 + x, TIMER_HZ, ppm[x], 1.0);
        s.p_missing = 0.03;
        s.spurious_per_s = 0.03;
        s.outage_from_s = 400;
        s.outage_until_s = 440;
        host_t h;
        memset(&h, 0, sizeof(h));
        sb_parser_init(&h.p);
        run(&h, &s, 300 * S);
        command(&h, &s, SB_CMD_STOP, 0);
        run(&h, &s, 305 * S + 300 * MS);
        command(&h, &s, SB_CMD_START, 0);
        run(&h, &s, 900 * S);
        SB_CHECK(h.banner, "no banner before the first frame");
        int64_t offset = 0;
        int have_offset = 0, ordered = 1, start_on_edge = 0;
        size_t locked = 0, holdover = 0;
        int loud = 0;
        for (size_t i = 0; i < h.n; i++) {
            seen_t *e = &h.seen[i];
            if (i > 0 && e->tel.seq != h.seen[i - 1].tel.seq + 1)
                ordered = 0;
            if (isnan(e->t_true_ns))
                continue;
            if (e->tel.flags & SB_FLAG_LOCKED) {
                if (!have_offset) {
                    offset = e->offset_s;
                    have_offset = 1;
                }
                SB_CHECK(e->offset_s == offset, "crystal %g ppm: seq %u labelled %lld s off the truth, not %lld",
                         ppm[x], e->tel.seq, (long long)e->offset_s, (long long)offset);
                if (nlocked_all == cap) {
                    cap = cap ? 2 * cap : 8192;
                    errs = realloc(errs, cap * sizeof(double));
                }
                errs[nlocked_all++] = e->err_ns;
                locked++;
                if (fabs(e->err_ns) >= 1000.0 && ++loud <= 5)
            SB_CHECK(fabs(e->err_ns) < 1000.0, "crystal %g ppm: seq %u at true %.3f s off GPS by %.0f ns", ppm[x],
                         e->tel.seq, e->t_true_ns / 1e9, e->err_ns);
            }
            if (e->tel.flags & SB_FLAG_HOLDOVER) {
                holdover++;
                if (fabs(e->err_ns) > hold_max)
                    hold_max = fabs(e->err_ns);
            }
            if ((e->tel.flags & SB_FLAG_RESTARTED) && e->t_true_ns > 305 * S)
                start_on_edge = e->tel.ns == 0 && e->t_true_ns < 307 * S;
        }
        SB_CHECK(ordered, "crystal %g ppm: sequence not +1 per telegram", ppm[x]);
        SB_CHECK(start_on_edge, "crystal %g ppm: the first trigger after START is not on the next PPS edge", ppm[x]);
        /* 10 Hz for 900 s less the 5 s stopped, the holdover flagged for the 40 s outage (less the 1.5 s grace) */
        SB_CHECK(h.n >= 8900 && h.n <= 8960, "crystal %g ppm: %zu telegrams", ppm[x], h.n);
        SB_CHECK(holdover >= 380 && holdover <= 800, "crystal %g ppm: %zu holdover triggers", ppm[x], holdover);
        printf("  crystal %+5.1f ppm: PPS accepted %u, spurious rejected %u (%llu emitted), missing %u, holdovers %u\n",
               ppm[x], s.board.clock.pps_accepted, s.board.clock.pps_rejected,
               (unsigned long long)s.pps_spurious_emitted, s.board.clock.pps_missing, s.board.clock.holdovers);
        SB_CHECK(s.board.clock.pps_rejected > 0 && s.board.clock.pps_missing > 0 && s.board.clock.holdovers >= 1,
                 "crystal %g ppm: rejected %u missing %u holdovers %u", ppm[x], s.board.clock.pps_rejected,
                 s.board.clock.pps_missing, s.board.clock.holdovers);
        (void)locked;
        free(h.seen);
    }
    double p99, max;
    phase_stats("locked, 5 crystals", errs, nlocked_all, &p99, &max);
    printf("  holdover (40 s without PPS): max |phase error| %.0f ns\n", hold_max);
    SB_CHECK(max < 1000.0, "max phase error %.0f ns", max);
    free(errs);
}

static void mid_exposure_shift_puts_the_middle_of_the_exposure_on_the_grid(void)
{
    static sb_sim_t s;
    sb_sim_init(&s, 7, TIMER_HZ, 21.0, 1.0);
    host_t h;
    memset(&h, 0, sizeof(h));
    sb_parser_init(&h.p);
    run(&h, &s, 10 * S);
    command(&h, &s, SB_CMD_RATE_HZ, 20);
    command(&h, &s, SB_CMD_EXPOSURE_US, 2000);
    command(&h, &s, SB_CMD_MID_EXPOSURE, 1);
    SB_CHECK(h.last_reply.result == SB_OK && h.last_reply.rate_hz == 20 && h.last_reply.exposure_us == 2000, "reply");
    size_t from = h.n;
    run(&h, &s, 40 * S);
    size_t shifted = 0;
    double worst = 0;
    for (size_t i = from; i < h.n; i++) {
        seen_t *e = &h.seen[i];
        if (!(e->tel.flags & SB_FLAG_MID_EXPOSURE))
            continue;
        shifted++;
        /* trigger + exposure/2 on the 20 Hz grid of true GPS time */
        double mid = e->t_true_ns + 1e6;
        double off = fmod(mid, 5e7);
        if (off > 2.5e7)
            off -= 5e7;
        if (fabs(off) > worst)
            worst = fabs(off);
        SB_CHECK((e->tel.ns + 1000000u) % 50000000u == 0, "telegram ns %u is not 1 ms before the grid", e->tel.ns);
    }
    SB_CHECK(shifted > 500, "%zu shifted triggers", shifted);
    SB_CHECK(worst < 1000.0, "mid-exposure off the grid by %.0f ns", worst);
    free(h.seen);
}

static void commands_are_checked_and_answered(void)
{
    static sb_sim_t s;
    sb_sim_init(&s, 9, TIMER_HZ, -5.0, 0.5);
    host_t h;
    memset(&h, 0, sizeof(h));
    sb_parser_init(&h.p);
    run(&h, &s, 5 * S);
    command(&h, &s, SB_CMD_RATE_HZ, 7);   /* does not divide the second */
    SB_CHECK(h.last_reply.result == SB_BAD_VALUE && h.last_reply.rate_hz == 10, "rate 7 accepted");
    command(&h, &s, SB_CMD_WIDTH_US, 200000);   /* longer than the 100 ms period */
    SB_CHECK(h.last_reply.result == SB_BAD_VALUE, "width 200 ms accepted at 10 Hz");
    command(&h, &s, 99, 0);
    SB_CHECK(h.last_reply.result == SB_UNKNOWN_COMMAND, "unknown command");
    command(&h, &s, SB_CMD_STATUS, 0);
    SB_CHECK(h.last_reply.result == SB_OK && h.last_reply.state == SB_STATE_LOCKED && h.last_reply.running == 1,
             "status: state %u running %u", h.last_reply.state, h.last_reply.running);
    SB_CHECK(fabs((double)h.last_reply.ticks_per_s - TIMER_HZ * (1 - 5e-6)) < 84 * 3, "ticks per s %u",
             h.last_reply.ticks_per_s);
    /* the host labels the seconds: board second + offset = GPS second */
    command(&h, &s, SB_CMD_SECOND_OFFSET, (uint32_t)1400000000);
    size_t from = h.n;
    run(&h, &s, 8 * S);
    int labelled = 0;
    for (size_t i = from; i < h.n; i++)
        if (h.seen[i].tel.flags & SB_FLAG_SECOND_IS_GPS)
            labelled += h.seen[i].tel.second > 1400000000u;
    SB_CHECK(labelled > 20, "telegrams not labelled with the offset");
    /* 25 Hz from the next second */
    command(&h, &s, SB_CMD_RATE_HZ, 25);
    from = h.n;
    run(&h, &s, 12 * S);
    int at25 = 0;
    for (size_t i = from; i < h.n; i++)
        at25 += h.seen[i].tel.ns % 40000000u == 0;
    SB_CHECK(at25 > 70, "%d triggers on the 25 Hz grid", at25);
    free(h.seen);
}

static void sequence_goes_on_strictly_across_stop_start_and_a_long_outage(void)
{
    static sb_sim_t s;
    sb_sim_init(&s, 11, TIMER_HZ, 30.0, 1.0);
    s.outage_from_s = 20;
    s.outage_until_s = 200;    /* 3 minutes in holdover */
    host_t h;
    memset(&h, 0, sizeof(h));
    sb_parser_init(&h.p);
    run(&h, &s, 60 * S);
    for (int k = 0; k < 5; k++) {
        command(&h, &s, SB_CMD_STOP, 0);
        run(&h, &s, s.t_ns + 1300 * MS);
        command(&h, &s, SB_CMD_START, 0);
        run(&h, &s, s.t_ns + 2700 * MS);
    }
    run(&h, &s, 260 * S);
    int ok = 1, hold = 0, relocked = 0;
    for (size_t i = 1; i < h.n; i++) {
        ok &= h.seen[i].tel.seq == h.seen[i - 1].tel.seq + 1;
        hold |= (h.seen[i].tel.flags & SB_FLAG_HOLDOVER) != 0;
        relocked |= hold && (h.seen[i].tel.flags & SB_FLAG_LOCKED) && h.seen[i].t_true_ns > 200 * S;
    }
    SB_CHECK(ok, "sequence not strictly +1");
    SB_CHECK(hold && relocked, "holdover %d, locked again after it %d", hold, relocked);
    /* after 3 minutes of holdover at 30 ppm (1 ppm wander) the PPS is found again within the tolerance */
    SB_CHECK(s.board.clock.relocks == 0, "the PPS was re-acquired from scratch (%u)", s.board.clock.relocks);
    free(h.seen);
}

int main(void)
{
    SB_RUN(trigger_phase_within_1us_of_gps_after_lock_on_a_wandering_crystal);
    SB_RUN(mid_exposure_shift_puts_the_middle_of_the_exposure_on_the_grid);
    SB_RUN(commands_are_checked_and_answered);
    SB_RUN(sequence_goes_on_strictly_across_stop_start_and_a_long_outage);
    SB_DONE();
}
