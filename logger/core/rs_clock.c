/* rs_clock: passive synchronisation of a device clock to host time by the lower convex hull. */
#include "rs_clock.h"
#include "rs_timebase.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define RS_CLOCK_MAX_BINS 512
/* bins within this of the hull line take part in the least-squares slope, ns */
#define RS_CLOCK_LS_BAND_NS 50000.0
/* the envelope's uncertainty before it has RS_CLOCK_SIGMA_MIN_BINS bins, and at least, ns */
#define RS_CLOCK_SIGMA_START_NS 1e6
#define RS_CLOCK_SIGMA_MIN_BINS 4
#define RS_CLOCK_SIGMA_FLOOR_NS 1000.0

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

typedef struct {
    double x;   /* device time relative to the anchor, ns */
    double d;   /* host minus device time relative to the anchor, ns */
} rs_point_t;

struct rs_clock {
    rs_clock_config_t cfg;
    int     started;
    int64_t dev0_ticks;       /* anchor: first device tick */
    int64_t host0_ns;         /* anchor: host time of the first pair */
    /* ring of bin minima, oldest first */
    rs_point_t bins[RS_CLOCK_MAX_BINS];
    int64_t bin_index[RS_CLOCK_MAX_BINS];
    int     nbins;
    int     head;
    /* the model: d = a + b * x */
    double  a, b;
    double  last_b;           /* skew kept across a reset or a long gap */
    double  last_residual;
    int64_t resets;
    int64_t above_since_host_ns; /* host time since every pair was far above the line, or -1 */
    double  last_x;
    double sigma_ns;       /* the envelope's own uncertainty at the newest sample (rs_clock_sigma_ns) */
    double forming_dmax;   /* while the envelope forms: the largest d - b x of its pairs (their delay spread) */
};

rs_clock_config_t rs_clock_config_default(int64_t tick_ns)
{
    rs_clock_config_t c;
    c.tick_ns = tick_ns > 0 ? tick_ns : 1;
    c.bin_ns = 500000000LL;
    c.window_ns = 60000000000LL;
    c.reset_below_ns = 5000000LL;
    c.reset_above_ns = 1000000000LL;
    c.reset_hold_ns = 5000000000LL;
    c.max_skew_ppm = 1000.0;
    c.recent_ns = 15000000000LL;
    return c;
}

rs_clock_t *rs_clock_new(const rs_clock_config_t *config)
{
    rs_clock_t *c = calloc(1, sizeof(*c));
    if (!c)
        return NULL;
    c->cfg = config ? *config : rs_clock_config_default(1);
    if (c->cfg.bin_ns <= 0)
        c->cfg.bin_ns = 500000000LL;
    if (c->cfg.window_ns / c->cfg.bin_ns > RS_CLOCK_MAX_BINS - 2)
        c->cfg.window_ns = c->cfg.bin_ns * (RS_CLOCK_MAX_BINS - 2);
    rs_clock_reset(c);
    c->last_b = 0.0;
    c->resets = 0;
    return c;
}

void rs_clock_free(rs_clock_t *clock)
{
    free(clock);
}

void rs_clock_reset(rs_clock_t *c)
{
    c->started = 0;
    c->nbins = 0;
    c->head = 0;
    c->a = 0.0;
    c->b = c->last_b;
    c->last_residual = 0.0;
    c->above_since_host_ns = -1;
    c->last_x = 0.0;
    c->sigma_ns = RS_CLOCK_SIGMA_START_NS;
    c->forming_dmax = -INFINITY;
}

static rs_point_t *bin_at(rs_clock_t *c, int i)
{
    return &c->bins[(c->head + i) % RS_CLOCK_MAX_BINS];
}

static int64_t *bin_index_at(rs_clock_t *c, int i)
{
    return &c->bin_index[(c->head + i) % RS_CLOCK_MAX_BINS];
}

static double cross(rs_point_t o, rs_point_t p, rs_point_t q)
{
    return (p.x - o.x) * (q.d - o.d) - (p.d - o.d) * (q.x - o.x);
}

/*
 * Fits d = a + b * x to bin minima pts[0..n-1] (ascending x): the slope from the lower-hull edge that
 * supports the centroid (long baseline), the offset from the lowest bin within `near` of x_eval (so that
 * the map at x_eval does not carry the slope error across the window). One bin: the prior slope.
 */
