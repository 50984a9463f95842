// Error-state EKF core: fixed-size Eigen per state dimension, block-sparse propagation, Joseph-form update.
#include "ekf.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstring>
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

template <int N>
class EkfImpl final : public Ekf {
    using MatN = Eigen::Matrix<double, N, N>;
    using VecN = Eigen::Matrix<double, N, 1>;

public:
    EkfImpl(const StateLayout &l, const EarthModel &earth, const ProcessNoise &noise) : earth_(earth), noise_(noise)
    {
        layout_ = l;
        p_.setZero();
        f_.vsa.setZero();
        f_.asg.setZero();
    }

    void propagate(const ImuInterval &imu) override
    {
        const double dt = imu.dt_s;
        if (!(dt > 0.0))
            return;
        const Mat3 c = x.q_site_from_body.toRotationMatrix();
        const Vec3 &w_ie = earth_.omega_ie_site_rad_s;
        // corrected increments: measured = (1 + s) * true + bias * dt
        const Vec3 dth = (imu.dtheta_rad - x.gyro_bias_rad_s * dt).cwiseQuotient(Vec3::Ones() + x.gyro_scale);
        Vec3 dv = (imu.dvel_m_s - x.accel_bias_m_s2 * dt).cwiseQuotient(Vec3::Ones() + x.accel_scale);
        dv += 0.5 * dth.cross(dv);  // rotation of the specific force during the interval
        // the site frame turns with the Earth during the interval too (half of it, to first order)
        const Vec3 dv_site = c * dv - 0.5 * dt * w_ie.cross(c * dv);

        // nominal strapdown in the Earth-fixed site frame
        const Vec3 v_old = x.v_m_s;
        x.v_m_s = v_old + dv_site + (earth_.g_site_m_s2 - 2.0 * w_ie.cross(v_old)) * dt;
        x.p_m += 0.5 * (v_old + x.v_m_s) * dt;
        if (dt != cache_.dt) {
            // what depends on dt alone (nearly every interval has the nominal one): computed once per dt
            cache_.dt = dt;
            cache_.q_earth = quat_exp(-w_ie * dt);
            cache_.vv = Mat3::Identity() - 2.0 * dt * skew(w_ie);
            cache_.aa = Mat3::Identity() - dt * skew(w_ie);
            cache_.fa = std::exp(-dt / noise_.accel_bias_tau_s);
            cache_.fg = std::exp(-dt / noise_.gyro_bias_tau_s);
        }
        x.q_site_from_body = cache_.q_earth * x.q_site_from_body * quat_exp(dth);
        x.q_site_from_body.normalize();

        // the transition matrix F, by named block (identity where not set)
        const StateLayout &L = layout_;
        const int ip = L.at(Block::pos), iv = L.at(Block::vel), ia = L.at(Block::att);
        const int iba = L.at(Block::accel_bias), ibg = L.at(Block::gyro_bias);
        Transition &f = f_;
        f.dt = dt;
        f.vv = cache_.vv;
        f.va = -skew(dv_site);
        f.vba = -c * dt;
        f.aa = cache_.aa;
        f.abg = -c * dt;
        const double fa = cache_.fa, fg = cache_.fg;
        f.fa = fa;
        f.fg = fg;
        if (L.has(Block::accel_scale))
            f.vsa = -c * dv.asDiagonal();
        if (L.has(Block::gyro_scale))
            f.asg = -c * dth.asDiagonal();

        // F P F' block-wise: T = P F' on contiguous block columns, F P = T' (P symmetric), P = (F P) F' the same
        // way, then the upper triangle mirrored so P stays exactly symmetric
        times_ft<false>(tp_, p_);
        times_ft<true>(p_, tp_);
        mirror_upper();
        // discrete process noise on the block diagonal
        const double qv = noise_.vrw_m_s_sqrt_s * noise_.vrw_m_s_sqrt_s * dt;
        const double qa = noise_.arw_rad_sqrt_s * noise_.arw_rad_sqrt_s * dt;
        const double qba = noise_.accel_bias_sigma_m_s2 * noise_.accel_bias_sigma_m_s2 * (1.0 - fa * fa);
        const double qbg = noise_.gyro_bias_sigma_rad_s * noise_.gyro_bias_sigma_rad_s * (1.0 - fg * fg);
        const double qp = noise_.pos_rw_m_sqrt_s * noise_.pos_rw_m_sqrt_s * dt;
        add_diag(ip, qp);
        add_diag(iv, qv);
        add_diag(ia, qa);
        add_diag(iba, qba);
        add_diag(ibg, qbg);
        const double qs = noise_.scale_rw_per_sqrt_s * noise_.scale_rw_per_sqrt_s * dt;
        if (L.has(Block::accel_scale)) add_diag(L.at(Block::accel_scale), qs);
        if (L.has(Block::gyro_scale)) add_diag(L.at(Block::gyro_scale), qs);
        if (L.has(Block::cam_misalign))
            add_diag(L.at(Block::cam_misalign), noise_.misalign_rw_rad_sqrt_s * noise_.misalign_rw_rad_sqrt_s * dt);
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
            pht.noalias() += p_.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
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
        fp_ = p_;
        fp_.noalias() -= k.lazyProduct(pht.transpose());
        Eigen::Matrix<double, N, M> bht = Eigen::Matrix<double, N, M>::Zero();
        for (int q = 0; q < nh; q++)
            bht.noalias() += fp_.template middleCols<3>(ho[q]).lazyProduct(hb[q].transpose());
        const Eigen::Matrix<double, N, M> kr = k * rm;
        p_ = fp_;
        p_.noalias() -= bht.lazyProduct(k.transpose());
        p_.noalias() += kr.lazyProduct(k.transpose());
        symmetrise();
        inject(dx);
        res.accepted = true;
        return res;
    }

