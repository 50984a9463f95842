// Error-state EKF core: fixed-size Eigen per state dimension, block-sparse propagation, Joseph-form update.
#include "ekf.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <iterator>
#include <type_traits>

namespace rigsync {

const char *block_name(Block b)
{
    switch (b) {
    case Block::pos: return "pos";
    case Block::vel: return "vel";
    case Block::att: return "att";
    case Block::accel_bias: return "accel_bias";
    case Block::gyro_bias: return "gyro_bias";
    case Block::accel_scale: return "accel_scale";
    case Block::gyro_scale: return "gyro_scale";
    case Block::cam_misalign: return "cam_misalign";
    default: return "?";
    }
}

StateLayout StateLayout::make(bool accel_scale, bool gyro_scale, bool cam_misalign)
{
    StateLayout l;
    l.offset.fill(-1);
    auto add = [&](Block b) {
        l.offset[(int)b] = l.dim;
        l.dim += 3;
    };
    add(Block::pos);
    add(Block::vel);
    add(Block::att);
    add(Block::accel_bias);
    add(Block::gyro_bias);
    if (accel_scale)
        add(Block::accel_scale);
    if (gyro_scale)
        add(Block::gyro_scale);
    if (cam_misalign)
        add(Block::cam_misalign);
    return l;
}

namespace {

// ---- covariance propagation kernels: F P F' block by block, in SIMD lanes of 2, 4 or 8 doubles ----
//
// P is stored column-major with its row count padded to NP (a multiple of 8; padding rows and columns are zero),
// so every column is a whole number of vectors at any width. The same generic code runs at each width: every
// lane performs the same operations in the same order (no FMA: the library is built with -ffp-contract=off), so
// the result is bit-for-bit the same whichever width the CPU offers; the width is only chosen at run time.
#define RS_INLINE inline __attribute__((always_inline))
typedef double V2 __attribute__((vector_size(16)));
typedef double V4 __attribute__((vector_size(32)));
typedef double V8 __attribute__((vector_size(64)));
typedef long long M2 __attribute__((vector_size(16)));
typedef long long M4 __attribute__((vector_size(32)));
typedef long long M8 __attribute__((vector_size(64)));

// F's blocks other than identity: p-v (dt I), v-v, v-att, v-accel bias, att-att, att-gyro bias, the bias decays
// (scalar), and the optional v-accel scale and att-gyro scale couplings; 3x3 blocks row-major
struct PropCoeffs {
    double dt = 0.0, fa = 1.0, fg = 1.0;
    double vv[9], va[9], vba[9], aa[9], abg[9], vsa[9], asg[9];
    int isa = -1, isg = -1;  // offsets of the accel and gyro scale blocks (-1: not in the layout)
};
constexpr int kP = 0, kV = 3, kA = 6, kBa = 9, kBg = 12, kCore = 15;

template <class V>
RS_INLINE V vload(const double *p)
{
    V v;
    std::memcpy(&v, p, sizeof v);
    return v;
}
template <class V>
RS_INLINE void vstore(double *p, V v)
{
    std::memcpy(p, &v, sizeof v);
}
template <class V>
RS_INLINE V dot3(V x0, V x1, V x2, const double *row)
{
    return x0 * row[0] + x1 * row[1] + x2 * row[2];
}

// In-register transpose of L vectors of L lanes (butterfly stages of 1, 2, 4 lanes).
template <class V, class M>
RS_INLINE void tstage(V *x, int i, int h, M lo, M hi)
{
    const V a = x[i], b = x[i + h];
    x[i] = __builtin_shuffle(a, b, lo);
    x[i + h] = __builtin_shuffle(a, b, hi);
}
RS_INLINE void transpose(V2 *x) { tstage(x, 0, 1, M2{0, 2}, M2{1, 3}); }
RS_INLINE void transpose(V4 *x)
{
    for (int i : {0, 2})
        tstage(x, i, 1, M4{0, 4, 2, 6}, M4{1, 5, 3, 7});
    for (int i : {0, 1})
        tstage(x, i, 2, M4{0, 1, 4, 5}, M4{2, 3, 6, 7});
}
RS_INLINE void transpose(V8 *x)
{
    for (int i : {0, 2, 4, 6})
        tstage(x, i, 1, M8{0, 8, 2, 10, 4, 12, 6, 14}, M8{1, 9, 3, 11, 5, 13, 7, 15});
    for (int i : {0, 1, 4, 5})
        tstage(x, i, 2, M8{0, 1, 8, 9, 4, 5, 12, 13}, M8{2, 3, 10, 11, 6, 7, 14, 15});
    for (int i : {0, 1, 2, 3})
        tstage(x, i, 4, M8{0, 1, 2, 3, 8, 9, 10, 11}, M8{4, 5, 6, 7, 12, 13, 14, 15});
}

// Rows [r, r + L) of src F' (src is NP-padded, column-major). First pass (src = P, symmetric): the result is
// (P F')' = F P, written transposed through in-register L x L transposes, so the second pass reads F P by
// columns. Second pass (src = F P): dst = F P F', only the column blocks that reach the diagonal or beyond
// (the lower triangle is mirrored from the upper one afterwards).
template <class V, int L, int N, int NP, bool Second>
RS_INLINE void prop_rows(double *__restrict dst, const double *__restrict src, int r, const PropCoeffs &k)
{
    auto S = [&](int col) { return vload<V>(src + col * NP + r); };
    V out[NP];
    auto want = [&](int first_col) { return !Second || r <= first_col + 2; };
    auto put = [&](int col, V v) {
        if constexpr (Second)
            vstore<V>(dst + col * NP + r, v);
        else
            out[col] = v;
    };
    const V v0 = S(kV), v1 = S(kV + 1), v2 = S(kV + 2);
    const V a0 = S(kA), a1 = S(kA + 1), a2 = S(kA + 2);
    const V b0 = S(kBa), b1 = S(kBa + 1), b2 = S(kBa + 2);
    const V g0 = S(kBg), g1 = S(kBg + 1), g2 = S(kBg + 2);
    if (want(kP)) {
        put(kP, S(kP) + k.dt * v0);
        put(kP + 1, S(kP + 1) + k.dt * v1);
        put(kP + 2, S(kP + 2) + k.dt * v2);
    }
    for (int c = 0; c < 3; c++) {
        if (want(kV)) {
            V t = (dot3(v0, v1, v2, k.vv + 3 * c) + dot3(a0, a1, a2, k.va + 3 * c)) + dot3(b0, b1, b2, k.vba + 3 * c);
            if constexpr (N > kCore)
                if (k.isa >= 0)
                    t += dot3(S(k.isa), S(k.isa + 1), S(k.isa + 2), k.vsa + 3 * c);
            put(kV + c, t);
        }
        if (want(kA)) {
            V t = dot3(a0, a1, a2, k.aa + 3 * c) + dot3(g0, g1, g2, k.abg + 3 * c);
            if constexpr (N > kCore)
                if (k.isg >= 0)
                    t += dot3(S(k.isg), S(k.isg + 1), S(k.isg + 2), k.asg + 3 * c);
            put(kA + c, t);
        }
    }
    if (want(kBa)) {
        put(kBa, k.fa * b0);
        put(kBa + 1, k.fa * b1);
        put(kBa + 2, k.fa * b2);
    }
    put(kBg, k.fg * g0);
    put(kBg + 1, k.fg * g1);
    put(kBg + 2, k.fg * g2);
    for (int e = kCore; e < N; e++)  // the optional blocks: identity rows of F
        if (!Second || r <= e)
            put(e, S(e));
    if constexpr (!Second) {
        for (int e = N; e < NP; e++)
            out[e] = V{};
        for (int c0 = 0; c0 < NP; c0 += L) {
            transpose(out + c0);
            for (int i = 0; i < L; i++)
                vstore<V>(dst + (r + i) * NP + c0, out[c0 + i]);
        }
    }
}

template <class V, int L, int N, int NP>
RS_INLINE void prop_kernel(double *__restrict p, double *__restrict t, const PropCoeffs &k)
{
    for (int r = 0; r < N; r += L)
        prop_rows<V, L, N, NP, false>(t, p, r, k);
    for (int r = 0; r < N; r += L)
        prop_rows<V, L, N, NP, true>(p, t, r, k);
    for (int col = 0; col < N; col++)
        for (int r = col + 1; r < N; r++)
            p[col * NP + r] = p[r * NP + col];
}

// x - x is exactly 0 for every finite x and NaN otherwise: one vectorised sum
template <class V, int NP>
RS_INLINE bool finite_kernel(const double *p)
{
    constexpr int L = (int)(sizeof(V) / sizeof(double));
    static_assert(NP * NP % (4 * L) == 0, "padded size");
    V acc[4] = {};  // four independent sums: not bound by the latency of one chain of adds
    for (int i = 0; i < NP * NP; i += 4 * L)
        for (int j = 0; j < 4; j++) {
            const V v = vload<V>(p + i + j * L);
            acc[j] += v - v;
        }
    const V a = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    double s = 0.0;
    for (int i = 0; i < L; i++)
        s += a[i];
    return std::isfinite(s);
}

template <int N, int NP>
void prop_sse2(double *p, double *t, const PropCoeffs &k) { prop_kernel<V2, 2, N, NP>(p, t, k); }
template <int N, int NP>
__attribute__((target("avx"))) void prop_avx(double *p, double *t, const PropCoeffs &k) { prop_kernel<V4, 4, N, NP>(p, t, k); }
template <int N, int NP>
__attribute__((target("avx512f"))) void prop_avx512(double *p, double *t, const PropCoeffs &k)
{
    prop_kernel<V8, 8, N, NP>(p, t, k);
}
template <int NP>
bool finite_sse2(const double *p) { return finite_kernel<V2, NP>(p); }
template <int NP>
__attribute__((target("avx"))) bool finite_avx(const double *p) { return finite_kernel<V4, NP>(p); }
template <int NP>
__attribute__((target("avx512f"))) bool finite_avx512(const double *p) { return finite_kernel<V8, NP>(p); }

template <int N>
class EkfImpl final : public Ekf {
    static constexpr int NP = (N + 7) / 8 * 8;
    using MatN = Eigen::Matrix<double, N, N>;
    using MatP = Eigen::Matrix<double, NP, NP>;
    using VecN = Eigen::Matrix<double, N, 1>;

public:
    EkfImpl(const StateLayout &l, const EarthModel &earth, const ProcessNoise &noise, EkfIsa isa)
        : earth_(earth), noise_(noise), isa_(isa)
    {
        layout_ = l;
        pp_.setZero();
        tt_.setZero();
        switch (isa) {
        case EkfIsa::avx512:
            prop_ = &prop_avx512<N, NP>;
            finite_ = &finite_avx512<NP>;
            break;
        case EkfIsa::avx:
            prop_ = &prop_avx<N, NP>;
            finite_ = &finite_avx<NP>;
            break;
        default:
            prop_ = &prop_sse2<N, NP>;
            finite_ = &finite_sse2<NP>;
            break;
        }
        std::fill(std::begin(k_.vsa), std::end(k_.vsa), 0.0);
        std::fill(std::begin(k_.asg), std::end(k_.asg), 0.0);
        k_.isa = l.at(Block::accel_scale);
        k_.isg = l.at(Block::gyro_scale);
    }