static void fit_points(const rs_point_t *pts, int n, double x_eval, double near, double max_b, double prior_b,
                       double *a_out, double *b_out)
{
    rs_point_t hull[RS_CLOCK_MAX_BINS];
    int h = 0;
    double xsum = 0.0;
    for (int i = 0; i < n; i++) {
        rs_point_t p = pts[i];
        xsum += p.x;
        while (h >= 2 && cross(hull[h - 2], hull[h - 1], p) <= 0.0)
            h--;
        hull[h++] = p;
    }
    double b = prior_b;
    if (h >= 2) {
        double xbar = xsum / n;
        int k = 0;
        while (k < h - 2 && hull[k + 1].x < xbar)
            k++;
        double dx = hull[k + 1].x - hull[k].x;
        if (dx > 0.0)
            b = (hull[k + 1].d - hull[k].d) / dx;
    }
    /*
     * Refine the slope by least squares over the bins that lie close to that hull line: two hull
     * vertices carry all their noise into the slope, a hundred bin minima average it out.
     */
    if (h >= 2 && n >= 3) {
        double a_h = INFINITY;
        for (int i = 0; i < n; i++)
            if (pts[i].d - b * pts[i].x < a_h)
                a_h = pts[i].d - b * pts[i].x;
        double sw = 0, sx = 0, sd = 0, sxx = 0, sxd = 0;
        for (int i = 0; i < n; i++) {
            double r = pts[i].d - (a_h + b * pts[i].x);
            if (r > RS_CLOCK_LS_BAND_NS)
                continue;
            sw += 1;
            sx += pts[i].x;
            sd += pts[i].d;
            sxx += pts[i].x * pts[i].x;
            sxd += pts[i].x * pts[i].d;
        }
        double den = sw * sxx - sx * sx;
        if (sw >= 3 && den > 0.0)
            b = (sw * sxd - sx * sd) / den;
    }
    if (b > max_b)
        b = max_b;
    if (b < -max_b)
        b = -max_b;
    double a = INFINITY, a_any = INFINITY, closest = INFINITY;
    for (int i = 0; i < n; i++) {
        double ai = pts[i].d - b * pts[i].x;
        double dist = fabs(pts[i].x - x_eval);
        if (dist <= near && ai < a)
            a = ai;
        if (dist < closest) {
            closest = dist;
            a_any = ai;
        }
    }
    *a_out = isfinite(a) ? a : a_any;
    *b_out = b;
}

/* refit a, b from the ring of bin minima, for the newest sample */
static void refit(rs_clock_t *c)
{
    if (c->nbins <= 0)
        return;
    rs_point_t pts[RS_CLOCK_MAX_BINS];
    for (int i = 0; i < c->nbins; i++)
        pts[i] = *bin_at(c, i);
    fit_points(pts, c->nbins, pts[c->nbins - 1].x, (double)c->cfg.recent_ns, c->cfg.max_skew_ppm * 1e-6,
               c->last_b, &c->a, &c->b);
    c->last_b = c->b;
    /*
     * How far the line may sit above the delivery floor: the line rests on the lowest recent bin, and each bin's
     * minimum lies above the floor by about what the bins' minima scatter above the line. The median of that
     * scatter over the recent bins (a stalled bin, all its samples late, does not move a median); while the
     * envelope has too few bins to tell, the spread of its pairs' delays, RS_CLOCK_SIGMA_START_NS at least.
     */
    double r[RS_CLOCK_MAX_BINS];
    int nr = 0;
    double x_new = pts[c->nbins - 1].x;
    for (int i = 0; i < c->nbins; i++)
        if (x_new - pts[i].x <= (double)c->cfg.recent_ns)
            r[nr++] = pts[i].d - (c->a + c->b * pts[i].x);
    if (nr < RS_CLOCK_SIGMA_MIN_BINS) {
        /* forming: the lowest pair so far may itself have waited as long as the pairs' delays spread (frames
           buffered at start, a USB adapter's holds) */
        double spread = c->forming_dmax - c->a;
        c->sigma_ns = spread > RS_CLOCK_SIGMA_START_NS ? spread : RS_CLOCK_SIGMA_START_NS;
        return;
    }
    qsort(r, (size_t)nr, sizeof(r[0]), cmp_double);
    double med = r[nr / 2];
    c->sigma_ns = med > RS_CLOCK_SIGMA_FLOOR_NS ? med : RS_CLOCK_SIGMA_FLOOR_NS;
}

