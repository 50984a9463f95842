// Unit tests of the filter's model (F against the strapdown it linearises) and of the SIMD kernels against it.
#include <cstdlib>
#include <cstring>
#include <vector>

#include "cov_kernels.hpp"
#include "ekf.hpp"
#include "ekf_model.hpp"
#include "rs_test.h"

using namespace rigsync;
using Eigen::MatrixXd;
using Eigen::VectorXd;

static const double kDt = 0.005;
static const EkfIsa kWidths[] = {EkfIsa::sse2, EkfIsa::avx, EkfIsa::avx512};

static ProcessNoise test_noise()
{
    ProcessNoise q;
    q.arw_rad_sqrt_s = 1e-4;
    q.vrw_m_s_sqrt_s = 2e-3;
    q.gyro_bias_sigma_rad_s = 5e-5;
    q.accel_bias_sigma_m_s2 = 5e-4;
    q.pos_rw_m_sqrt_s = 1e-3;
    q.pos_hold_rw_m_sqrt_s = 5e-5;
    return q;
}

// A moving, tilted state with biases and scale errors (every block of F is then non-trivial).
static NominalState moving_state()
{
    NominalState x;
    x.p_m = Vec3(1.5, -2.0, 0.3);
    x.v_m_s = Vec3(1.0, -0.5, 0.2);
    x.q_site_from_body = quat_from_ypr(0.4, 0.1, -0.2);
    x.accel_bias_m_s2 = Vec3(0.01, -0.02, 0.005);
    x.gyro_bias_rad_s = Vec3(1e-4, -2e-4, 5e-5);
    x.accel_scale = Vec3(3e-4, -1e-4, 2e-4);
    x.gyro_scale = Vec3(-2e-4, 1e-4, 4e-4);
    return x;
}

static ImuInterval turning_imu(int k = 0)
{
    ImuInterval imu;
    imu.dt_s = k % 7 == 3 ? 0.6 * kDt : kDt;  // split intervals too
    imu.dtheta_rad = Vec3(0.002 * std::sin(0.1 * k + 1.0), -0.001, 0.003 * std::cos(0.05 * k));
    imu.dvel_m_s = Vec3(0.01, 0.02 * std::sin(0.2 * k + 0.5), 0.049);
    return imu;
}