    EkfIsa isa() const override { return isa_; }

    void propagate(const ImuInterval &imu) override
    {
        const double dt = imu.dt_s;
        if (!(dt > 0.0))
            return;
        if (dt != cache_.dt)
            set_dt(dt);  // what depends on dt alone: nearly every interval has the nominal one
        PropCoeffs &k = k_;
        // the nominal state in plain scalars (3-vectors in SSE pairs stall on store forwarding)
        const Vec3 &w = earth_.omega_ie_site_rad_s, &g = earth_.g_site_m_s2;
        double c[9];  // C = R(q_site_from_body), row-major
        rot_of(x.q_site_from_body, c);
        // corrected increments: measured = (1 + s) * true + bias * dt
        // (a scale of exactly zero, as without the scale blocks, skips the division by 1: the same result)
        double dth[3], dv[3];
        for (int i = 0; i < 3; i++) {
            dth[i] = imu.dtheta_rad[i] - x.gyro_bias_rad_s[i] * dt;
            dv[i] = imu.dvel_m_s[i] - x.accel_bias_m_s2[i] * dt;
        }
        if (x.gyro_scale != Vec3::Zero())
            for (int i = 0; i < 3; i++)
                dth[i] /= 1.0 + x.gyro_scale[i];
        if (x.accel_scale != Vec3::Zero())
            for (int i = 0; i < 3; i++)
                dv[i] /= 1.0 + x.accel_scale[i];
        {
            // rotation of the specific force during the interval
            const double r0 = dth[1] * dv[2] - dth[2] * dv[1], r1 = dth[2] * dv[0] - dth[0] * dv[2],
                         r2 = dth[0] * dv[1] - dth[1] * dv[0];
            dv[0] += 0.5 * r0;
            dv[1] += 0.5 * r1;
            dv[2] += 0.5 * r2;
        }
        // the site frame turns with the Earth during the interval too (half of it, to first order)
        double cdv[3], dvs[3];
        for (int i = 0; i < 3; i++)
            cdv[i] = c[3 * i] * dv[0] + c[3 * i + 1] * dv[1] + c[3 * i + 2] * dv[2];
        dvs[0] = cdv[0] - 0.5 * dt * (w[1] * cdv[2] - w[2] * cdv[1]);
        dvs[1] = cdv[1] - 0.5 * dt * (w[2] * cdv[0] - w[0] * cdv[2]);
        dvs[2] = cdv[2] - 0.5 * dt * (w[0] * cdv[1] - w[1] * cdv[0]);

        // nominal strapdown in the Earth-fixed site frame (Coriolis with the old velocity)
        const double vo[3] = {x.v_m_s[0], x.v_m_s[1], x.v_m_s[2]};
        const double wv[3] = {w[1] * vo[2] - w[2] * vo[1], w[2] * vo[0] - w[0] * vo[2], w[0] * vo[1] - w[1] * vo[0]};
        for (int i = 0; i < 3; i++) {
            const double vn = vo[i] + dvs[i] + (g[i] - 2.0 * wv[i]) * dt;
            x.v_m_s[i] = vn;
            x.p_m[i] += 0.5 * (vo[i] + vn) * dt;
        }
        // q = q_earth(-w dt) q exp(dth), normalised
        const Quat dq = quat_exp(dth[0], dth[1], dth[2]);
        double q[4];
        qmul(cache_.q_earth, x.q_site_from_body.w(), x.q_site_from_body.x(), x.q_site_from_body.y(),
             x.q_site_from_body.z(), q);
        const double q1[4] = {q[0], q[1], q[2], q[3]};
        qmul4(q1, dq, q);
        const double inv = 1.0 / std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        x.q_site_from_body = Quat(q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv);

        // the transition matrix F, by named block (identity where not set): v-att = -[dv_site]x, v-accel bias =
        // att-gyro bias = -C dt, and the optional v-accel scale = -C diag(dv), att-gyro scale = -C diag(dth)
        k.va[0] = 0.0, k.va[1] = dvs[2], k.va[2] = -dvs[1];
        k.va[3] = -dvs[2], k.va[4] = 0.0, k.va[5] = dvs[0];
        k.va[6] = dvs[1], k.va[7] = -dvs[0], k.va[8] = 0.0;
        for (int i = 0; i < 9; i++)
            k.vba[i] = k.abg[i] = -c[i] * dt;
        if (k.isa >= 0)
            for (int i = 0; i < 9; i++)
                k.vsa[i] = -c[i] * dv[i % 3];
        if (k.isg >= 0)
            for (int i = 0; i < 9; i++)
                k.asg[i] = -c[i] * dth[i % 3];

        // F P F' block-wise in SIMD lanes, the upper triangle mirrored so P stays exactly symmetric
        prop_(pp_.data(), tt_.data(), k);
        // discrete process noise on the block diagonal
        for (int i = 0; i < N; i++)
            pp_(i, i) += cache_.q_diag[i];
    }

