// The final corner refinement: each outer edge of the quad a line at the fixed point of its gradient centroids.
//
// Per edge, profiles across it 1 px apart (clear of the corners; at most `samples`), each sampled
// bilinearly in full-resolution pixels over a window of half-width w (w from the edge length: 1/8 of it, 2 to
// 3 px) centred on the current line, tapered by cos^2. The centroid of the dark-to-light gradient (the other sign
// clipped) in that window is that profile's offset; the line moves by the strength-weighted least-squares fit of
// the offsets (offset and slope along the edge), the corners are the intersections of adjacent lines, and that is
// iterated until the lines stop moving. At the fixed point every window is centred on its edge in the least-squares
// sense: for a symmetric blur that is the edge itself, and it is the same point whatever corners libapriltag
// started from (its quad fit moves them by up to 0.1 px with the crop). Everything is continuous in the lines
// (bilinear samples, tapered windows, profiles that fade in and out with the edge's length), so two starts a fraction of a pixel apart reach the
// same lines to the tolerance.
//
// The step: a window narrower than the blur sees only part of the offset (for Gaussian blur sigma_b and a window of
// sigma_w, the fraction sigma_w^2 / (sigma_w^2 + sigma_b^2)); each step is divided by that fraction, estimated from
// the spread of the windowed gradient, so the iteration takes a few steps instead of a hundred. It changes the path,
// not the fixed point.
#include "tags_refine.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace rigsync
{

namespace
{
using V2 = std::array<double, 2>;

struct Line {
    V2 n;      // unit normal, pointing out of the tag
    double d;  // n . x = d
};

struct Image {
    const uint8_t *p;
    int w, h, stride;
    // bilinear, pixel centres at integers, clamped to the frame
    double at(double x, double y) const
    {
        x = std::min(std::max(x, 0.0), w - 1.000001);
        y = std::min(std::max(y, 0.0), h - 1.000001);
        const int x0 = (int)x, y0 = (int)y;
        const double fx = x - x0, fy = y - y0;
        const uint8_t *r0 = p + (size_t)y0 * stride + x0, *r1 = r0 + stride;
        return (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
    }
};

bool intersect(const Line &a, const Line &b, V2 &x)
{
    const double det = a.n[0] * b.n[1] - a.n[1] * b.n[0];
    if (std::fabs(det) < 1e-6)
        return false;
    x = {(a.d * b.n[1] - b.d * a.n[1]) / det, (a.n[0] * b.d - b.n[0] * a.d) / det};
    return true;
}

constexpr int kHalfSteps = 8;  // profile points each side of the line

struct EdgeFit {
    bool ok = false;
    double alpha = 0.0;  // offset of the fit at t_mean, px along n
    double beta = 0.0;   // its slope along the edge (px per px)
    double t_mean = 0.0;
    double gain = 1.0;  // the fraction of an offset one window sees
    double strength = 0.0;
    double raw_gradient = 0.0;  // the unclipped, signed gradient sum (the polarity)
};

// sign: +1 the tag dark inside, light outside (the normal points dark to light); 0: just measure the polarity
EdgeFit fit_edge(const Image &im, const V2 &A, const V2 &B, const Line &line, int samples, double sign)
{
    EdgeFit f;
    const double ex = B[0] - A[0], ey = B[1] - A[1], L = std::hypot(ex, ey);
    if (!(L > 2.0))
        return f;
    const V2 e = {ex / L, ey / L};
    const V2 n = line.n;
    // the window: 2 to 3 px (narrower windows did worse on small tags against the rendered truth), clear of the
    // corners by 1.5 px more than that
    const double w = std::min(3.0, std::max(2.0, L / 8.0));
    const double a = std::min(w + 1.5, 0.3 * L);
    const double h = w / kHalfSteps;
    const double kPi = 3.14159265358979323846;
    std::array<double, 2 * kHalfSteps + 1> v{};
    std::array<double, 2 * kHalfSteps> W{}, u{};
    double sw = 0.0, sw2 = 0.0;
    for (int i = 0; i < 2 * kHalfSteps; i++) {
        u[i] = (i - kHalfSteps + 0.5) * h;
        const double c = std::cos(kPi * u[i] / (2 * w));
        W[i] = c * c;
        sw += W[i], sw2 += W[i] * u[i] * u[i];
    }
    const double var_w = sw2 / sw;
    double S = 0, St = 0, So = 0, Stt = 0, Sto = 0, Sv = 0;
    // profiles 1 px apart from the corner A on (at most `samples`: wider apart on long edges), the last ones'
    // weights ramping to 0 at the end of the span so that a profile that comes or goes with the length is no jump
    const double span = L - 2 * a, dt = std::max(1.0, span / samples);
    for (int j = 0; j < samples + 1; j++) {
        const double t = a + (j + 0.5) * dt;
        const double ramp = std::min(1.0, (L - a - t) / dt);
        if (!(ramp > 0))
            break;
        const double bx = A[0] + t * e[0], by = A[1] + t * e[1];
        for (int i = 0; i <= 2 * kHalfSteps; i++) {
            const double s = (i - kHalfSteps) * h;
            v[i] = im.at(bx + s * n[0], by + s * n[1]);
        }
        double den = 0, num = 0, m2 = 0;
        for (int i = 0; i < 2 * kHalfSteps; i++) {
            const double g = (v[i + 1] - v[i]) / h;
            f.raw_gradient += W[i] * g;
            const double gc = std::max(0.0, sign * g) * W[i];
            den += gc, num += gc * u[i], m2 += gc * u[i] * u[i];
        }
        if (!(den > 0))
            continue;
        const double o = num / den;
        const double var = std::max(0.0, m2 / den - o * o);
        den *= ramp;
        S += den, St += den * t, So += den * o, Stt += den * t * t, Sto += den * t * o, Sv += den * var;
    }
    if (sign == 0.0)
        return f;
    f.strength = S;
    if (!(S > 1e-9))
        return f;
    f.t_mean = St / S;
    const double vt = Stt / S - f.t_mean * f.t_mean;
    if (!(vt > 1e-6 * L * L))
        return f;
    f.alpha = So / S;
    f.beta = (Sto / S - f.t_mean * So / S) / vt;
    // a Gaussian gradient under a Gaussian window: the windowed spread is var_w (1 - gain)
    f.gain = std::min(1.0, std::max(0.25, 1.0 - (Sv / S) / var_w));
    f.ok = true;
    return f;
}
}  // namespace

TagsRefineStats tags_refine_corners(const uint8_t *gray, int width, int height, int stride, TagsDetection &d,
                                    const TagsRefineOptions &opt)
{
    TagsRefineStats st;
    if (!opt.enabled) {
        st.why = "off";
        return st;
    }
    if (!gray || width < 2 || height < 2 || stride < width) {
        st.why = "no image";
        return st;
    }
    const Image im{gray, width, height, stride};
    std::array<V2, 4> c;
    for (int k = 0; k < 4; k++)
        c[k] = {d.corners_px[k][0], d.corners_px[k][1]};
    const V2 m = {(c[0][0] + c[1][0] + c[2][0] + c[3][0]) / 4, (c[0][1] + c[1][1] + c[2][1] + c[3][1]) / 4};
    std::array<Line, 4> lines;
    double min_edge = 1e300;
    for (int k = 0; k < 4; k++) {
        const V2 &A = c[k], &B = c[(k + 1) % 4];
        const double ex = B[0] - A[0], ey = B[1] - A[1], L = std::hypot(ex, ey);
        if (!(L > 2.0)) {
            st.why = "edge under 2 px";
            return st;
        }
        min_edge = std::min(min_edge, L);
        V2 n = {-ey / L, ex / L};
        if (n[0] * (A[0] + B[0] - 2 * m[0]) + n[1] * (A[1] + B[1] - 2 * m[1]) < 0)
            n = {-n[0], -n[1]};
        lines[k] = {n, n[0] * A[0] + n[1] * A[1]};
    }
    // the polarity, once from libapriltag's quad: dark inside (tag36h11 and the like) or light inside
    double raw = 0.0;
    for (int k = 0; k < 4; k++)
        raw += fit_edge(im, c[k], c[(k + 1) % 4], lines[k], opt.samples, 0.0).raw_gradient;
    if (!(std::fabs(raw) > 0)) {
        st.why = "no gradient";
        return st;
    }
    const double sign = raw > 0 ? 1.0 : -1.0;
    std::array<V2, 4> x = c;
    double damp = 1.0, prev_step = 1e300;
    bool converged = false;
    for (int it = 0; it < opt.max_iterations && !converged; it++) {
        st.iterations = it + 1;
        double step = 0.0;
        std::array<Line, 4> next = lines;
        for (int k = 0; k < 4; k++) {
            const V2 &A = x[k], &B = x[(k + 1) % 4];
            const EdgeFit f = fit_edge(im, A, B, lines[k], opt.samples, sign);
            if (!f.ok) {
                st.why = "an edge without gradient";
                return st;
            }
            const double L = std::hypot(B[0] - A[0], B[1] - A[1]);
            const V2 e = {(B[0] - A[0]) / L, (B[1] - A[1]) / L};
            const V2 &n = lines[k].n;
            const double da = damp * f.alpha / f.gain, db = damp * f.beta / f.gain;
            const V2 P = {A[0] + f.t_mean * e[0] + da * n[0], A[1] + f.t_mean * e[1] + da * n[1]};
            // the new direction e + db n; its normal keeps pointing out
            V2 e2 = {e[0] + db * n[0], e[1] + db * n[1]};
            const double l2 = std::hypot(e2[0], e2[1]);
            e2 = {e2[0] / l2, e2[1] / l2};
            V2 n2 = {-e2[1], e2[0]};
            if (n2[0] * n[0] + n2[1] * n[1] < 0)
                n2 = {-n2[0], -n2[1]};
            next[k] = {n2, n2[0] * P[0] + n2[1] * P[1]};
            step = std::max(step, std::fabs(da) + std::fabs(db) * 0.5 * L);
        }
        lines = next;
        for (int k = 0; k < 4; k++)
            if (!intersect(lines[(k + 3) % 4], lines[k], x[k])) {
                st.why = "parallel edges";
                return st;
            }
        converged = step < opt.tolerance_px;
        if (step > prev_step)
            damp *= 0.5;  // growing: shorter steps (the fixed point is the same)
        prev_step = step;
    }
    if (!converged) {
        st.why = "not converged";
        return st;
    }
    for (int k = 0; k < 4; k++)
        st.shift_px = std::max(st.shift_px, std::hypot(x[k][0] - c[k][0], x[k][1] - c[k][1]));
    if (!(st.shift_px <= std::max(1.5, opt.max_shift_frac * min_edge))) {
        st.why = "moved too far";
        return st;
    }
    for (int k = 0; k < 4; k++)
        d.corners_px[k] = {x[k][0], x[k][1]};
    Line diag1, diag2;  // the centre: where the diagonals cross
    {
        const double ax = x[2][0] - x[0][0], ay = x[2][1] - x[0][1], la = std::hypot(ax, ay);
        const double bx = x[3][0] - x[1][0], by = x[3][1] - x[1][1], lb = std::hypot(bx, by);
        diag1 = {{-ay / la, ax / la}, (-ay * x[0][0] + ax * x[0][1]) / la};
        diag2 = {{-by / lb, bx / lb}, (-by * x[1][0] + bx * x[1][1]) / lb};
        V2 ctr;
        if (intersect(diag1, diag2, ctr))
            d.center_px = {ctr[0], ctr[1]};
    }
    st.refined = true;
    st.why = "";
    return st;
}

}  // namespace rigsync