// A well-conditioned correlated covariance with distinct entries.
static MatrixXd correlated_covariance(int n, double phase)
{
    MatrixXd a(n, n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            a(i, j) = std::sin(phase + 3.1 * i + 0.7 * j * j);
    return 1e-2 * (a * a.transpose()) / n + 1e-3 * MatrixXd::Identity(n, n);
}

// The filter's error convention (ekf_state.hpp, Ekf's injection): x_true = x_est + dx, except the attitude,
// q_true = exp(phi) q_est, and the misalignment, q_true = q_est exp(dmis).
static NominalState with_error(const StateLayout &L, NominalState x, const VectorXd &dx)
{
    x.p_m += dx.segment<3>(L.at(Block::pos));
    x.v_m_s += dx.segment<3>(L.at(Block::vel));
    x.q_site_from_body = quat_exp(Vec3(dx.segment<3>(L.at(Block::att)))) * x.q_site_from_body;
    x.accel_bias_m_s2 += dx.segment<3>(L.at(Block::accel_bias));
    x.gyro_bias_rad_s += dx.segment<3>(L.at(Block::gyro_bias));
    if (L.has(Block::accel_scale))
        x.accel_scale += dx.segment<3>(L.at(Block::accel_scale));
    if (L.has(Block::gyro_scale))
        x.gyro_scale += dx.segment<3>(L.at(Block::gyro_scale));
    if (L.has(Block::cam_misalign))
        x.q_body_from_camfix = x.q_body_from_camfix * quat_exp(Vec3(dx.segment<3>(L.at(Block::cam_misalign))));
    return x;
}

// The error of the position, velocity and attitude of t against n (9 entries).
static VectorXd nav_error(const NominalState &t, const NominalState &n)
{
    VectorXd e(9);
    e.segment<3>(0) = t.p_m - n.p_m;
    e.segment<3>(3) = t.v_m_s - n.v_m_s;
    e.segment<3>(6) = quat_log(t.q_site_from_body * n.q_site_from_body.conjugate());
    return e;
}

// F's position, velocity and attitude rows against central differences of the strapdown itself, block by block.
// Equal to first order except for what the model leaves out on purpose (ekf_model.hpp): the rotation within the
// interval (relative |dth| / 2 in the bias and scale blocks) and the position's half interval of velocity change
// (no F[pos, att], F[pos, bias]: within dt / 2 of the velocity's sensitivity). F[vel, gyro_bias] and
// F[vel, gyro_scale] (the gyro errors' share in dth x dv / 2) are in: they are held to the plain tolerance. A wrong
// sign, factor or block fails.
static void transition_is_the_strapdown_linearised()
{
    const EarthModel e = earth_at(45.0, 200.0);
    const ProcessNoise q = test_noise();
    for (int opt = 0; opt < 8; opt++) {
        const StateLayout L = StateLayout::make(opt & 1, opt & 2, opt & 4);
        const int n = L.dim;
        const NominalState x0 = moving_state();
        const ImuInterval imu = turning_imu();
        const IntervalTerms terms = interval_terms(e, q, imu.dt_s);
        NominalState x1 = x0;
        const Transition F = strapdown(x1, imu, e, terms);
        MatrixXd f(n, n);
        transition_matrix(L, F, f);
        MatrixXd jac(9, n);  // d (pos, vel, att) at the end / d error at the start
        const double h = 1e-6;
        for (int j = 0; j < n; j++) {
            VectorXd d = VectorXd::Zero(n);
            d(j) = h;
            NominalState xp = with_error(L, x0, d), xm = with_error(L, x0, -d);
            strapdown(xp, imu, e, terms);
            strapdown(xm, imu, e, terms);
            jac.col(j) = (nav_error(xp, x1) - nav_error(xm, x1)) / (2 * h);
        }
        const double rel = 0.6 * imu.dtheta_rad.norm() + 1e-6;
        for (Block r : {Block::pos, Block::vel, Block::att})
            for (int c = 0; c < kBlockCount; c++) {
                if (!L.has((Block)c))
                    continue;
                const int rj = 3 * (int)r, cf = L.at((Block)c);
                const Mat3 num = jac.block<3, 3>(rj, cf), model = f.block<3, 3>(L.at(r), cf);
                const double scale = std::max(num.cwiseAbs().maxCoeff(), model.cwiseAbs().maxCoeff());
                double tol = rel * scale + 1e-9;
                if (r == Block::pos)  // the half interval of velocity change the model leaves out
                    tol += 0.5 * imu.dt_s * jac.block<3, 3>(3, cf).cwiseAbs().maxCoeff() * 1.05;
                const double err = (num - model).cwiseAbs().maxCoeff();
                RS_CHECK_MSG(err <= tol, "layout %d: F[%s, %s] off by %.3g (entries up to %.3g, tolerance %.3g)", n,
                             block_name(r), block_name((Block)c), err, scale, tol);
            }
    }
}

// Padded storage (cov_kernels.hpp) to and from a dense matrix.
static std::vector<double> padded(const MatrixXd &p)
{
    const int n = (int)p.rows(), np = cov_padded_dim(n);
    std::vector<double> s(np * np, 0.0);
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++)
            s[j * np + i] = p(i, j);
    return s;
}
static MatrixXd unpadded(const std::vector<double> &s, int n, bool *padding_zero = nullptr)
{
    const int np = cov_padded_dim(n);
    MatrixXd p(n, n);
    bool zero = true;
    for (int j = 0; j < np; j++)
        for (int i = 0; i < np; i++) {
            if (i < n && j < n)
                p(i, j) = s[j * np + i];
            else
                zero = zero && s[j * np + i] == 0.0;
        }
    if (padding_zero)
        *padding_zero = zero;
    return p;
}