    Mat3 cov(Block a, Block b) const override
    {
        const int oa = layout_.at(a), ob = layout_.at(b);
        if (oa < 0 || ob < 0)
            return Mat3::Zero();
        return p_.template block<3, 3>(oa, ob);
    }

    void reset_block(Block b, const Mat3 &c) override
    {
        const int o = layout_.at(b);
        if (o < 0)
            return;
        p_.template middleRows<3>(o).setZero();
        p_.template middleCols<3>(o).setZero();
        p_.template block<3, 3>(o, o) = 0.5 * (c + c.transpose());
    }

    void save(EkfSnapshot &s) const override
    {
        s.x = x;
        s.p.template topLeftCorner<N, N>() = p_;
    }

    void restore(const EkfSnapshot &s) override
    {
        x = s.x;
        p_ = s.p.template topLeftCorner<N, N>();
    }

    bool covariance_finite() const override
    {
        // x - x is exactly 0 for every finite x and NaN otherwise: one vectorised sum instead of 2 N^2 tests
        return std::isfinite((p_ - p_).sum());
    }

private:
    // dst = src F', three contiguous columns at a time. F is the identity but for the blocks of the p, v, att and
    // bias rows; those blocks sit at fixed offsets (StateLayout::make's order), the optional ones after them.
    typedef double V2d __attribute__((vector_size(16)));
    struct Coeffs {
        double dt, fa, fg;
        const double *vv, *va, *vba, *aa, *abg;  // 3x3 row-major
    };
    template <class V>
    static V load(const double *p)
    {
        V v;
        std::memcpy(&v, p, sizeof v);
        return v;
    }
    template <class V>
    static void store(double *p, V v)
    {
        std::memcpy(p, &v, sizeof v);
    }
    // rows [r, r + lanes) of dst = src F'; Upper: only the column blocks that reach the diagonal or beyond
    template <class V, bool Upper>
    static void ft_rows(double *__restrict d, const double *__restrict s, int r, const Coeffs &k)
    {
        const bool want_p = !Upper || r <= kP + 2, want_v = !Upper || r <= kV + 2, want_a = !Upper || r <= kA + 2;
        const bool want_ba = !Upper || r <= kBa + 2;
        auto S = [&](int col) { return load<V>(s + col * N + r); };
        // pass 1 writes its result transposed (dst = (src F')' = F src), so pass 2 reads F P without a transpose
        auto D = [&](int col, V v) {
            if constexpr (Upper) {
                store<V>(d + col * N + r, v);
            } else if constexpr (std::is_same_v<V, double>) {
                d[r * N + col] = v;
            } else {
                d[r * N + col] = v[0];
                d[(r + 1) * N + col] = v[1];
            }
        };
        const V v0 = S(kV), v1 = S(kV + 1), v2 = S(kV + 2);
        const V a0 = S(kA), a1 = S(kA + 1), a2 = S(kA + 2);
        const V b0 = S(kBa), b1 = S(kBa + 1), b2 = S(kBa + 2);
        const V g0 = S(kBg), g1 = S(kBg + 1), g2 = S(kBg + 2);
        if (want_p) {
            D(kP, S(kP) + k.dt * v0);
            D(kP + 1, S(kP + 1) + k.dt * v1);
            D(kP + 2, S(kP + 2) + k.dt * v2);
        }
        for (int c = 0; c < 3; c++) {
            const double *vv = k.vv + 3 * c, *va = k.va + 3 * c, *vba = k.vba + 3 * c;
            const double *aa = k.aa + 3 * c, *abg = k.abg + 3 * c;
            if (want_v)
                D(kV + c, (v0 * vv[0] + v1 * vv[1] + v2 * vv[2]) + (a0 * va[0] + a1 * va[1] + a2 * va[2]) +
                              (b0 * vba[0] + b1 * vba[1] + b2 * vba[2]));
            if (want_a)
                D(kA + c, (a0 * aa[0] + a1 * aa[1] + a2 * aa[2]) + (g0 * abg[0] + g1 * abg[1] + g2 * abg[2]));
        }
        if (want_ba) {
            D(kBa, k.fa * b0);
            D(kBa + 1, k.fa * b1);
            D(kBa + 2, k.fa * b2);
        }
        D(kBg, k.fg * g0);
        D(kBg + 1, k.fg * g1);
        D(kBg + 2, k.fg * g2);
    }