    UpdateResult update(const Measurement &m) override
    {
        // fixed-size maths for the measurement dimensions in use (1, 2, 3, 6); others are refused
        switch (m.dim) {
        case 1: return update_fixed<1>(m);
        case 2: return update_fixed<2>(m);
        case 3: return update_fixed<3>(m);
        case 6: return update_fixed<6>(m);
        default: {
            UpdateResult r;
            r.numeric_failure = true;
            return r;
        }
        }
    }

    template <int M>
    UpdateResult update_fixed(const Measurement &m)
    {
        using MatM = Eigen::Matrix<double, M, M>;
        using VecM = Eigen::Matrix<double, M, 1>;
        UpdateResult res;
        auto P = this->P();
        // H is sparse: a few 3-wide blocks; every product with it runs over those blocks only
        std::array<Eigen::Matrix<double, M, 3>, 4> hb;
        std::array<int, 4> ho{};
        int nh = 0;
        for (int k = 0; k < m.nparts; k++) {
            const int o = layout_.at(m.parts[k].block);
            if (o < 0)
                continue;  // an inactive block: its error is held at zero
            ho[nh] = o;
            hb[nh++] = m.parts[k].h;
        }
        const VecM r = m.residual;
        const MatM rm = m.r;
        Eigen::Matrix<double, N, M> pht = Eigen::Matrix<double, N, M>::Zero();
        for (int q = 0; q < nh; q++)
            pht.noalias() += P.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
        MatM s = rm;
        for (int q = 0; q < nh; q++)
            s.noalias() += hb[q].lazyProduct(pht.template middleRows<3>(ho[q]));
        s = (0.5 * (s + s.transpose())).eval();
        res.s_diag = s.diagonal();
        MatM s_inv;
        if constexpr (M == 1) {
            if (!(s(0, 0) > 0.0)) {
                res.numeric_failure = true;
                return res;
            }
            s_inv(0, 0) = 1.0 / s(0, 0);
        } else {
            Eigen::LDLT<MatM> ldlt(s);
            if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
                res.numeric_failure = true;
                return res;
            }
            s_inv = ldlt.solve(MatM::Identity());
        }
        res.nis = r.dot(s_inv * r);
        if (!std::isfinite(res.nis)) {
            res.numeric_failure = true;
            return res;
        }
        if (m.gate_chi2 > 0.0) {
            res.test_ratio = res.nis / m.gate_chi2;
            if (res.test_ratio > 1.0)
                return res;
        }
        // K = P H' S^-1
        const Eigen::Matrix<double, N, M> k = pht * s_inv;
        const VecN dx = k * r;
        // Joseph form P = (I - K H) P (I - K H)' + K R K', factor by factor in O(N^2 M) without forming I - K H:
        // B = (I - K H) P = P - K (P H')' (P symmetric), then B (I - K H)' = B - (B H') K'
        fp_ = P;
        fp_.noalias() -= k.lazyProduct(pht.transpose());
        Eigen::Matrix<double, N, M> bht = Eigen::Matrix<double, N, M>::Zero();
        for (int q = 0; q < nh; q++)
            bht.noalias() += fp_.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
        const Eigen::Matrix<double, N, M> kr = k * rm;
        tp_ = fp_;
        tp_.noalias() -= bht.lazyProduct(k.transpose());
        tp_.noalias() += kr.lazyProduct(k.transpose());
        // keep P exactly symmetric: the mean of both triangles
        P = 0.5 * (tp_ + tp_.transpose());
        inject(dx);
        res.accepted = true;
        return res;
    }

