/* rs_timebase: host CLOCK_MONOTONIC -> GPS time, a gated least-squares fit over a window of labelled PPS edges. */
#include "rs_timebase.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define TB_MAX_WINDOW 512
#define TB_RING 16
#define TB_NS_PER_S 1000000000LL
/* the rate at the end of the window is off by more than the fit's noise says when the host's rate wanders (a
   window's polynomial lags it): holdover extrapolates that error linearly, ppm */
#define TB_RATE_SIGMA_PPM 0.05

/* one installed fit: y(x) = (GPS ns - host ns) relative to the reference edge, x in s of host time */
typedef struct tb_fit {
    int     valid;
    int     order;              /* 1: line, 2: parabola */
    int64_t h_ref_ns;           /* host stamp of the newest edge in the fit */
    int64_t g_ref_ns;           /* its GPS time */
    double  x_first_s, x_last_s;/* span of the fitted edges, s from h_ref */
    double  xm_s, xs_s;         /* u = (x - xm) / xs keeps the normal equations well conditioned */
    double  c[3];               /* y = c0 + c1 u + c2 u^2, ns */
    double  cov[3][3];          /* covariance of c, ns^2 */
    double  rms_ns;             /* residual rms of the fitted edges */
    int64_t h_last_ns;          /* newest edge in the fit (== h_ref_ns) */
    double  slew0_ns;           /* offset still being slewed away at slew_h_ns */
    int64_t slew_h_ns;
} tb_fit_t;

struct rs_timebase {
    rs_timebase_config_t cfg;
    int64_t wh[TB_MAX_WINDOW], wg[TB_MAX_WINDOW];   /* window: host ns, GPS s; oldest first */
    int     wn;
    int64_t rh[TB_RING], rg[TB_RING];               /* recent labelled edges, for (re)acquisition */
    int     rn;
    tb_fit_t fit;
    int64_t last_gps_s;
    int64_t rejected, missing, locks, steps;
    double  last_residual_ns;
    int     streak;                                  /* labelled edges rejected in a row */
};

rs_timebase_config_t rs_timebase_config_default(void)
{
    rs_timebase_config_t c;
    c.window_edges = 120;
    c.window_span_ns = 120 * TB_NS_PER_S;
    c.quad_span_ns = 60 * TB_NS_PER_S;
    c.lock_edges = 6;
    c.holdover_after_ns = 2500000000LL;
    c.gate_min_ns = 20000;
    c.gate_max_ns = 100000000LL;
    c.gate_sigmas = 6.0;
    c.max_rate_ppm = 500.0;
    c.slew_ppm = 100.0;
    c.step_above_ns = 1000000;
    c.wander_ppm_per_s = 0.003;
    c.reacquire_after = 8;
    return c;
}

rs_timebase_t *rs_timebase_new_with(const rs_timebase_config_t *config)
{
    rs_timebase_config_t c = config ? *config : rs_timebase_config_default();
    if (c.window_edges < 3 || c.window_edges > TB_MAX_WINDOW || c.lock_edges < 3 ||
        c.lock_edges > TB_RING || c.lock_edges > c.window_edges || c.window_span_ns <= 0 ||
        c.holdover_after_ns <= 0 || c.gate_min_ns <= 0 || c.gate_max_ns < c.gate_min_ns ||
        c.gate_max_ns >= TB_NS_PER_S / 2 || c.max_rate_ppm <= 0 || c.slew_ppm <= 0 ||
        c.step_above_ns < 0 || c.wander_ppm_per_s < 0 || c.reacquire_after < 1)
        return NULL;
    rs_timebase_t *tb = calloc(1, sizeof(*tb));
    if (!tb)
        return NULL;
    tb->cfg = c;
    tb->last_gps_s = -1;
    return tb;
}

rs_timebase_t *rs_timebase_new(void)
{
    return rs_timebase_new_with(NULL);
}

void rs_timebase_free(rs_timebase_t *tb)
{
    free(tb);
}