// Each width's propagation kernel, fed the model's Transition, against propagate_covariance_reference: equal to
// rounding, exactly symmetric, padding kept zero, the same bits at every width, and a NaN reported. Also with the
// position held (a full ZUPT found the rig still): the position stays, its covariance does not follow the velocity's
// and grows by the hold's noise alone.
static void every_kernel_width_propagates_as_the_reference()
{
    const EarthModel e = earth_at(45.0, 200.0);
    const ProcessNoise q = test_noise();
    int tried = 0;
    for (int opt = 0; opt < 16; opt++) {
        const StateLayout L = StateLayout::make(opt & 1, opt & 2, opt & 4);
        const bool held = opt & 8;
        const int n = L.dim;
        NominalState x = moving_state();
        x.position_held = held;
        const Vec3 p_before = x.p_m;
        const ImuInterval imu = turning_imu();
        const IntervalTerms terms = interval_terms(e, q, imu.dt_s);
        const Transition F = strapdown(x, imu, e, terms);
        RS_CHECK(held ? x.p_m == p_before : (x.p_m - p_before).norm() > 1e-3);
        RS_CHECK(F.dt_s == (held ? 0.0 : imu.dt_s));
        std::vector<double> q_diag(n);
        process_noise_diagonal(L, terms, q_diag.data(), held);
        RS_CHECK(q_diag[L.at(Block::pos)] == (held ? terms.Q_pos_held_m2 : terms.Q_pos_m2));
        const MatrixXd p0 = correlated_covariance(n, 1.0 + opt);
        MatrixXd ref = p0;
        propagate_covariance_reference(L, F, terms, ref, held);
        RS_CHECK((ref - ref.transpose()).cwiseAbs().maxCoeff() == 0.0);
        if (held) {
            const MatrixXd grown = ref.block<3, 3>(L.at(Block::pos), L.at(Block::pos)) -
                                   p0.block<3, 3>(L.at(Block::pos), L.at(Block::pos));
            RS_CHECK_MSG((grown - Eigen::Matrix3d::Identity() * terms.Q_pos_held_m2).cwiseAbs().maxCoeff() <= 1e-15,
                         "held position covariance grew by %.3g", grown.cwiseAbs().maxCoeff());
        }
        std::vector<std::vector<double>> outs;
        for (EkfIsa isa : kWidths) {
            if (!ekf_isa_supported(isa))
                continue;
            const CovKernels *k = cov_kernels(n, isa);
            RS_CHECK(k != nullptr);
            if (!k)
                continue;
            tried++;
            std::vector<double> p = padded(p0), scratch(p.size(), 0.0);
            RS_CHECK(k->propagate(p.data(), scratch.data(), L, F, q_diag.data()));
            bool padding_zero = false;
            const MatrixXd got = unpadded(p, n, &padding_zero);
            const double err = (got - ref).cwiseAbs().maxCoeff() / ref.cwiseAbs().maxCoeff();
            RS_CHECK_MSG(err <= 4e-16 * n, "%s, %d states: %.3g of the largest entry from the reference",
                         ekf_isa_name(isa), n, err);
            RS_CHECK((got - got.transpose()).cwiseAbs().maxCoeff() == 0.0);
            RS_CHECK(padding_zero);
            RS_CHECK(k->finite(p.data()));
            outs.push_back(p);
            // a NaN anywhere is reported by the kernel that spreads it
            std::vector<double> bad = padded(p0);
            bad[5 * cov_padded_dim(n) + 3] = bad[3 * cov_padded_dim(n) + 5] = std::nan("");
            RS_CHECK(!k->propagate(bad.data(), scratch.data(), L, F, q_diag.data()));
            RS_CHECK(!k->finite(bad.data()));
        }
        for (size_t i = 1; i < outs.size(); i++)
            RS_CHECK(std::memcmp(outs[i].data(), outs[0].data(), sizeof(double) * outs[0].size()) == 0);
    }
    RS_CHECK(tried >= 16);
    RS_CHECK(cov_kernels(15, EkfIsa::reference) == nullptr && cov_kernels(16, EkfIsa::sse2) == nullptr);
}