    // !Upper: dst = (src F')' = F src (src symmetric). Upper: dst = src F', only what the upper triangle of dst
    // needs (the lower one is mirrored from it afterwards)
    template <bool Upper>
    void times_ft(MatN &dst, const MatN &src) const
    {
        const Transition &f = f_;
        // coefficients in locals so the row loop below keeps them in registers
        double vv[9], va[9], vba[9], aa[9], abg[9];
        for (int c = 0; c < 3; c++)
            for (int k = 0; k < 3; k++) {
                vv[3 * c + k] = f.vv(c, k);
                va[3 * c + k] = f.va(c, k);
                vba[3 * c + k] = f.vba(c, k);
                aa[3 * c + k] = f.aa(c, k);
                abg[3 * c + k] = f.abg(c, k);
            }
        const Coeffs k{f.dt, f.fa, f.fg, vv, va, vba, aa, abg};
        // two rows at a time in SSE2 lanes (GCC/Clang vector extension; the same operations, lane by lane, as the
        // scalar tail), column-major storage
        int r = 0;
        for (; r + 1 < N; r += 2)
            ft_rows<V2d, Upper>(dst.data(), src.data(), r, k);
        if (r < N)
            ft_rows<double, Upper>(dst.data(), src.data(), r, k);
        if constexpr (N > kCore) {
            const int isa = layout_.at(Block::accel_scale), isg = layout_.at(Block::gyro_scale);
            if constexpr (Upper) {
                dst.template rightCols<N - kCore>() = src.template rightCols<N - kCore>();
                if (isa >= 0)
                    dst.template middleCols<3>(kV).noalias() += src.template middleCols<3>(isa) * f.vsa.transpose();
                if (isg >= 0)
                    dst.template middleCols<3>(kA).noalias() += src.template middleCols<3>(isg) * f.asg.transpose();
            } else {
                dst.template bottomRows<N - kCore>() = src.template rightCols<N - kCore>().transpose();
                if (isa >= 0)
                    dst.template middleRows<3>(kV).noalias() +=
                        (src.template middleCols<3>(isa) * f.vsa.transpose()).transpose();
                if (isg >= 0)
                    dst.template middleRows<3>(kA).noalias() +=
                        (src.template middleCols<3>(isg) * f.asg.transpose()).transpose();
            }
        }
    }

    void mirror_upper()
    {
        for (int col = 0; col < N; col++)
            for (int r = col + 1; r < N; r++)
                p_(r, col) = p_(col, r);
    }

    void add_diag(int o, double q)
    {
        for (int i = 0; i < 3; i++)
            p_(o + i, o + i) += q;
    }
    void symmetrise()
    {
        // keep P exactly symmetric: the mean of both triangles
        tp_ = p_.transpose();
        p_ = 0.5 * (p_ + tp_);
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
    MatN p_;
    MatN fp_, tp_;
    // F's blocks other than identity: p-v (dt I), v-v, v-att, v-accel bias, att-att, att-gyro bias, the bias
    // decays (scalar), and the optional v-accel scale and att-gyro scale couplings
    struct Transition {
        double dt = 0.0, fa = 1.0, fg = 1.0;
        Mat3 vv, va, vba, aa, abg, vsa, asg;
    };
    static constexpr int kP = 0, kV = 3, kA = 6, kBa = 9, kBg = 12, kCore = 15;
    Transition f_;
    struct DtCache {
        double dt = -1.0, fa = 1.0, fg = 1.0;
        Quat q_earth = Quat::Identity();
        Mat3 vv = Mat3::Identity(), aa = Mat3::Identity();
    } cache_;
};

}  // namespace

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
{
    // the propagation relies on the core blocks' fixed offsets
    if (layout.at(Block::pos) != 0 || layout.at(Block::vel) != 3 || layout.at(Block::att) != 6 ||
        layout.at(Block::accel_bias) != 9 || layout.at(Block::gyro_bias) != 12)
        return nullptr;
    switch (layout.dim) {
    case 15: return std::make_unique<EkfImpl<15>>(layout, earth, noise);
    case 18: return std::make_unique<EkfImpl<18>>(layout, earth, noise);
    case 21: return std::make_unique<EkfImpl<21>>(layout, earth, noise);
    case 24: return std::make_unique<EkfImpl<24>>(layout, earth, noise);
    default: return nullptr;
    }
}

}  // namespace rigsync