/* inverts the k x k matrix a into inv (Gauss-Jordan, partial pivoting); 0 when singular */
static int tb_invert(int k, double a[3][3], double inv[3][3])
{
    double m[3][6];
    for (int i = 0; i < k; i++)
        for (int j = 0; j < k; j++) {
            m[i][j] = a[i][j];
            m[i][k + j] = i == j;
        }
    for (int col = 0; col < k; col++) {
        int piv = col;
        for (int r = col + 1; r < k; r++)
            if (fabs(m[r][col]) > fabs(m[piv][col]))
                piv = r;
        if (fabs(m[piv][col]) < 1e-12)
            return 0;
        if (piv != col)
            for (int j = 0; j < 2 * k; j++) {
                double t = m[col][j];
                m[col][j] = m[piv][j];
                m[piv][j] = t;
            }
        double d = m[col][col];
        for (int j = 0; j < 2 * k; j++)
            m[col][j] /= d;
        for (int r = 0; r < k; r++) {
            if (r == col)
                continue;
            double f = m[r][col];
            for (int j = 0; j < 2 * k; j++)
                m[r][j] -= f * m[col][j];
        }
    }
    for (int i = 0; i < k; i++)
        for (int j = 0; j < k; j++)
            inv[i][j] = m[i][k + j];
    return 1;
}

/* least-squares fit of n edges (host ns, GPS s; oldest first) of the given order; 0 on failure */
static int tb_fit_points(const int64_t *h, const int64_t *g, int n, int order, tb_fit_t *f)
{
    int k = order + 1;
    if (n < k + 1)
        return 0;
    memset(f, 0, sizeof(*f));
    f->order = order;
    f->h_ref_ns = h[n - 1];
    f->h_last_ns = h[n - 1];
    f->g_ref_ns = g[n - 1] * TB_NS_PER_S;
    double x[TB_MAX_WINDOW], y[TB_MAX_WINDOW];
    double xsum = 0;
    for (int i = 0; i < n; i++) {
        x[i] = (double)(h[i] - f->h_ref_ns) * 1e-9;
        y[i] = (double)((g[i] - g[n - 1]) * TB_NS_PER_S - (h[i] - f->h_ref_ns));
        xsum += x[i];
    }
    f->x_first_s = x[0];
    f->x_last_s = x[n - 1];
    f->xm_s = xsum / n;
    f->xs_s = (x[n - 1] - x[0]) / 2;
    if (f->xs_s < 0.5)
        f->xs_s = 0.5;
    double a[3][3] = {{0}}, b[3] = {0};
    for (int i = 0; i < n; i++) {
        double u = (x[i] - f->xm_s) / f->xs_s;
        double phi[3] = {1.0, u, u * u};
        for (int r = 0; r < k; r++) {
            b[r] += phi[r] * y[i];
            for (int cc = 0; cc < k; cc++)
                a[r][cc] += phi[r] * phi[cc];
        }
    }
    double inv[3][3];
    if (!tb_invert(k, a, inv))
        return 0;
    for (int r = 0; r < k; r++) {
        f->c[r] = 0;
        for (int cc = 0; cc < k; cc++)
            f->c[r] += inv[r][cc] * b[cc];
    }
    double ss = 0;
    for (int i = 0; i < n; i++) {
        double u = (x[i] - f->xm_s) / f->xs_s;
        double r = y[i] - (f->c[0] + f->c[1] * u + f->c[2] * u * u);
        ss += r * r;
    }
    f->rms_ns = sqrt(ss / (n - k));
    double s2 = f->rms_ns * f->rms_ns;
    if (s2 < 1.0)
        s2 = 1.0;
    for (int r = 0; r < k; r++)
        for (int cc = 0; cc < k; cc++)
            f->cov[r][cc] = s2 * inv[r][cc];
    f->valid = 1;
    return 1;
}

/*
 * The fit's y (GPS minus host, ns, relative to the reference) at x s from the
 * reference: the polynomial inside the fitted span, its tangent beyond. *var
 * gets the variance of y from the fit, *slope the rate dy/dx (ns/s).
 */
