/* pps_label: edge grid, NMEA votes for the second offset, labels. */
#include "pps_label.h"

#include <math.h>
#include <string.h>

#define NS_PER_S 1000000000LL

pps_label_config_t pps_label_config_default(void)
{
    pps_label_config_t c;
    c.grid_tol_ns = 1000000;
    c.max_rate_ppm = 500.0;
    c.rate_tol_ppm = 20.0;
    c.votes_needed = 3;
    c.max_gap_s = 1200;
    return c;
}

void pps_label_init(pps_label_t *l, const pps_label_config_t *cfg)
{
    memset(l, 0, sizeof(*l));
    l->cfg = cfg ? *cfg : pps_label_config_default();
    l->period_ns = 1e9;
}

/* whole seconds k between host times a < b if they fit the grid, else 0 */
static int64_t whole_seconds(const pps_label_t *l, int64_t a, int64_t b, int known)
{
    double d = (double)(b - a);
    int64_t k = (int64_t)llround(d / l->period_ns);
    if (k < 1 || k > l->cfg.max_gap_s)
        return 0;
    double tol = (double)l->cfg.grid_tol_ns + (known ? l->cfg.rate_tol_ppm : l->cfg.max_rate_ppm) * 1e-6 * d;
    return fabs(d - (double)k * l->period_ns) <= tol ? k : 0;
}

static void cand_push(pps_label_t *l, int64_t h)
{
    if (l->ncand == PPS_LABEL_CANDIDATES) {
        memmove(l->cand_h, l->cand_h + 1, sizeof(l->cand_h[0]) * (PPS_LABEL_CANDIDATES - 1));
        l->ncand--;
    }
    l->cand_h[l->ncand++] = h;
}

/* three recent edges a whole number of seconds apart (1..3 s each) ending at h start a grid */
static int try_seed(pps_label_t *l, int64_t h)
{
    for (int i = l->ncand - 1; i >= 0; i--) {
        int64_t k1 = h - l->cand_h[i] <= 3500000000LL ? whole_seconds(l, l->cand_h[i], h, 0) : 0;
        if (!k1)
            continue;
        for (int j = i - 1; j >= 0; j--) {
            int64_t k2 = l->cand_h[i] - l->cand_h[j] <= 3500000000LL ? whole_seconds(l, l->cand_h[j], l->cand_h[i], 0) : 0;
            if (!k2)
                continue;
            /* the two spacings must agree on the period */
            double p1 = (double)(h - l->cand_h[i]) / k1, p2 = (double)(l->cand_h[i] - l->cand_h[j]) / k2;
            if (fabs(p1 - p2) > 2.0 * (double)l->cfg.grid_tol_ns)
                continue;
            int64_t n;
            if (l->have_grid) {
                double gap = (double)(h - l->grid_h_ns);
                int64_t k = (int64_t)llround(gap / l->period_ns);
                /* keep counting when the host clock cannot have lost a whole count across the gap */
                if (l->period_known && k >= 1 && k <= l->cfg.max_gap_s &&
                    l->cfg.rate_tol_ppm * 1e-6 * gap < 0.3e9 && fabs(gap - (double)k * l->period_ns) < 0.3e9) {
                    n = l->grid_n + k;
                } else {
                    n = 0;
                    l->nvote = 0;
                    l->vote_next = 0;
                    l->have_offset = 0;
                }
            } else {
                n = 0;
            }
            l->have_grid = 1;
            l->grid_h_ns = h;
            l->grid_n = n;
            l->period_ns = 0.5 * (p1 + p2);
            l->period_known = 1;
            l->regrids++;
            l->ncand = 0;
            return 1;
        }
    }
    return 0;
}

int64_t pps_label_edge(pps_label_t *l, int64_t edge_host_ns)
{
    if (l->have_grid && edge_host_ns > l->grid_h_ns) {
        int64_t k = whole_seconds(l, l->grid_h_ns, edge_host_ns, l->period_known);
        if (k) {
            /* learn the host period slowly from grid spacing */
            double p = (double)(edge_host_ns - l->grid_h_ns) / (double)k;
            l->period_ns += (p - l->period_ns) * (k == 1 ? 0.05 : 0.2);
            l->grid_h_ns = edge_host_ns;
            l->grid_n += k;
            l->ncand = 0;
            return l->have_offset ? l->grid_n + l->offset : -1;
        }
    }
    l->off_grid++;
    cand_push(l, edge_host_ns);
    /* no grid yet, or the grid has been silent for more than 3 s: look for a new one */
    if ((!l->have_grid || edge_host_ns - l->grid_h_ns > 3500000000LL) && try_seed(l, edge_host_ns)) {
        l->off_grid--;
        return l->have_offset ? l->grid_n + l->offset : -1;
    }
    return -1;
}

void pps_label_time(pps_label_t *l, int64_t gps_s, int64_t t_host_ns)
{
    if (!l->have_grid)
        return;
    double since = (double)(t_host_ns - l->grid_h_ns);
    if (since < 0 || since > 10.0 * l->period_ns)
        return; /* too far from the grid to know which edge it labels */
    int64_t n = l->grid_n + (int64_t)floor(since / l->period_ns);
    int64_t v = gps_s - n;
    l->vote[l->vote_next] = v;
    l->vote_next = (l->vote_next + 1) % PPS_LABEL_VOTES;
    if (l->nvote < PPS_LABEL_VOTES)
        l->nvote++;
    int count = 0;
    for (int i = 0; i < l->nvote; i++)
        count += l->vote[i] == v;
    if (count < l->cfg.votes_needed || 2 * count <= l->nvote)
        return;
    if (!l->have_offset) {
        l->offset = v;
        l->have_offset = 1;
    } else if (v != l->offset && v - l->offset != l->disagree_s) {
        /* the receiver's time jumped against the grid: held, never followed */
        l->offset_changes++;
        l->last_jump_s = v - l->offset - l->disagree_s;
        l->disagree_s = v - l->offset;
    } else if (v == l->offset) {
        l->disagree_s = 0;
    }
}

void pps_label_shift(pps_label_t *l, int64_t delta_s)
{
    l->offset += delta_s;
    for (int i = 0; i < l->nvote; i++)
        l->vote[i] += delta_s;
}
