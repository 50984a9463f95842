// Error-state EKF core: fixed-size Eigen per state dimension, block-sparse propagation, Joseph-form update.
#include "ekf.hpp"

#include <Eigen/Cholesky>
#include <cmath>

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

// One 3x3 block of the transition matrix: identity, a scalar times identity, or general.
struct TransitionBlock {
    int row, col;  // offsets
    enum { identity, scalar, general } kind;
    double s;
    Mat3 m;
};

template <int N>
class EkfImpl final : public Ekf {
    using MatN = Eigen::Matrix<double, N, N>;
    using VecN = Eigen::Matrix<double, N, 1>;

public:
    EkfImpl(const StateLayout &l, const EarthModel &earth, const ProcessNoise &noise) : earth_(earth), noise_(noise)
    {
        layout_ = l;
        p_.setZero();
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
        x.q_site_from_body = quat_exp(-w_ie * dt) * x.q_site_from_body * quat_exp(dth);
        x.q_site_from_body.normalize();

        // transition matrix, block by block
        nblocks_ = 0;
        const StateLayout &L = layout_;
        const int ip = L.at(Block::pos), iv = L.at(Block::vel), ia = L.at(Block::att);
        const int iba = L.at(Block::accel_bias), ibg = L.at(Block::gyro_bias);
        add_identity(ip, ip);
        add_scalar(ip, iv, dt);
        add_general(iv, iv, Mat3::Identity() - 2.0 * dt * skew(w_ie));
        add_general(iv, ia, -skew(dv_site));
        add_general(iv, iba, -c * dt);
        add_general(ia, ia, Mat3::Identity() - dt * skew(w_ie));
        add_general(ia, ibg, -c * dt);
        const double fa = std::exp(-dt / noise_.accel_bias_tau_s), fg = std::exp(-dt / noise_.gyro_bias_tau_s);
        add_scalar(iba, iba, fa);
        add_scalar(ibg, ibg, fg);
        if (L.has(Block::accel_scale)) {
            add_general(iv, L.at(Block::accel_scale), -c * dv.asDiagonal());
            add_identity(L.at(Block::accel_scale), L.at(Block::accel_scale));
        }
        if (L.has(Block::gyro_scale)) {
            add_general(ia, L.at(Block::gyro_scale), -c * dth.asDiagonal());
            add_identity(L.at(Block::gyro_scale), L.at(Block::gyro_scale));
        }
        if (L.has(Block::cam_misalign))
            add_identity(L.at(Block::cam_misalign), L.at(Block::cam_misalign));

        // P F' then F P F': both passes work on contiguous block columns; P symmetric gives (P F')' = F P
        apply_cols(fp_, p_);
        tp_ = fp_.transpose();
        apply_cols(p_, tp_);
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
        symmetrise();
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
        Eigen::Matrix<double, M, N> h = Eigen::Matrix<double, M, N>::Zero();
        for (int k = 0; k < m.nparts; k++) {
            const int o = layout_.at(m.parts[k].block);
            if (o < 0)
                continue;  // an inactive block: its error is held at zero
            h.template middleCols<3>(o) += m.parts[k].h;
        }
        const VecM r = m.residual;
        const MatM rm = m.r;
        const Eigen::Matrix<double, N, M> pht = p_ * h.transpose();
        MatM s = h * pht + rm;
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
        // Joseph form: P = (I - K H) P (I - K H)' + K R K'
        MatN a = MatN::Identity();
        a.noalias() -= k * h;
        fp_.noalias() = a * p_;
        p_.noalias() = fp_ * a.transpose();
        p_.noalias() += k * rm * k.transpose();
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

    bool covariance_finite() const override { return p_.allFinite(); }

private:
    // dst = src * F' computed block column by block column: dst.col(r) = sum_c src.col(c) * F_rc'
    void apply_cols(MatN &dst, const MatN &src) const
    {
        for (int k = 0; k < nblocks_; k++) {
            const TransitionBlock &b = blocks_[k];
            const bool first = first_in_row(k);
            auto d = dst.template middleCols<3>(b.row);
            auto sc = src.template middleCols<3>(b.col);
            if (b.kind == TransitionBlock::identity) {
                if (first) d = sc; else d += sc;
            } else if (b.kind == TransitionBlock::scalar) {
                if (first) d = b.s * sc; else d += b.s * sc;
            } else {
                if (first) d.noalias() = sc * b.m.transpose(); else d.noalias() += sc * b.m.transpose();
            }
        }
    }

    TransitionBlock &add_block(int r, int c, decltype(TransitionBlock::kind) kind)
    {
        TransitionBlock &b = blocks_[nblocks_++];
        b.row = r;
        b.col = c;
        b.kind = kind;
        b.s = 1.0;
        return b;
    }
    void add_identity(int r, int c) { add_block(r, c, TransitionBlock::identity); }
    void add_scalar(int r, int c, double s) { add_block(r, c, TransitionBlock::scalar).s = s; }
    void add_general(int r, int c, const Mat3 &m) { add_block(r, c, TransitionBlock::general).m = m; }
    bool first_in_row(int k) const
    {
        for (int j = 0; j < k; j++)
            if (blocks_[j].row == blocks_[k].row)
                return false;
        return true;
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
    std::array<TransitionBlock, 24> blocks_;
    int nblocks_ = 0;
};

}  // namespace

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
{
    switch (layout.dim) {
    case 15: return std::make_unique<EkfImpl<15>>(layout, earth, noise);
    case 18: return std::make_unique<EkfImpl<18>>(layout, earth, noise);
    case 21: return std::make_unique<EkfImpl<21>>(layout, earth, noise);
    case 24: return std::make_unique<EkfImpl<24>>(layout, earth, noise);
    default: return nullptr;
    }
}

}  // namespace rigsync