static double tb_fit_y(const tb_fit_t *f, double x, double *var, double *slope)
{
    double xc = x < f->x_first_s ? f->x_first_s : (x > f->x_last_s ? f->x_last_s : x);
    double u = (xc - f->xm_s) / f->xs_s;
    double dx = x - xc;
    double c2 = f->order >= 2 ? f->c[2] : 0.0;
    double yc = f->c[0] + f->c[1] * u + c2 * u * u;
    double sl = (f->c[1] + 2 * c2 * u) / f->xs_s;
    if (slope)
        *slope = sl;
    if (var) {
        /* y = d . c with d = phi(u) + dx * phi'(u) / xs */
        double d[3] = {1.0, u + dx / f->xs_s, u * u + dx * 2 * u / f->xs_s};
        int k = f->order + 1;
        double v = 0;
        for (int r = 0; r < k; r++)
            for (int cc = 0; cc < k; cc++)
                v += d[r] * f->cov[r][cc] * d[cc];
        *var = v > 0 ? v : 0;
    }
    return yc + sl * dx;
}

/* GPS ns of host time h under the fit, without the re-lock slew; *sigma gets the stated 1-sigma */
static int64_t tb_fit_raw(const rs_timebase_t *tb, const tb_fit_t *f, int64_t h, double *sigma)
{
    double x = (double)(h - f->h_ref_ns) * 1e-9;
    double var;
    double y = tb_fit_y(f, x, &var, NULL);
    if (sigma) {
        double dt = x - f->x_last_s;
        double wander = 0, rate = 0;
        if (dt > 0) {
            wander = 0.5 * tb->cfg.wander_ppm_per_s * 1e3 * dt * dt;
            rate = TB_RATE_SIGMA_PPM * 1e3 * dt;
        }
        *sigma = sqrt(var + wander * wander + rate * rate);
    }
    return f->g_ref_ns + (h - f->h_ref_ns) + (int64_t)llround(y);
}

/* the part of the re-lock offset not yet slewed away at host time h, ns */
static double tb_slew_left(const rs_timebase_t *tb, const tb_fit_t *f, int64_t h)
{
    if (f->slew0_ns == 0.0 || h <= f->slew_h_ns)
        return f->slew0_ns;
    double done = tb->cfg.slew_ppm * 1e-6 * (double)(h - f->slew_h_ns);
    double left = fabs(f->slew0_ns) - done;
    if (left <= 0)
        return 0.0;
    return f->slew0_ns > 0 ? left : -left;
}

static int64_t tb_fit_out(const rs_timebase_t *tb, const tb_fit_t *f, int64_t h, double *sigma)
{
    int64_t t = tb_fit_raw(tb, f, h, sigma);
    double left = tb_slew_left(tb, f, h);
    if (sigma)
        *sigma += fabs(left);
    return t + (int64_t)llround(left);
}

/*
 * Installs a new fit. The output never jumps: the offset between the old
 * output and the new fit at h (sub-us for a normal update, the holdover error
 * at a re-lock) is slewed away at slew_ppm, unless it is beyond step_above_ns.
 */
static void tb_install(rs_timebase_t *tb, const tb_fit_t *nf, int64_t h)
{
    tb_fit_t old = tb->fit;
    tb->fit = *nf;
    if (!old.valid)
        return;
    double delta = (double)(tb_fit_out(tb, &old, h, NULL) - tb_fit_raw(tb, nf, h, NULL));
    if (fabs(delta) > (double)tb->cfg.step_above_ns) {
        tb->steps++;
        delta = 0;
    }
    tb->fit.slew0_ns = delta;
    tb->fit.slew_h_ns = h;
}

static int tb_order_for(const rs_timebase_t *tb, const int64_t *h, int n)
{
    if (n >= 10 && h[n - 1] - h[0] >= tb->cfg.quad_span_ns)
        return 2;
    return 1;
}

static void tb_ring_push(rs_timebase_t *tb, int64_t h, int64_t g)
{
    if (tb->rn == TB_RING) {
        memmove(tb->rh, tb->rh + 1, sizeof(tb->rh[0]) * (TB_RING - 1));
        memmove(tb->rg, tb->rg + 1, sizeof(tb->rg[0]) * (TB_RING - 1));
        tb->rn--;
    }
    tb->rh[tb->rn] = h;
    tb->rg[tb->rn] = g;
    tb->rn++;
}

/*
 * Looks in the recent labelled edges for lock_edges whose host spacing fits
 * their labels (at a plausible rate) with the newest one, and fits them.
 * Returns 1 and installs the fit when found.
 */