static double rel_x(const rs_clock_t *c, int64_t t_dev_ticks)
{
    return (double)(t_dev_ticks - c->dev0_ticks) * (double)c->cfg.tick_ns;
}

static void start(rs_clock_t *c, int64_t t_dev_ticks, int64_t t_host_ns)
{
    rs_clock_reset(c);
    c->started = 1;
    c->dev0_ticks = t_dev_ticks;
    c->host0_ns = t_host_ns;
}

int64_t rs_clock_update(rs_clock_t *c, int64_t t_dev_ticks, int64_t t_host_ns)
{
    if (!c->started)
        start(c, t_dev_ticks, t_host_ns);

    double x = rel_x(c, t_dev_ticks);
    double d = (double)(t_host_ns - c->host0_ns) - x;

    if (c->nbins > 0) {
        double resid = d - (c->a + c->b * x);
        int jumped = 0;
        if (x < c->last_x - (double)c->cfg.bin_ns)
            jumped = 1;                       /* device time went back */
        else if (resid < -(double)c->cfg.reset_below_ns)
            jumped = 1;                       /* arrived before it was sent */
        else if (resid > (double)c->cfg.reset_above_ns) {
            if (c->above_since_host_ns < 0)
                c->above_since_host_ns = t_host_ns;
            else if (t_host_ns - c->above_since_host_ns > c->cfg.reset_hold_ns)
                jumped = 1;                   /* persistently late: device time jumped ahead */
        } else {
            c->above_since_host_ns = -1;
        }
        if (jumped) {
            c->resets++;
            start(c, t_dev_ticks, t_host_ns);
            x = 0.0;
            d = 0.0;
        }
    }
    c->last_x = x;

    /* add the point to its bin, keeping the minimum */
    int64_t bi = (int64_t)floor(x / (double)c->cfg.bin_ns);
    if (c->nbins > 0 && *bin_index_at(c, c->nbins - 1) == bi) {
        rs_point_t *p = bin_at(c, c->nbins - 1);
        if (d < p->d) {
            p->x = x;
            p->d = d;
        }
    } else if (c->nbins == 0 || bi > *bin_index_at(c, c->nbins - 1)) {
        if (c->nbins == RS_CLOCK_MAX_BINS) {
            c->head = (c->head + 1) % RS_CLOCK_MAX_BINS;
            c->nbins--;
        }
        rs_point_t *p = bin_at(c, c->nbins);
        p->x = x;
        p->d = d;
        *bin_index_at(c, c->nbins) = bi;
        c->nbins++;
    } else {
        /* a point for an older bin (reordered input): merge into the minimum it belongs to */
        for (int i = c->nbins - 1; i >= 0; i--) {
            if (*bin_index_at(c, i) == bi) {
                rs_point_t *p = bin_at(c, i);
                if (d < p->d) {
                    p->x = x;
                    p->d = d;
                }
                break;
            }
        }
    }
    /* expire bins older than the window */
    while (c->nbins > 1 && x - bin_at(c, 0)->x > (double)c->cfg.window_ns) {
        c->head = (c->head + 1) % RS_CLOCK_MAX_BINS;
        c->nbins--;
    }
    if (c->nbins < RS_CLOCK_SIGMA_MIN_BINS + 1 && d - c->b * x > c->forming_dmax)
        c->forming_dmax = d - c->b * x;
    refit(c);
    c->last_residual = d - (c->a + c->b * x);
    return rs_clock_map(c, t_dev_ticks);
}

int64_t rs_clock_map(const rs_clock_t *c, int64_t t_dev_ticks)
{
    if (!c->started)
        return 0;
    double x = rel_x(c, t_dev_ticks);
    double d = c->a + c->b * x;
    return c->host0_ns + (int64_t)llround(x + d);
}

double rs_clock_skew_ppm(const rs_clock_t *c)
{
    return c->b * 1e6;
}

double rs_clock_sigma_ns(const rs_clock_t *c)
{
    return c->started ? c->sigma_ns : RS_CLOCK_SIGMA_START_NS;
}

double rs_clock_residual_ns(const rs_clock_t *c)
{
    return c->last_residual;
}

int64_t rs_clock_resets(const rs_clock_t *c)
{
    return c->resets;
}

int rs_clock_ready(const rs_clock_t *c)
{
    return c->started && c->nbins > 0;
}

/* rs_unwrap_* (declared in rs_clock.h) are in rs_unwrap.c */