// Whole filters at every width against the reference filter (plain Eigen propagation and Joseph update) over
// propagations and updates of every measurement dimension: the same states and covariances to rounding.
static void every_kernel_width_filters_as_the_reference()
{
    const EarthModel e = earth_at(45.0, 200.0);
    const ProcessNoise q = test_noise();
    double worst = 0.0;
    for (int opt = 0; opt < 8; opt++) {
        const StateLayout L = StateLayout::make(opt & 1, opt & 2, opt & 4);
        const int n = L.dim;
        std::vector<MatrixXd> cov;
        std::vector<NominalState> state;
        std::vector<double> nis;
        std::vector<EkfIsa> kinds = {EkfIsa::reference};
        for (EkfIsa isa : kWidths)
            if (ekf_isa_supported(isa))
                kinds.push_back(isa);
        for (EkfIsa isa : kinds) {
            auto f = ekf_create(L, e, q, isa);
            RS_CHECK(f != nullptr && f->isa() == isa);
            if (!f)
                continue;
            f->x = moving_state();
            f->set_covariance(correlated_covariance(n, 0.3 + opt));
            double nis_sum = 0.0;
            for (int k = 0; k < 200; k++) {
                f->propagate(turning_imu(k));
                if (k % 10 != 0)
                    continue;
                Measurement m;
                static const int kDims[] = {1, 2, 3, 6};
                const int dim = kDims[(k / 10) % 4];
                m.init(dim);
                for (int i = 0; i < dim; i++) {
                    m.residual(i) = 0.01 * std::sin(1.0 + k + 2.0 * i);
                    m.r(i, i) = 1e-4 * (1 + i);
                }
                MeasJac &hp = m.jac(Block::pos);
                MeasJac &ha = m.jac(dim == 6 ? Block::att : Block::vel);
                for (int i = 0; i < dim; i++)
                    for (int j = 0; j < 3; j++) {
                        hp(i, j) = (i % 3 == j) ? 1.0 : 0.1 * std::cos(i + 3.0 * j);
                        ha(i, j) = 0.05 * std::sin(2.0 * i - j);
                    }
                if (L.has(Block::cam_misalign))
                    m.jac(Block::cam_misalign)(0, 1) = 0.3;
                const UpdateResult r = f->update(m);
                RS_CHECK(r.accepted);
                nis_sum += r.nis;
            }
            RS_CHECK(f->covariance_finite());
            cov.push_back(f->covariance());
            state.push_back(f->x);
            nis.push_back(nis_sum);
        }
        for (size_t i = 1; i < cov.size(); i++) {
            const double dp = (cov[i] - cov[0]).cwiseAbs().maxCoeff() / cov[0].cwiseAbs().maxCoeff();
            const double dx = (state[i].p_m - state[0].p_m).norm() + (state[i].v_m_s - state[0].v_m_s).norm() +
                              quat_log(state[i].q_site_from_body * state[0].q_site_from_body.conjugate()).norm();
            worst = std::max(worst, dp);
            RS_CHECK_MSG(dp <= 1e-12 && dx <= 1e-12 && std::fabs(nis[i] - nis[0]) <= 1e-12 * nis[0],
                         "%s, %d states: covariance %.3g of its largest entry, state %.3g, NIS %.3g from the reference",
                         ekf_isa_name(kinds[i]), n, dp, dx, nis[i] - nis[0]);
            RS_CHECK((cov[i] - cov[i].transpose()).cwiseAbs().maxCoeff() == 0.0);
        }
        RS_CHECK((cov[0] - cov[0].transpose()).cwiseAbs().maxCoeff() == 0.0);
    }
    printf("  (largest covariance difference from the reference after 200 steps: %.2g of the largest entry)\n", worst);
}