static int tb_try_acquire(rs_timebase_t *tb)
{
    if (tb->rn < tb->cfg.lock_edges)
        return 0;
    int n = tb->rn - 1;
    int64_t lh[TB_RING], lg[TB_RING];
    int ln = 0;
    for (int i = 0; i < n; i++) {
        int64_t dg = tb->rg[n] - tb->rg[i];
        int64_t dh = tb->rh[n] - tb->rh[i];
        if (dg <= 0 || dh <= 0)
            continue;
        double dev = (double)(dh - dg * TB_NS_PER_S);
        double tol = tb->cfg.max_rate_ppm * 1e-6 * (double)dg * 1e9 + 2.0 * (double)tb->cfg.gate_min_ns;
        if (fabs(dev) > tol)
            continue;
        /* one edge per label, and labels in host order */
        if (ln > 0 && (tb->rg[i] <= lg[ln - 1] || tb->rh[i] <= lh[ln - 1]))
            continue;
        lh[ln] = tb->rh[i];
        lg[ln] = tb->rg[i];
        ln++;
    }
    lh[ln] = tb->rh[n];
    lg[ln] = tb->rg[n];
    ln++;
    double tol_ns = 4.0 * (double)tb->cfg.gate_min_ns;
    while (ln >= tb->cfg.lock_edges) {
        tb_fit_t f;
        if (!tb_fit_points(lh, lg, ln, 1, &f))
            return 0;
        int worst = -1;
        double worst_r = 0;
        for (int i = 0; i < ln; i++) {
            double x = (double)(lh[i] - f.h_ref_ns) * 1e-9;
            double y = (double)((lg[i] - lg[ln - 1]) * TB_NS_PER_S - (lh[i] - f.h_ref_ns));
            double r = fabs(y - tb_fit_y(&f, x, NULL, NULL));
            if (r > worst_r) {
                worst_r = r;
                worst = i;
            }
        }
        if (worst_r <= tol_ns) {
            tb_install(tb, &f, lh[ln - 1]);
            memcpy(tb->wh, lh, sizeof(lh[0]) * ln);
            memcpy(tb->wg, lg, sizeof(lg[0]) * ln);
            tb->wn = ln;
            tb->last_gps_s = lg[ln - 1];
            tb->last_residual_ns = 0;
            tb->streak = 0;
            tb->locks++;
            return 1;
        }
        if (worst == ln - 1)
            return 0; /* the newest edge is the odd one out */
        memmove(lh + worst, lh + worst + 1, sizeof(lh[0]) * (ln - worst - 1));
        memmove(lg + worst, lg + worst + 1, sizeof(lg[0]) * (ln - worst - 1));
        ln--;
    }
    return 0;
}

static int tb_reject(rs_timebase_t *tb, int64_t h, int64_t gps_s)
{
    tb->rejected++;
    if (gps_s >= 0) {
        tb->streak++;
        tb_ring_push(tb, h, gps_s);
        if (tb->streak >= tb->cfg.reacquire_after && tb_try_acquire(tb))
            return 1;
    }
    return 0;
}

