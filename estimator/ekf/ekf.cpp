// Error-state EKF: the filter around its model (ekf_model) and covariance kernels (cov_kernels): the Joseph-form
// update, the error injection and the API.
#include "ekf.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstring>

#include "cov_kernels.hpp"

namespace rigsync {

namespace {

// The interval terms of the last three interval lengths, each with Q's diagonal for the layout (a fix splits an
// interval in two, then the nominal one comes back); the least recently used is replaced.
class IntervalCache {
public:
    struct Entry {
        IntervalTerms terms;
        double q_diag[kMaxStateDim] = {};
        double q_diag_held[kMaxStateDim] = {};  // the same with the position held
        int64_t used = 0;
    };
    IntervalCache(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
        : layout_(layout), earth_(earth), noise_(noise)
    {
    }
    const Entry &get(double dt_s)
    {
        if (last_ && last_->terms.dt_s == dt_s)
            return *last_;
        Entry *lru = &entries_[0];
        for (Entry &e : entries_) {
            if (e.terms.dt_s == dt_s) {
                lru = &e;
                break;
            }
            if (e.used < lru->used)
                lru = &e;
        }
        if (lru->terms.dt_s != dt_s) {
            lru->terms = interval_terms(earth_, noise_, dt_s);
            process_noise_diagonal(layout_, lru->terms, lru->q_diag);
            process_noise_diagonal(layout_, lru->terms, lru->q_diag_held, true);
        }
        lru->used = ++clock_;
        last_ = lru;
        return *lru;
    }

private:
    StateLayout layout_;
    EarthModel earth_;
    ProcessNoise noise_;
    Entry entries_[3];
    Entry *last_ = nullptr;
    int64_t clock_ = 0;
};

// The filter for one state dimension N: P in padded storage (cov_kernels.hpp), the kernels or the reference.
template <int N>
class EkfImpl final : public Ekf {
    static constexpr int NP = cov_padded_dim(N);
    using MatN = Eigen::Matrix<double, N, N>;
    using MatP = Eigen::Matrix<double, NP, NP>;
    using VecN = Eigen::Matrix<double, N, 1>;

public:
    // simd: the kernels at the width isa, nullptr for the reference
    EkfImpl(const StateLayout &l, const EarthModel &earth, const ProcessNoise &noise, EkfIsa isa,
            const CovKernels *simd)
        : earth_(earth), isa_(isa), simd_(simd), intervals_(l, earth, noise)
    {
        layout_ = l;
        pp_.setZero();
        fp_.setZero();
        joseph_.setZero();  // its padding columns are never written
    }

    EkfIsa isa() const override { return isa_; }

    void propagate(const ImuInterval &imu) override
    {
        if (!(imu.dt_s > 0.0))
            return;
        const IntervalCache::Entry &interval = intervals_.get(imu.dt_s);
        const bool held = x.position_held;
        const Transition F = strapdown(x, imu, earth_, interval.terms);
        if (simd_) {
            finite_p_ = simd_->propagate(pp_.data(), fp_.data(), layout_, F,
                                         held ? interval.q_diag_held : interval.q_diag);
        } else {
            auto p = P();
            propagate_covariance_reference(layout_, F, interval.terms, p, held);
            finite_p_ = p.allFinite();
        }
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
        using MatPM = Eigen::Matrix<double, NP, M>;  // on the padded storage: zero padding rows stay zero
        UpdateResult res;
        // H is sparse: a few 3-wide blocks; every product with it runs over those blocks only
        std::array<Eigen::Matrix<double, M, 3>, 4> h_block;
        std::array<int, 4> h_at{};
        int nh = 0;
        for (int i = 0; i < m.nparts; i++) {
            const int at = layout_.at(m.parts[i].block);
            if (at < 0)
                continue;  // an inactive block: its error is held at zero
            h_at[nh] = at;
            h_block[nh++] = m.parts[i].h;
        }
        const VecM residual = m.residual;
        const MatM r = m.r;
        MatPM pht = MatPM::Zero();  // P H'
        for (int i = 0; i < nh; i++)
            pht.noalias() += pp_.template middleCols<3>(h_at[i]).lazyProduct(h_block[i].transpose());
        MatM s = r;  // S = H P H' + R
        for (int i = 0; i < nh; i++)
            s.noalias() += h_block[i].lazyProduct(pht.template middleRows<3>(h_at[i]));
        s = (0.5 * (s + s.transpose())).eval();
        res.s_diag = s.diagonal();
        MatM s_inv;
        if constexpr (M == 1) {
            if (!(s(0, 0) > 0.0)) {
                res.numeric_failure = true;
                return res;
            }
            s_inv(0, 0) = 1.0 / s(0, 0);
            res.log_det_s = std::log(s(0, 0));
        } else {
            Eigen::LDLT<MatM> ldlt(s);
            if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
                res.numeric_failure = true;
                return res;
            }
            s_inv = ldlt.solve(MatM::Identity());
            res.log_det_s = ldlt.vectorD().array().log().sum();
        }
        res.nis = residual.dot(s_inv * residual);
        if (!std::isfinite(res.nis)) {
            res.numeric_failure = true;
            return res;
        }
        if (m.gate_chi2 > 0.0) {
            res.test_ratio = res.nis / m.gate_chi2;
            if (res.test_ratio > 1.0)
                return res;
        }
        const MatPM gain = pht * s_inv;  // the Kalman gain K = P H' S^-1
        const VecN dx = (gain * residual).template head<N>();
        if (simd_) {
            // Joseph form P = (I - K H) P (I - K H)' + K R K' factor by factor without forming I - K H:
            // B = (I - K H) P = P - K (P H')' (P symmetric), then B (I - K H)' = B - (B H') K'
            simd_->joseph_first[M](joseph_.data(), pp_.data(), gain.data(), pht.data());
            MatPM bht = MatPM::Zero();
            for (int i = 0; i < nh; i++)
                bht.noalias() += joseph_.template middleCols<3>(h_at[i]).lazyProduct(h_block[i].transpose());
            const MatPM kr = gain * r;
            finite_p_ = simd_->joseph_second[M](pp_.data(), joseph_.data(), gain.data(), bht.data(), kr.data());
        } else {
            // the reference: the Joseph form as written
            Eigen::Matrix<double, M, N> h = Eigen::Matrix<double, M, N>::Zero();
            for (int i = 0; i < nh; i++)
                h.template middleCols<3>(h_at[i]) += h_block[i];
            const Eigen::Matrix<double, N, M> k = gain.template topRows<N>();
            const MatN i_kh = MatN::Identity() - k * h;
            const MatN p = i_kh * P() * i_kh.transpose() + k * r * k.transpose();
            P() = 0.5 * (p + p.transpose());
            finite_p_ = P().allFinite();
        }
        reset_rotations(dx);
        inject(dx);
        res.accepted = true;
        return res;
    }