    bool pose_cov(Mat3 &p, Mat3 &v, Mat3 &att) const override
    {
        const StateLayout &L = layout_;
        auto put = [&](Block b, Mat3 &dst) {
            const int k = L.at(b);
            for (int j = 0; j < 3; j++)
                for (int i = 0; i < 3; i++)
                    dst(i, j) = pp_(k + i, k + j);
        };
        put(Block::pos, p);
        put(Block::vel, v);
        put(Block::att, att);
        return finite_(pp_.data());
    }

    Mat3 cov(Block a, Block b) const override
    {
        const int oa = layout_.at(a), ob = layout_.at(b);
        if (oa < 0 || ob < 0)
            return Mat3::Zero();
        return P().template block<3, 3>(oa, ob);
    }

    void reset_block(Block b, const Mat3 &c) override
    {
        const int o = layout_.at(b);
        if (o < 0)
            return;
        auto P = this->P();
        P.template middleRows<3>(o).setZero();
        P.template middleCols<3>(o).setZero();
        P.template block<3, 3>(o, o) = 0.5 * (c + c.transpose());
    }

    void save(EkfSnapshot &s) const override
    {
        s.x = x;
        std::memcpy(s.p, pp_.data(), sizeof(double) * NP * NP);  // padding included: it is zero
    }