// After an update the rotation errors are measured about the corrected state (ekf_model.hpp, so3_left_jacobian):
// a large attitude and misalignment correction (0.3 rad of heading) leaves the covariance G P G' of the Joseph P,
// G taken here from central differences of the error conventions themselves (exp(phi+) = exp(d + e) exp(-d) for the
// attitude, exp(m+) = exp(-d) exp(d + e) for the misalignment). Every width and the reference.
static void an_update_re_expresses_the_rotation_errors()
{
    const EarthModel e = earth_at(45.0, 200.0);
    const StateLayout L = StateLayout::make(false, false, true);
    const int n = L.dim, ia = L.at(Block::att), im = L.at(Block::cam_misalign);
    MatrixXd p0 = correlated_covariance(n, 1.3);
    p0.block(ia, ia, 3, 3) += 0.04 * Mat3::Identity();
    p0.block(im, im, 3, 3) += 0.01 * Mat3::Identity();
    Measurement m;
    m.init(6);
    const double z[6] = {0.05, -0.08, 0.3, -0.1, 0.15, 0.05};
    for (int i = 0; i < 6; i++) {
        m.residual(i) = z[i];
        m.r(i, i) = 1e-4;
    }
    m.jac(Block::att).topRows<3>() = Mat3::Identity();
    m.jac(Block::cam_misalign).bottomRows<3>() = Mat3::Identity();
    // the Joseph update, dense
    MatrixXd h = MatrixXd::Zero(6, n);
    h.block(0, ia, 3, 3) = Mat3::Identity();
    h.block(3, im, 3, 3) = Mat3::Identity();
    const MatrixXd r = m.r;
    const MatrixXd k = p0 * h.transpose() * (h * p0 * h.transpose() + r).inverse();
    const VectorXd dx = k * VectorXd(m.residual);
    const MatrixXd ikh = MatrixXd::Identity(n, n) - k * h;
    const MatrixXd pj = ikh * p0 * ikh.transpose() + k * r * k.transpose();
    // G from the conventions
    const Vec3 da = dx.segment<3>(ia), dm = dx.segment<3>(im);
    RS_CHECK(da.norm() > 0.25 && dm.norm() > 0.1);
    MatrixXd g = MatrixXd::Identity(n, n);
    const double step = 1e-6;
    for (int j = 0; j < 3; j++) {
        const Vec3 u = Vec3::Unit(j) * step;
        const Vec3 ap = quat_log(quat_exp(da + u) * quat_exp(-da)), am = quat_log(quat_exp(da - u) * quat_exp(-da));
        const Vec3 mp = quat_log(quat_exp(-dm) * quat_exp(dm + u)), mm = quat_log(quat_exp(-dm) * quat_exp(dm - u));
        g.block(ia, ia + j, 3, 1) = (ap - am) / (2 * step);
        g.block(im, im + j, 3, 1) = (mp - mm) / (2 * step);
    }
    const MatrixXd want = g * pj * g.transpose();
    const double tol = 1e-8 * want.cwiseAbs().maxCoeff();
    // the test can fail: the Joseph P alone is far from it
    RS_CHECK((pj - want).cwiseAbs().maxCoeff() > 1e3 * tol);
    std::vector<EkfIsa> kinds = {EkfIsa::reference};
    for (EkfIsa isa : kWidths)
        if (ekf_isa_supported(isa))
            kinds.push_back(isa);
    for (EkfIsa isa : kinds) {
        auto f = ekf_create(L, e, test_noise(), isa);
        RS_CHECK(f != nullptr);
        if (!f)
            continue;
        f->x = moving_state();
        const Quat q0 = f->x.q_site_from_body;
        f->set_covariance(p0);
        RS_CHECK(f->update(m).accepted);
        const MatrixXd got = f->covariance();
        const double err = (got - want).cwiseAbs().maxCoeff();
        RS_CHECK_MSG(err <= tol, "%s: covariance %.3g from G P G' (tolerance %.3g)", ekf_isa_name(isa), err, tol);
        RS_CHECK((got - got.transpose()).cwiseAbs().maxCoeff() == 0.0);
        RS_CHECK(quat_log(f->x.q_site_from_body * (quat_exp(da) * q0).conjugate()).norm() < 1e-12);
        RS_CHECK(quat_log(f->x.q_body_from_camfix * quat_exp(dm).conjugate()).norm() < 1e-12);
    }
}

// RIGSYNC_EKF_ISA selects the reference or caps the width (ctest runs this test with and without it).
static void the_environment_selects_the_reference()
{
    const char *env = std::getenv("RIGSYNC_EKF_ISA");
    const EkfIsa best = ekf_isa_best();
    auto f = ekf_create(StateLayout::make(false, false, false), earth_at(45.0, 0.0), ProcessNoise());
    RS_CHECK(f != nullptr && f->isa() == best);
    if (env && !std::strcmp(env, "reference"))
        RS_CHECK(best == EkfIsa::reference && !std::strcmp(ekf_isa_name(best), "reference"));
    else if (env && !std::strcmp(env, "sse2"))
        RS_CHECK(best == EkfIsa::sse2);
    else
        RS_CHECK(best != EkfIsa::reference && ekf_isa_supported(best));
    printf("  (RIGSYNC_EKF_ISA=%s: %s)\n", env ? env : "", ekf_isa_name(best));
}

int main()
{
    RS_RUN(transition_is_the_strapdown_linearised);
    RS_RUN(every_kernel_width_propagates_as_the_reference);
    RS_RUN(every_kernel_width_filters_as_the_reference);
    RS_RUN(an_update_re_expresses_the_rotation_errors);
    RS_RUN(the_environment_selects_the_reference);
    RS_DONE();
}