int rs_timebase_add_edge(rs_timebase_t *tb, int64_t edge_host_ns, int64_t gps_s)
{
    if (!tb)
        return 0;
    if (gps_s < -1)
        gps_s = -1;
    if (!tb->fit.valid) {
        if (gps_s < 0)
            return 0;
        tb_ring_push(tb, edge_host_ns, gps_s);
        return tb_try_acquire(tb);
    }
    const tb_fit_t *f = &tb->fit;
    double sigma;
    int64_t pred = tb_fit_raw(tb, f, edge_host_ns, &sigma);
    double gate = (double)tb->cfg.gate_min_ns + tb->cfg.gate_sigmas * sigma;
    if (gate > (double)tb->cfg.gate_max_ns)
        gate = (double)tb->cfg.gate_max_ns;
    /* the whole GPS second nearest the prediction (floor division, GPS time is positive here) */
    int64_t sec = (pred + TB_NS_PER_S / 2) / TB_NS_PER_S;
    if (pred + TB_NS_PER_S / 2 < 0)
        sec = -((-(pred + TB_NS_PER_S / 2) + TB_NS_PER_S - 1) / TB_NS_PER_S);
    double resid = (double)(sec * TB_NS_PER_S - pred);
    tb->last_residual_ns = resid;
    if (fabs(resid) > gate || (gps_s >= 0 && gps_s != sec) || sec <= tb->last_gps_s ||
        edge_host_ns <= f->h_last_ns)
        return tb_reject(tb, edge_host_ns, gps_s);

    int relock = edge_host_ns - f->h_last_ns > tb->cfg.holdover_after_ns;
    tb->streak = 0;
    tb_ring_push(tb, edge_host_ns, sec);
    if (tb->last_gps_s >= 0 && sec > tb->last_gps_s + 1)
        tb->missing += sec - tb->last_gps_s - 1;
    tb->last_gps_s = sec;

    /* into the window; old edges leave it */
    if (tb->wn == tb->cfg.window_edges) {
        memmove(tb->wh, tb->wh + 1, sizeof(tb->wh[0]) * (tb->wn - 1));
        memmove(tb->wg, tb->wg + 1, sizeof(tb->wg[0]) * (tb->wn - 1));
        tb->wn--;
    }
    tb->wh[tb->wn] = edge_host_ns;
    tb->wg[tb->wn] = sec;
    tb->wn++;
    int drop = 0;
    while (drop < tb->wn - 1 && tb->wh[drop] < edge_host_ns - tb->cfg.window_span_ns)
        drop++;
    if (drop) {
        memmove(tb->wh, tb->wh + drop, sizeof(tb->wh[0]) * (tb->wn - drop));
        memmove(tb->wg, tb->wg + drop, sizeof(tb->wg[0]) * (tb->wn - drop));
        tb->wn -= drop;
    }
    /* after a long outage the window holds only new edges: keep holding over until there are enough */
    if (tb->wn < tb->cfg.lock_edges)
        return 1;
    tb_fit_t nf;
    if (!tb_fit_points(tb->wh, tb->wg, tb->wn, tb_order_for(tb, tb->wh, tb->wn), &nf))
        return 1;
    tb_install(tb, &nf, edge_host_ns);
    if (relock)
        tb->locks++;
    return 1;
}

int rs_timebase_map(const rs_timebase_t *tb, int64_t t_host_ns, int64_t *t_ns, double *sigma_ns)
{
    if (!tb || !tb->fit.valid) {
        *t_ns = t_host_ns;
        if (sigma_ns)
            *sigma_ns = 0.0;
        return RS_SYNC_FREE;
    }
    double sigma;
    *t_ns = tb_fit_out(tb, &tb->fit, t_host_ns, &sigma);
    if (sigma_ns)
        *sigma_ns = sigma;
    return t_host_ns - tb->fit.h_last_ns > tb->cfg.holdover_after_ns ? RS_SYNC_HOLDOVER : RS_SYNC_LOCKED;
}

double rs_timebase_rate_error_ppm(const rs_timebase_t *tb)
{
    if (!tb || !tb->fit.valid)
        return 0.0;
    double slope;
    tb_fit_y(&tb->fit, tb->fit.x_last_s, NULL, &slope);
    /* slope is d(GPS - host)/d(host) in ns/s: a host running fast makes it negative */
    return -slope * 1e-3;
}

double rs_timebase_last_residual_ns(const rs_timebase_t *tb) { return tb ? tb->last_residual_ns : 0.0; }
int rs_timebase_edges_used(const rs_timebase_t *tb) { return tb && tb->fit.valid ? tb->wn : 0; }
int64_t rs_timebase_rejected_edges(const rs_timebase_t *tb) { return tb ? tb->rejected : 0; }
int64_t rs_timebase_missing_edges(const rs_timebase_t *tb) { return tb ? tb->missing : 0; }
int64_t rs_timebase_last_gps_s(const rs_timebase_t *tb) { return tb ? tb->last_gps_s : -1; }
int64_t rs_timebase_locks(const rs_timebase_t *tb) { return tb ? tb->locks : 0; }
int64_t rs_timebase_steps(const rs_timebase_t *tb) { return tb ? tb->steps : 0; }