    void restore(const EkfSnapshot &s) override
    {
        x = s.x;
        std::memcpy(pp_.data(), s.p, sizeof(double) * NP * NP);
    }

    Eigen::MatrixXd covariance() const override { return P(); }

    void set_covariance(const Eigen::MatrixXd &p) override
    {
        if (p.rows() == N && p.cols() == N)
            P() = 0.5 * (p + p.transpose());
    }

    bool covariance_finite() const override { return finite_(pp_.data()); }

private:
    Eigen::Block<MatP, N, N> P() { return pp_.template topLeftCorner<N, N>(); }
    Eigen::Block<const MatP, N, N> P() const { return pp_.template topLeftCorner<N, N>(); }
    void set_dt(double dt)
    {
        const Vec3 &w_ie = earth_.omega_ie_site_rad_s;
        PropCoeffs &k = k_;
        cache_.dt = dt;
        cache_.q_earth = quat_exp(-w_ie * dt);
        store3(Mat3::Identity() - 2.0 * dt * skew(w_ie), k.vv);
        store3(Mat3::Identity() - dt * skew(w_ie), k.aa);
        k.dt = dt;
        k.fa = std::exp(-dt / noise_.accel_bias_tau_s);
        k.fg = std::exp(-dt / noise_.gyro_bias_tau_s);
        // discrete process noise: random walks grow with dt, the Gauss-Markov biases by sigma^2 (1 - f^2)
        const ProcessNoise &n = noise_;
        const double qv = n.vrw_m_s_sqrt_s * n.vrw_m_s_sqrt_s * dt;
        const double qa = n.arw_rad_sqrt_s * n.arw_rad_sqrt_s * dt;
        const double qba = n.accel_bias_sigma_m_s2 * n.accel_bias_sigma_m_s2 * (1.0 - k.fa * k.fa);
        const double qbg = n.gyro_bias_sigma_rad_s * n.gyro_bias_sigma_rad_s * (1.0 - k.fg * k.fg);
        const double qp = n.pos_rw_m_sqrt_s * n.pos_rw_m_sqrt_s * dt;
        const double qs = n.scale_rw_per_sqrt_s * n.scale_rw_per_sqrt_s * dt;
        const double qm = n.misalign_rw_rad_sqrt_s * n.misalign_rw_rad_sqrt_s * dt;
        const StateLayout &L = layout_;
        std::fill(std::begin(cache_.q_diag), std::end(cache_.q_diag), 0.0);
        auto set = [&](Block b, double q) {
            if (L.has(b))
                for (int i = 0; i < 3; i++)
                    cache_.q_diag[L.at(b) + i] = q;
        };
        set(Block::pos, qp);
        set(Block::vel, qv);
        set(Block::att, qa);
        set(Block::accel_bias, qba);
        set(Block::gyro_bias, qbg);
        set(Block::accel_scale, qs);
        set(Block::gyro_scale, qs);
        set(Block::cam_misalign, qm);
    }
    // rotation matrix of a unit quaternion, row-major
    static void rot_of(const Quat &q, double *c)
    {
        const double w = q.w(), x = q.x(), y = q.y(), z = q.z();
        const double tx = 2 * x, ty = 2 * y, tz = 2 * z;
        const double twx = tx * w, twy = ty * w, twz = tz * w, txx = tx * x, txy = ty * x, txz = tz * x;
        const double tyy = ty * y, tyz = tz * y, tzz = tz * z;
        c[0] = 1 - (tyy + tzz), c[1] = txy - twz, c[2] = txz + twy;
        c[3] = txy + twz, c[4] = 1 - (txx + tzz), c[5] = tyz - twx;
        c[6] = txz - twy, c[7] = tyz + twx, c[8] = 1 - (txx + tyy);
    }
    // Hamilton products a b, w x y z
    static void qmul(const Quat &a, double bw, double bx, double by, double bz, double *o)
    {
        const double aw = a.w(), ax = a.x(), ay = a.y(), az = a.z();
        o[0] = aw * bw - ax * bx - ay * by - az * bz;
        o[1] = aw * bx + ax * bw + ay * bz - az * by;
        o[2] = aw * by - ax * bz + ay * bw + az * bx;
        o[3] = aw * bz + ax * by - ay * bx + az * bw;
    }
    static void qmul4(const double *a, const Quat &b, double *o)
    {
        const double aw = a[0], ax = a[1], ay = a[2], az = a[3];
        const double bw = b.w(), bx = b.x(), by = b.y(), bz = b.z();
        o[0] = aw * bw - ax * bx - ay * by - az * bz;
        o[1] = aw * bx + ax * bw + ay * bz - az * by;
        o[2] = aw * by - ax * bz + ay * bw + az * bx;
        o[3] = aw * bz + ax * by - ay * bx + az * bw;
    }
    static void store3(const Mat3 &m, double *row_major)
    {
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                row_major[3 * i + j] = m(i, j);
    }
    void add_diag(int o, double q)
    {
        for (int i = 0; i < 3; i++)
            pp_(o + i, o + i) += q;
    }
    void inject(const VecN &dx)
    {
        const StateLayout &L = layout_;
        x.p_m += dx.template segment<3>(L.at(Block::pos));
        x.v_m_s += dx.template segment<3>(L.at(Block::vel));
        x.q_site_from_body = quat_exp(dx.template segment<3>(L.at(Block::att))) * x.q_site_from_body;
        x.q_site_from_body.normalize();
        x.accel_bias_m_s2 += dx.template segment<3>(L.at(Block::accel_bias));
        x.gyro_bias_rad_s += dx.template segment<3>(L.at(Block::gyro_bias));
        if (L.has(Block::accel_scale))
            x.accel_scale += dx.template segment<3>(L.at(Block::accel_scale));
        if (L.has(Block::gyro_scale))
            x.gyro_scale += dx.template segment<3>(L.at(Block::gyro_scale));
        if (L.has(Block::cam_misalign)) {
            x.q_body_from_camfix = x.q_body_from_camfix * quat_exp(dx.template segment<3>(L.at(Block::cam_misalign)));
            x.q_body_from_camfix.normalize();
        }
    }