int rs_clock_fit_offline(const rs_clock_config_t *config, const int64_t *t_dev_ticks, const int64_t *t_host_ns,
                         size_t n, int64_t *t_out_ns)
{
    if (n == 0)
        return 0;
    rs_clock_config_t cfg = config ? *config : rs_clock_config_default(1);
    int64_t bin_ns = cfg.bin_ns > 0 ? cfg.bin_ns : 500000000LL;
    int64_t half = cfg.window_ns / 2;
    int64_t dev0 = t_dev_ticks[0], host0 = t_host_ns[0];
    /* bin minima over the whole log */
    size_t cap = 1024, nb = 0;
    rs_point_t *bins = malloc(cap * sizeof(*bins));
    int64_t *bidx = malloc(cap * sizeof(*bidx));
    size_t *bin_of = malloc(n * sizeof(*bin_of));
    if (!bins || !bidx || !bin_of) {
        free(bins);
        free(bidx);
        free(bin_of);
        return -1;
    }
    for (size_t i = 0; i < n; i++) {
        if (i > 0 && t_dev_ticks[i] < t_dev_ticks[i - 1]) {
            free(bins);
            free(bidx);
            free(bin_of);
            return -2;    /* device time must not go back: split the log at resets first */
        }
        double x = (double)(t_dev_ticks[i] - dev0) * (double)cfg.tick_ns;
        double d = (double)(t_host_ns[i] - host0) - x;
        int64_t bi = (int64_t)floor(x / (double)bin_ns);
        if (nb == 0 || bidx[nb - 1] != bi) {
            if (nb == cap) {
                cap *= 2;
                rs_point_t *nbins = realloc(bins, cap * sizeof(*bins));
                int64_t *nbidx = realloc(bidx, cap * sizeof(*bidx));
                if (!nbins || !nbidx) {
                    free(nbins ? nbins : bins);
                    free(nbidx ? nbidx : bidx);
                    free(bin_of);
                    return -1;
                }
                bins = nbins;
                bidx = nbidx;
            }
            bins[nb] = (rs_point_t){x, d};
            bidx[nb] = bi;
            nb++;
        } else if (d < bins[nb - 1].d) {
            bins[nb - 1] = (rs_point_t){x, d};
        }
        bin_of[i] = nb - 1;
    }
    /* per bin, a fit over the bins within half a window on either side (two-sided) */
    double *fa = malloc(nb * sizeof(double)), *fb = malloc(nb * sizeof(double));
    if (!fa || !fb) {
        free(fa);
        free(fb);
        free(bins);
        free(bidx);
        free(bin_of);
        return -1;
    }
    size_t lo = 0, hi = 0;
    double prior = 0.0;
    for (size_t k = 0; k < nb; k++) {
        double xk = bins[k].x;
        while (bins[lo].x < xk - (double)half)
            lo++;
        while (hi + 1 < nb && bins[hi + 1].x <= xk + (double)half)
            hi++;
        size_t cnt = hi - lo + 1;
        if (cnt > RS_CLOCK_MAX_BINS) {
            size_t skip = (cnt - RS_CLOCK_MAX_BINS + 1) / 2;
            fit_points(bins + lo + skip, RS_CLOCK_MAX_BINS, xk, (double)cfg.recent_ns / 2,
                       cfg.max_skew_ppm * 1e-6, prior, &fa[k], &fb[k]);
        } else {
            fit_points(bins + lo, (int)cnt, xk, (double)cfg.recent_ns / 2, cfg.max_skew_ppm * 1e-6, prior,
                       &fa[k], &fb[k]);
        }
        prior = fb[k];
    }
    for (size_t i = 0; i < n; i++) {
        double x = (double)(t_dev_ticks[i] - dev0) * (double)cfg.tick_ns;
        size_t k = bin_of[i];
        t_out_ns[i] = host0 + (int64_t)llround(x + fa[k] + fb[k] * x);
    }
    free(fa);
    free(fb);
    free(bins);
    free(bidx);
    free(bin_of);
    return 0;
}

size_t rs_clock_sizeof(const char *type_name)
{
    if (!type_name)
        return 0;
    if (strcmp(type_name, "rs_clock_config_t") == 0)
        return sizeof(rs_clock_config_t);
    if (strcmp(type_name, "rs_unwrap_t") == 0)
        return sizeof(rs_unwrap_t);
    if (strcmp(type_name, "rs_timebase_config_t") == 0)
        return sizeof(rs_timebase_config_t);
    return 0;
}
