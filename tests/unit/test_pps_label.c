/* Unit tests of edge labelling from late NMEA: late, missing sentences, stray edges, outages; no edge mislabelled. */
#include "pps_label.h"
#include "rs_test.h"

#include <string.h>

#define NS 1000000000LL
#define GPS0 1450000000LL

typedef struct ev {
    int64_t h;
    int kind;       /* 0 real edge, 1 spurious edge, 2 sentence */
    int64_t sec;    /* true second (edges), labelled second (sentences) */
} ev_t;

static int cmp_ev(const void *a, const void *b)
{
    const ev_t *x = a, *y = b;
    return x->h < y->h ? -1 : x->h > y->h;
}

typedef struct scen {
    int seconds;
    double rate_ppm;
    double delay_min_s, delay_max_s;
    double missing_edge_frac, spurious_per_s;
    int nmea_gap_from, nmea_gap_to;   /* no sentences in [from, to) */
    int pps_gap_from, pps_gap_to;     /* no edges in [from, to) */
    int shift_from;                   /* sentences say one second more from here on (-1 never) */
    int hold;                         /* the labels must keep the true count across the shift */
} scen_t;

typedef struct outcome {
    int real, labelled, wrong, spurious, spurious_labelled;
} outcome_t;

static outcome_t play_with(const scen_t *sc, pps_label_t *lp);

static outcome_t play(const scen_t *sc)
{
    pps_label_t l;
    return play_with(sc, &l);
}

static outcome_t play_with(const scen_t *sc, pps_label_t *lp)
{
    ev_t *ev = malloc(sizeof(ev_t) * (size_t)sc->seconds * 4);
    int n = 0;
    int64_t h0 = 12345 * NS;
    for (int k = 0; k < sc->seconds; k++) {
        int64_t he = h0 + (int64_t)llround((double)k * 1e9 * (1 + sc->rate_ppm * 1e-6));
        int pps_lost = k >= sc->pps_gap_from && k < sc->pps_gap_to;
        if (!pps_lost && rs_rng_uniform() >= sc->missing_edge_frac)
            ev[n++] = (ev_t){he + (int64_t)llround(1000 * rs_rng_normal()), 0, GPS0 + k};
        if (!(k >= sc->nmea_gap_from && k < sc->nmea_gap_to)) {
            double d = sc->delay_min_s + (sc->delay_max_s - sc->delay_min_s) * rs_rng_uniform();
            int64_t s = GPS0 + k + (sc->shift_from >= 0 && k >= sc->shift_from);
            ev[n++] = (ev_t){he + (int64_t)(d * 1e9), 2, s};
        }
        if (rs_rng_uniform() < sc->spurious_per_s)
            ev[n++] = (ev_t){he + (int64_t)((0.01 + 0.98 * rs_rng_uniform()) * 1e9), 1, -1};
    }
    qsort(ev, (size_t)n, sizeof(ev_t), cmp_ev);
    pps_label_t l;
    pps_label_init(&l, NULL);
    outcome_t o = {0};
    for (int i = 0; i < n; i++) {
        if (ev[i].kind == 2) {
            pps_label_time(&l, ev[i].sec, ev[i].h);
            continue;
        }
        int64_t lab = pps_label_edge(&l, ev[i].h);
        if (ev[i].kind == 0) {
            o.real++;
            if (lab >= 0) {
                o.labelled++;
                int64_t want = ev[i].sec + (!sc->hold && sc->shift_from >= 0 && ev[i].sec - GPS0 >= sc->shift_from);
                if (lab != want)
                    o.wrong++;
            }
        } else {
            o.spurious++;
            o.spurious_labelled += lab >= 0;
        }
    }
    free(ev);
    *lp = l;
    return o;
}

static scen_t base(void)
{
    return (scen_t){.seconds = 1200, .rate_ppm = 50, .delay_min_s = 0.03, .delay_max_s = 0.9,
                    .missing_edge_frac = 0.05, .spurious_per_s = 0.05, .nmea_gap_from = -1,
                    .nmea_gap_to = -1, .pps_gap_from = -1, .pps_gap_to = -1, .shift_from = -1};
}

static void label_no_edge_mislabelled_with_nmea_late_30_to_900_ms(void)
{
    rs_rng_seed(21);
    scen_t sc = base();
    outcome_t o = play(&sc);
    RS_CHECK_MSG(o.wrong == 0, "%d of %d labels wrong", o.wrong, o.labelled);
    RS_CHECK_MSG(o.labelled > o.real * 98 / 100, "only %d of %d labelled", o.labelled, o.real);
    RS_CHECK(o.spurious > 30 && o.spurious_labelled == 0);
}