    EarthModel earth_;
    ProcessNoise noise_;
    EkfIsa isa_;
    void (*prop_)(double *, double *, const PropCoeffs &) = nullptr;
    bool (*finite_)(const double *) = nullptr;
    MatP pp_;  // P, padded to NP rows and columns (zero padding)
    MatP tt_;  // scratch: F P, padded the same way
    MatN fp_, tp_;
    PropCoeffs k_;
    struct DtCache {
        double dt = -1.0;
        Quat q_earth = Quat::Identity();
        double q_diag[N];  // the process noise on P's diagonal
    } cache_;
};

}  // namespace

bool ekf_isa_supported(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::sse2: return true;
    case EkfIsa::avx: return __builtin_cpu_supports("avx");
    case EkfIsa::avx512: return __builtin_cpu_supports("avx512f");
    default: return false;
    }
}

const char *ekf_isa_name(EkfIsa isa)
{
    switch (isa) {
    case EkfIsa::sse2: return "sse2";
    case EkfIsa::avx: return "avx";
    case EkfIsa::avx512: return "avx512";
    default: return "?";
    }
}

EkfIsa ekf_isa_best()
{
    // RIGSYNC_EKF_ISA=sse2|avx|avx512 caps the width (tests, measurements); the result is the same at every width
    static const EkfIsa best = [] {
        EkfIsa cap = EkfIsa::avx512;
        if (const char *e = std::getenv("RIGSYNC_EKF_ISA")) {
            if (!std::strcmp(e, "sse2")) cap = EkfIsa::sse2;
            else if (!std::strcmp(e, "avx")) cap = EkfIsa::avx;
        }
        for (EkfIsa i : {EkfIsa::avx512, EkfIsa::avx})
            if ((int)i <= (int)cap && ekf_isa_supported(i))
                return i;
        return EkfIsa::sse2;
    }();
    return best;
}

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
{
    return ekf_create(layout, earth, noise, ekf_isa_best());
}

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise,
                                EkfIsa isa)
{
    // the propagation relies on the core blocks' fixed offsets
    if (layout.at(Block::pos) != 0 || layout.at(Block::vel) != 3 || layout.at(Block::att) != 6 ||
        layout.at(Block::accel_bias) != 9 || layout.at(Block::gyro_bias) != 12 || !ekf_isa_supported(isa))
        return nullptr;
    switch (layout.dim) {
    case 15: return std::make_unique<EkfImpl<15>>(layout, earth, noise, isa);
    case 18: return std::make_unique<EkfImpl<18>>(layout, earth, noise, isa);
    case 21: return std::make_unique<EkfImpl<21>>(layout, earth, noise, isa);
    case 24: return std::make_unique<EkfImpl<24>>(layout, earth, noise, isa);
    default: return nullptr;
    }
}

}  // namespace rigsync