    bool pose_cov(Mat3 &p, Mat3 &v, Mat3 &att) const override
    {
        const StateLayout &L = layout_;
        auto put = [&](Block b, Mat3 &dst) {
            const int at = L.at(b);
            for (int j = 0; j < 3; j++)
                for (int i = 0; i < 3; i++)
                    dst(i, j) = pp_(at + i, at + j);
        };
        put(Block::pos, p);
        put(Block::vel, v);
        put(Block::att, att);
        return finite_p_;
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
        finite_p_ = p_finite();
    }

    void save(EkfSnapshot &s) const override
    {
        s.x = x;
        std::memcpy(s.p, pp_.data(), sizeof(double) * NP * NP);  // padding included: it is zero
        s.p_finite = finite_p_;
    }

    void restore(const EkfSnapshot &s) override
    {
        x = s.x;
        std::memcpy(pp_.data(), s.p, sizeof(double) * NP * NP);
        finite_p_ = s.p_finite;
    }

    Eigen::MatrixXd covariance() const override { return P(); }

    void set_covariance(const Eigen::MatrixXd &p) override
    {
        if (p.rows() == N && p.cols() == N)
            P() = 0.5 * (p + p.transpose());
        finite_p_ = p_finite();
    }

    bool covariance_finite() const override { return finite_p_; }

private:
    Eigen::Block<MatP, N, N> P() { return pp_.template topLeftCorner<N, N>(); }
    Eigen::Block<const MatP, N, N> P() const { return pp_.template topLeftCorner<N, N>(); }
    bool p_finite() const { return simd_ ? simd_->finite(pp_.data()) : P().allFinite(); }

    // The error's reset at the injection (ekf_model.hpp, so3_left_jacobian): P <- G P G', G the identity but for
    // the rotation blocks, J_l(d) on the attitude and J_l(-d) on the misalignment (a right error). Plain Eigen on
    // the stored P: the same operations at every width.
    void reset_rotations(const VecN &dx)
    {
        const int a = layout_.at(Block::att);
        reset_block_rows(a, so3_left_jacobian(dx.template segment<3>(a)));
        if (layout_.has(Block::cam_misalign)) {
            const int m = layout_.at(Block::cam_misalign);
            reset_block_rows(m, so3_left_jacobian(-dx.template segment<3>(m)));
        }
    }

    // P <- G P G' for G the identity but g on the block at offset o; exactly symmetric.
    void reset_block_rows(int o, const Mat3 &g)
    {
        auto P = this->P();
        Eigen::Matrix<double, 3, N> rows = g * P.template middleRows<3>(o);  // G P, the block's rows
        const Mat3 d = rows.template middleCols<3>(o) * g.transpose();       // g P_oo g'
        rows.template middleCols<3>(o) = 0.5 * (d + d.transpose());
        P.template middleRows<3>(o) = rows;
        P.template middleCols<3>(o) = rows.transpose();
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
    EkfIsa isa_;
    const CovKernels *simd_;  // nullptr: the reference
    IntervalCache intervals_;
    bool finite_p_ = true;    // every entry of P is finite (kept by every change of P)
    MatP pp_;                 // P, padded to NP rows and columns (zero padding)
    MatP fp_;                 // propagation scratch: F P
    MatP joseph_;             // update scratch: B, then T
};

}  // namespace

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise)
{
    return ekf_create(layout, earth, noise, ekf_isa_best());
}

std::unique_ptr<Ekf> ekf_create(const StateLayout &layout, const EarthModel &earth, const ProcessNoise &noise,
                                EkfIsa isa)
{
    // the kernels rely on the core blocks' fixed offsets
    if (layout.at(Block::pos) != 0 || layout.at(Block::vel) != 3 || layout.at(Block::att) != 6 ||
        layout.at(Block::accel_bias) != 9 || layout.at(Block::gyro_bias) != 12 || !ekf_isa_supported(isa))
        return nullptr;
    const CovKernels *simd = nullptr;
    if (isa != EkfIsa::reference && !(simd = cov_kernels(layout.dim, isa)))
        return nullptr;
    switch (layout.dim) {
    case 15: return std::make_unique<EkfImpl<15>>(layout, earth, noise, isa, simd);
    case 18: return std::make_unique<EkfImpl<18>>(layout, earth, noise, isa, simd);
    case 21: return std::make_unique<EkfImpl<21>>(layout, earth, noise, isa, simd);
    case 24: return std::make_unique<EkfImpl<24>>(layout, earth, noise, isa, simd);
    default: return nullptr;
    }
}

}  // namespace rigsync