static void label_no_edge_mislabelled_with_nmea_always_about_900_ms_late(void)
{
    rs_rng_seed(22);
    scen_t sc = base();
    sc.delay_min_s = 0.85;
    sc.delay_max_s = 0.9;
    sc.rate_ppm = -50;
    outcome_t o = play(&sc);
    RS_CHECK_MSG(o.wrong == 0, "%d of %d labels wrong", o.wrong, o.labelled);
    RS_CHECK(o.labelled > o.real * 98 / 100);
}

static void label_keeps_labelling_while_nmea_is_missing_for_seconds(void)
{
    rs_rng_seed(23);
    scen_t sc = base();
    sc.nmea_gap_from = 300;
    sc.nmea_gap_to = 308;
    sc.spurious_per_s = 0.2;
    outcome_t o = play(&sc);
    RS_CHECK(o.wrong == 0 && o.spurious_labelled == 0);
    RS_CHECK(o.labelled > o.real * 98 / 100);
}

static void label_numbering_survives_a_10_minute_pps_outage(void)
{
    rs_rng_seed(24);
    scen_t sc = base();
    sc.pps_gap_from = 200;
    sc.pps_gap_to = 800;
    outcome_t o = play(&sc);
    RS_CHECK(o.wrong == 0 && o.spurious_labelled == 0);
    RS_CHECK(o.labelled > o.real * 97 / 100);
}

static void label_holds_the_grid_count_when_the_receiver_time_jumps(void)
{
    rs_rng_seed(25);
    scen_t sc = base();
    sc.spurious_per_s = 0;
    sc.shift_from = 500;
    sc.hold = 1;
    pps_label_t l;
    outcome_t o = play_with(&sc, &l);
    /* the receiver says one second more from 500 s on: the labels keep the PPS count, the jump is kept */
    RS_CHECK_MSG(o.wrong == 0, "%d labels followed the receiver's jump", o.wrong);
    RS_CHECK(o.labelled > o.real * 98 / 100);
    RS_CHECK(l.offset_changes == 1 && l.last_jump_s == 1 && l.disagree_s == 1);
}

static void label_disagreement_ends_when_the_receiver_agrees_again_and_a_shift_moves_the_labels(void)
{
    pps_label_t l;
    pps_label_init(&l, NULL);
    int64_t h = 10 * NS;
    for (int k = 0; k < 20; k++, h += NS) {
        int64_t said = GPS0 + k + (k >= 8 && k < 14 ? 3600 : 0);
        int64_t lab = pps_label_edge(&l, h);
        if (k >= 6)
            RS_CHECK_MSG(lab == GPS0 + k, "edge %d labelled %lld", k, (long long)(lab - GPS0));
        pps_label_time(&l, said, h + 300000000LL);
        if (k == 12)
            RS_CHECK(l.disagree_s == 3600 && l.last_jump_s == 3600);
    }
    RS_CHECK(l.disagree_s == 0 && l.offset_changes == 1);
    /* a leap second announced: GPS - UTC one more, the labels step by one on purpose */
    pps_label_shift(&l, 1);
    RS_CHECK(pps_label_edge(&l, h) == GPS0 + 21);
    pps_label_time(&l, GPS0 + 21, h + 300000000LL);
    RS_CHECK(l.disagree_s == 0);
}

static void label_gives_no_label_before_the_first_votes(void)
{
    pps_label_t l;
    pps_label_init(&l, NULL);
    RS_CHECK(pps_label_edge(&l, 1 * NS) == -1);
    RS_CHECK(pps_label_edge(&l, 2 * NS) == -1);
    RS_CHECK(pps_label_edge(&l, 3 * NS) == -1); /* grid now */
    RS_CHECK(l.have_grid);
    pps_label_time(&l, GPS0 + 2, 3 * NS + 100000000LL);
    pps_label_time(&l, GPS0 + 3, 4 * NS + 100000000LL); /* votes without the edge at 4 s: still counts */
    RS_CHECK(pps_label_edge(&l, 5 * NS) == -1);       /* two votes are not enough */
    pps_label_time(&l, GPS0 + 4, 5 * NS + 200000000LL);
    RS_CHECK(pps_label_edge(&l, 6 * NS) == GPS0 + 5);
    RS_CHECK(pps_label_edge(&l, 6 * NS + 400000000LL) == -1); /* a second pulse */
}

int main(void)
{
    RS_RUN(label_gives_no_label_before_the_first_votes);
    RS_RUN(label_no_edge_mislabelled_with_nmea_late_30_to_900_ms);
    RS_RUN(label_no_edge_mislabelled_with_nmea_always_about_900_ms_late);
    RS_RUN(label_keeps_labelling_while_nmea_is_missing_for_seconds);
    RS_RUN(label_numbering_survives_a_10_minute_pps_outage);
    RS_RUN(label_holds_the_grid_count_when_the_receiver_time_jumps);
    RS_RUN(label_disagreement_ends_when_the_receiver_agrees_again_and_a_shift_moves_the_labels);
    RS_DONE();
}
