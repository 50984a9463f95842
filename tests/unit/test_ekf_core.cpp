// Unit tests of the EKF core and the estimator: Earth model, propagation, Joseph update, split and late fixes.
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "ekf_config.hpp"
#include "estimator.hpp"
#include "rs_test.h"

using namespace rigsync;

static const double kDt = 0.005;
static const int64_t kT0 = 1000000000000LL;

static Rig test_rig()
{
    return rig_parse("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n", "test.yaml");
}

// Perfect IMU increments for a body moving at constant site velocity v with attitude q (no rotation).
static ImuInput perfect_imu(const EarthModel &e, const Quat &q, const Vec3 &v, int64_t t_ns)
{
    const Mat3 c = q.toRotationMatrix();
    ImuInput in;
    in.t_ns = t_ns;
    in.dtheta_rad = c.transpose() * e.omega_ie_site_rad_s * kDt;
    in.dvel_m_s = c.transpose() * (-e.g_site_m_s2 + 2.0 * e.omega_ie_site_rad_s.cross(v)) * kDt;
    return in;
}

static FixInput fix_at(int64_t t_ns, const Vec3 &p, const Quat &q, double sigma = 0.01)
{
    FixInput f;
    f.t_ns = t_ns;
    f.p_body_m = p;
    f.cov_p_m2 = Mat3::Identity() * sigma * sigma;
    f.has_attitude = true;
    f.q_site_from_body = q;
    return f;
}

static void earth_model_matches_wgs84_normal_gravity()
{
    EarthModel e = earth_at(45.0, 200.0);
    RS_CHECK_NEAR(e.g_site_m_s2.z(), -9.80558, 2e-5);
    RS_CHECK_NEAR(std::fabs(e.g_site_m_s2.y()), 0.0, 1e-4);
    RS_CHECK_NEAR(e.omega_ie_site_rad_s.norm(), 7.292115e-5, 1e-10);
    RS_CHECK_NEAR(e.omega_ie_site_rad_s.z(), 7.292115e-5 * std::sin(M_PI / 4), 1e-10);
    EarthModel eq = earth_at(0.0, 0.0);
    RS_CHECK_NEAR(eq.g_site_m_s2.z(), -9.7803253, 1e-6);
}

static void static_perfect_imu_stays_put_and_covariance_stays_symmetric()
{
    EarthModel e = earth_at(45.0, 200.0);
    StateLayout l = StateLayout::make(true, true, false);
    RS_CHECK(l.dim == 21 && l.at(Block::gyro_scale) == 18);
    ProcessNoise n;
    n.arw_rad_sqrt_s = 1e-4;
    n.vrw_m_s_sqrt_s = 1e-3;
    auto f = ekf_create(l, e, n);
    const Quat q = quat_from_ypr(0.3, 0.02, -0.01);
    f->x.q_site_from_body = q;
    for (Block b : {Block::pos, Block::vel, Block::att, Block::accel_bias, Block::gyro_bias, Block::accel_scale,
                    Block::gyro_scale})
        f->reset_block(b, Mat3::Identity() * 1e-4);
    for (int k = 0; k < 2000; k++) {
        ImuInput in = perfect_imu(e, q, Vec3::Zero(), kT0 + k * 5000000LL);
        ImuInterval iv;
        iv.dt_s = kDt;
        iv.dtheta_rad = in.dtheta_rad;
        iv.dvel_m_s = in.dvel_m_s;
        f->propagate(iv);
    }
    RS_CHECK_MSG(f->x.p_m.norm() < 1e-6, "drift %g m", f->x.p_m.norm());
    RS_CHECK_MSG(f->x.v_m_s.norm() < 1e-7, "vel %g", f->x.v_m_s.norm());
    RS_CHECK(quat_log(f->x.q_site_from_body * q.conjugate()).norm() < 1e-9);
    const Mat3 pp = f->cov(Block::pos, Block::pos), pv = f->cov(Block::pos, Block::vel), vp = f->cov(Block::vel, Block::pos);
    RS_CHECK((pv - vp.transpose()).norm() == 0.0);  // exactly symmetric
    RS_CHECK(pp(0, 0) > 1e-4);                      // grew
    RS_CHECK(f->covariance_finite());
}

static void generic_update_is_joseph_and_names_blocks()
{
    EarthModel e = earth_at(45.0, 0.0);
    auto f = ekf_create(StateLayout::make(false, false, false), e, ProcessNoise());
    f->reset_block(Block::pos, Mat3::Identity());
    Measurement m;
    m.init(3);
    m.residual = Vec3(1.0, -2.0, 0.5);
    m.r = Mat3::Identity();
    m.jac(Block::pos) = Mat3::Identity();
    UpdateResult r = f->update(m);
    RS_CHECK(r.accepted);
    RS_CHECK_NEAR(r.nis, (1.0 + 4.0 + 0.25) / 2.0, 1e-12);
    RS_CHECK_NEAR(f->x.p_m.x(), 0.5, 1e-12);
    RS_CHECK_NEAR(f->x.p_m.y(), -1.0, 1e-12);
    RS_CHECK_NEAR(f->cov(Block::pos, Block::pos)(0, 0), 0.5, 1e-12);
    // gated: a residual far outside S is rejected and changes nothing
    Measurement g = m;
    g.residual = Vec3(10.0, 0, 0);
    g.gate_chi2 = 16.27;
    const Vec3 before = f->x.p_m;
    UpdateResult rg = f->update(g);
    RS_CHECK(!rg.accepted && rg.test_ratio > 1.0);
    RS_CHECK(f->x.p_m == before);
    // an inactive block in a Jacobian is ignored
    Measurement z;
    z.init(1);
    z.residual(0) = 0.1;
    z.r(0, 0) = 1.0;
    z.jac(Block::cam_misalign)(0, 0) = 1.0;
    z.jac(Block::pos)(0, 2) = 1.0;
    RS_CHECK(f->update(z).accepted);
}

static void glrt_detects_still_and_motion()
{
    GlrtDetector d(20, 0.01, 0.002, 50.0);
    rs_rng_seed(3);
    bool still = false;
    for (int k = 0; k < 40; k++)
        still = d.add(Vec3(1e-4 * rs_rng_normal(), 1e-4 * rs_rng_normal(), 5e-5),
                      Vec3(0.005 * rs_rng_normal(), 0.005 * rs_rng_normal(), 9.8 + 0.005 * rs_rng_normal()));
    RS_CHECK_MSG(still, "T = %g", d.statistic());
    bool moving_still = true;
    for (int k = 0; k < 40; k++)
        moving_still = d.add(Vec3(0.3 * std::sin(k * 0.3), 0.1, 0.2), Vec3(std::sin(k * 0.2), 0.5, 9.8));
    RS_CHECK(!moving_still);
}

// whether any innovation record gives this reason
static bool has_reason(const std::vector<InnovationRecord> &innov, const char *reason)
{
    for (const auto &r : innov)
        if (r.reason == reason)
            return true;
    return false;
}

// An IMU record that decoded but cannot be real: huge increments, NaN, a 3000 deg/s spike (kind 0, 1, 2).
static ImuInput corrupt_imu(ImuInput in, int kind)
{
    if (kind == 0)
        in.dvel_m_s.x() = 1e196;
    else if (kind == 1)
        in.dtheta_rad.y() = std::nan("");
    else
        in.dtheta_rad.z() = 3000.0 * M_PI / 180.0 * 0.005;
    return in;
}

// Runs a constant-velocity scene; the fix arrives `delay_samples` IMU samples after its instant. With
// corrupt_every > 0, a corrupt record (corrupt_imu) comes half-way between two samples that often; *n_corrupt
// counts them.
static Estimator run_scene(int delay_samples, std::vector<PoseRecord> &poses, std::vector<InnovationRecord> &innov,
                           int64_t fix_offset_ns = 2000000, int corrupt_every = 0, int *n_corrupt = nullptr)
{
    EstimatorConfig cfg;
    cfg.aiding.get<ZuptVerticalConfig>().enabled = false;
    cfg.aiding.get<ZuptFullConfig>().enabled = false;
    Rig rig = test_rig();
    Estimator est(cfg, rig);
    EarthModel e = earth_at(45.0, 200.0);
    const Quat q = quat_from_ypr(0.5, 0.0, 0.0);
    const Vec3 v(0.0, 0.0, 0.0);
    std::vector<std::pair<int, FixInput>> due;
    for (int k = 0; k < 600; k++) {
        const int64_t t = kT0 + k * 5000000LL;
        if (corrupt_every > 0 && k % corrupt_every == corrupt_every / 2) {
            est.on_imu(corrupt_imu(perfect_imu(e, q, v, t - 2500000LL), *n_corrupt % 3), poses, innov);
            ++*n_corrupt;
        }
        est.on_imu(perfect_imu(e, q, v, t), poses, innov);
        if (k % 67 == 10) {
            // fix instant inside the interval that ends at sample k+1
            FixInput f = fix_at(t + fix_offset_ns, Vec3(0.01 * ((k / 67) % 3), -0.02, 0.0), q);
            due.push_back({k + (k == 10 ? 1 : delay_samples), f});  // the start is on time in every scene
        }
        for (auto it = due.begin(); it != due.end();) {
            if (it->first == k) {
                est.on_fix(it->second, innov);
                it = due.erase(it);
            } else {
                ++it;
            }
        }
    }
    return est;
}

static void late_fix_repropagates_to_the_same_state_as_an_on_time_fix()
{
    std::vector<PoseRecord> p0, p1, p2;
    std::vector<InnovationRecord> i0, i1, i2;
    Estimator a = run_scene(1, p0, i0);    // arrives one sample later: applied when the IMU reaches it
    Estimator b = run_scene(30, p1, i1);   // 150 ms late: re-propagated from the history
    Estimator c = run_scene(150, p2, i2);  // 750 ms late: beyond 0.5 s, stale
    RS_CHECK(a.started() && b.started());
    RS_CHECK(b.counters().fixes_late > 0 && b.counters().repropagated_steps > 0);
    const Vec3 pa = a.ekf()->x.p_m, pb = b.ekf()->x.p_m;
    RS_CHECK_MSG((pa - pb).norm() < 1e-9, "on time %g %g, late %g %g", pa.x(), pa.y(), pb.x(), pb.y());
    RS_CHECK_NEAR(a.ekf()->cov(Block::pos, Block::pos)(0, 0), b.ekf()->cov(Block::pos, Block::pos)(0, 0), 1e-12);
    RS_CHECK(c.counters().fixes_stale > 0);
    RS_CHECK(has_reason(i2, "stale"));
}

static void replay_of_the_same_inputs_is_bit_identical()
{
    std::vector<PoseRecord> p0, p1;
    std::vector<InnovationRecord> i0, i1;
    run_scene(30, p0, i0);
    run_scene(30, p1, i1);
    RS_CHECK(p0.size() == p1.size() && !p0.empty());
    bool same = true;
    for (size_t k = 0; k < p0.size() && k < p1.size(); k++)
        same = same && std::memcmp(p0[k].x.p_m.data(), p1[k].x.p_m.data(), sizeof(double) * 3) == 0 &&
               std::memcmp(p0[k].cov_p_m2.data(), p1[k].cov_p_m2.data(), sizeof(double) * 9) == 0;
    RS_CHECK(same);
}

static void pose_waits_for_the_first_fix_and_reports_reliability()
{
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    run_scene(1, poses, innov);
    RS_CHECK(!poses.empty());
    RS_CHECK(poses.front().t_ns > kT0 + 10 * 5000000LL);  // nothing before the first fix
    RS_CHECK(poses.back().reliable);
    RS_CHECK(poses.back().horiz_err_2sigma_m < 0.25);
    RS_CHECK(poses.back().aiding == Aiding::camera);
    RS_CHECK(has_reason(innov, "start"));
}

static void implausible_imu_increments_are_rejected_and_the_state_stays_sane()
{
    std::vector<PoseRecord> p0, p1;
    std::vector<InnovationRecord> i0, i1;
    int corrupt = 0;
    Estimator clean = run_scene(1, p0, i0);
    Estimator est = run_scene(1, p1, i1, 2000000, 50, &corrupt);
    RS_CHECK(corrupt == 12);
    RS_CHECK_MSG(est.counters().imu_rejected == corrupt, "rejected %lld of %d", (long long)est.counters().imu_rejected,
                 corrupt);
    RS_CHECK(clean.counters().imu_rejected == 0);
    RS_CHECK(!p1.empty() && p1.size() == p0.size());
    RS_CHECK(p1.back().x.p_m.allFinite());
    RS_CHECK_MSG((p1.back().x.p_m - p0.back().x.p_m).norm() < 1e-9, "%g m from the clean run",
                 (p1.back().x.p_m - p0.back().x.p_m).norm());
    RS_CHECK(p1.back().reliable);
}

static void fix_inside_an_imu_interval_is_applied_at_its_instant()
{
    // moving at 1 m/s east: a fix at mid-interval must be compared with the state at that instant
    EstimatorConfig cfg;
    cfg.aiding.get<ZuptVerticalConfig>().enabled = false;
    cfg.aiding.get<ZuptFullConfig>().enabled = false;
    Estimator est(cfg, test_rig());
    EarthModel e = earth_at(45.0, 200.0);
    const Quat q = Quat::Identity();
    const Vec3 v(1.0, 0.0, 0.0);
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    int64_t t = kT0;
    est.on_imu(perfect_imu(e, q, v, t), poses, innov);
    est.on_fix(fix_at(t, Vec3(0, 0, 0), q), innov);  // start at x = 0 when t = kT0
    // the filter starts with v = 0; teach it v = 1 m/s with fixes on the IMU instants first
    for (int k = 1; k <= 400; k++) {
        t = kT0 + k * 5000000LL;
        est.on_imu(perfect_imu(e, q, v, t), poses, innov);
        if (k % 10 == 0)
            est.on_fix(fix_at(t, Vec3(k * kDt, 0, 0), q, 0.001), innov);
    }
    // now a fix 2.5 ms after sample t (half way): truth there is x(t) + 0.0025
    const size_t n_before = innov.size();
    const double x_mid = 400 * kDt + 0.0025;
    est.on_fix(fix_at(t + 2500000, Vec3(x_mid, 0, 0), q, 0.001), innov);
    est.on_imu(perfect_imu(e, q, v, t + 5000000), poses, innov);
    RS_CHECK(innov.size() > n_before);
    const InnovationRecord &r = innov[n_before];
    RS_CHECK_MSG(std::fabs(r.innovation[0]) < 0.001, "innovation %g m (a fix used at the wrong instant gives ~2.5 mm)",
                 r.innovation[0]);
}

static void tuning_file_errors_name_the_key()
{
    std::string e;
    try {
        config_parse("imu: {arw_deg_sqrt_h: -1}\n", "tune.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(e.find("tune.yaml: imu.arw_deg_sqrt_h") != std::string::npos, "%s", e.c_str());
    e.clear();
    try {
        config_parse("camera: {gate: 3}\n", "tune.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(e.find("camera.gate") != std::string::npos, "%s", e.c_str());
    EstimatorConfig c = config_load(TUNING_EXAMPLE_PATH);
    RS_CHECK(c.aiding.get<ZuptVerticalConfig>().enabled);
}

// The rig's platform picks the defaults; the tuning file sits over them; the example's commented-out values are
// the handheld defaults and leave a preset alone.
static void platform_presets_sit_under_the_tuning_file()
{
    const EstimatorConfig h = config_preset("handheld"), t = config_preset("trolley");
    RS_CHECK(!h.aiding.get<NhcConfig>().enabled && t.aiding.get<NhcConfig>().enabled);
    RS_CHECK(t.aiding.get<ZuptVerticalConfig>().sigma_m_s < h.aiding.get<ZuptVerticalConfig>().sigma_m_s);
    RS_CHECK(t.imu_gap_accel_m_s2 < h.imu_gap_accel_m_s2);
    EstimatorConfig c = config_parse("nhc: {sigma_m_s: 0.05}\n", "t.yaml", t);
    RS_CHECK(c.aiding.get<NhcConfig>().enabled && c.aiding.get<NhcConfig>().sigma_m_s == 0.05);
    c = config_parse("nhc: {enabled: false}\n", "t.yaml", t);
    RS_CHECK(!c.aiding.get<NhcConfig>().enabled);
    c = config_load(TUNING_EXAMPLE_PATH, t);
    RS_CHECK(c.aiding.get<NhcConfig>().enabled && c.imu_gap_accel_m_s2 == t.imu_gap_accel_m_s2);
    bool threw = false;
    try {
        config_preset("bicycle");
    } catch (const RigError &e) {
        threw = std::string(e.what()).find("handheld or trolley") != std::string::npos;
    }
    RS_CHECK(threw);
    // uncommented, the example's keys are exactly the defaults
    std::ifstream f(TUNING_EXAMPLE_PATH);
    std::string line, text;
    const std::regex key(R"(^#( *[a-z_0-9]+:.*)$)");
    std::smatch m;
    while (std::getline(f, line))
        if (std::regex_match(line, m, key))
            text += m[1].str() + "\n";
    const EstimatorConfig u = config_parse(text, "uncommented example"), d;
    RS_CHECK(u.arw_deg_sqrt_h == d.arw_deg_sqrt_h && u.vrw_m_s_sqrt_h == d.vrw_m_s_sqrt_h);
    RS_CHECK(u.gyro_bias_turn_on_deg_h == d.gyro_bias_turn_on_deg_h && u.imu_max_gap_s == d.imu_max_gap_s);
    RS_CHECK(u.heading_hypotheses == d.heading_hypotheses && u.reliable_drms == d.reliable_drms);
    RS_CHECK(u.aiding.get<CameraAidConfig>().gate_chi2 == d.aiding.get<CameraAidConfig>().gate_chi2);
    RS_CHECK(u.aiding.get<ZuptVerticalConfig>().sigma_m_s == d.aiding.get<ZuptVerticalConfig>().sigma_m_s);
    RS_CHECK_MSG(text.size() > 1000, "%zu bytes of keys in the example", text.size());
}

// The block-wise propagation against a dense reference F P F' + Q written from the model, for every layout
// (15 to 24 states), from a fully correlated covariance.
static void blockwise_propagation_matches_dense_reference()
{
    const EarthModel e = earth_at(45.0, 200.0);
    ProcessNoise q;
    q.arw_rad_sqrt_s = 1e-4;
    q.vrw_m_s_sqrt_s = 2e-3;
    q.gyro_bias_sigma_rad_s = 5e-5;
    q.accel_bias_sigma_m_s2 = 5e-4;
    q.pos_rw_m_sqrt_s = 1e-3;
    for (int opt = 0; opt < 8; opt++) {
        const StateLayout L = StateLayout::make(opt & 1, opt & 2, opt & 4);
        auto f = ekf_create(L, e, q);
        RS_CHECK(f != nullptr);
        if (!f)
            continue;
        const int n = L.dim;
        // a well-conditioned correlated covariance with distinct entries
        Eigen::MatrixXd a(n, n);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                a(i, j) = std::sin(1.0 + 3.1 * i + 0.7 * j * j);
        Eigen::MatrixXd p0 = 1e-2 * (a * a.transpose()) / n + 1e-3 * Eigen::MatrixXd::Identity(n, n);
        NominalState sx;
        sx.q_site_from_body = quat_from_ypr(0.4, 0.1, -0.2);
        sx.v_m_s = Vec3(1.0, -0.5, 0.2);
        sx.accel_bias_m_s2 = Vec3(0.01, -0.02, 0.005);
        sx.gyro_bias_rad_s = Vec3(1e-4, -2e-4, 5e-5);
        sx.accel_scale = Vec3(3e-4, -1e-4, 2e-4);
        sx.gyro_scale = Vec3(-2e-4, 1e-4, 4e-4);
        f->x = sx;
        f->set_covariance(p0);
        ImuInterval imu;
        imu.dt_s = kDt;
        imu.dtheta_rad = Vec3(0.002, -0.001, 0.003);
        imu.dvel_m_s = Vec3(0.01, 0.02, 0.049);
        const Mat3 c = sx.q_site_from_body.toRotationMatrix();
        const Vec3 &w = e.omega_ie_site_rad_s;
        const Vec3 dth = (imu.dtheta_rad - sx.gyro_bias_rad_s * kDt).cwiseQuotient(Vec3::Ones() + sx.gyro_scale);
        const Vec3 dv0 = (imu.dvel_m_s - sx.accel_bias_m_s2 * kDt).cwiseQuotient(Vec3::Ones() + sx.accel_scale);
        const Vec3 dv = dv0 + 0.5 * dth.cross(dv0);
        const Vec3 dv_site = c * dv - 0.5 * kDt * w.cross(c * dv);
        Eigen::MatrixXd F = Eigen::MatrixXd::Identity(n, n), Q = Eigen::MatrixXd::Zero(n, n);
        auto blk = [&](Eigen::MatrixXd &m, Block r, Block col) { return m.block<3, 3>(L.at(r), L.at(col)); };
        const double fa = std::exp(-kDt / q.accel_bias_tau_s), fg = std::exp(-kDt / q.gyro_bias_tau_s);
        blk(F, Block::pos, Block::vel) = Mat3::Identity() * kDt;
        blk(F, Block::vel, Block::vel) = Mat3::Identity() - 2.0 * kDt * skew(w);
        blk(F, Block::vel, Block::att) = -skew(dv_site);
        blk(F, Block::vel, Block::accel_bias) = -c * kDt;
        blk(F, Block::vel, Block::gyro_bias) = 0.5 * kDt * c * skew(dv0);  // the gyro bias's share in dth x dv / 2
        blk(F, Block::att, Block::att) = Mat3::Identity() - kDt * skew(w);
        blk(F, Block::att, Block::gyro_bias) = -c * kDt;
        blk(F, Block::accel_bias, Block::accel_bias) = Mat3::Identity() * fa;
        blk(F, Block::gyro_bias, Block::gyro_bias) = Mat3::Identity() * fg;
        if (L.has(Block::accel_scale))
            blk(F, Block::vel, Block::accel_scale) = -c * dv.asDiagonal();
        if (L.has(Block::gyro_scale)) {
            blk(F, Block::att, Block::gyro_scale) = -c * dth.asDiagonal();
            blk(F, Block::vel, Block::gyro_scale) = 0.5 * c * skew(dv0) * dth.asDiagonal();
        }
        blk(Q, Block::pos, Block::pos) = Mat3::Identity() * q.pos_rw_m_sqrt_s * q.pos_rw_m_sqrt_s * kDt;
        blk(Q, Block::vel, Block::vel) = Mat3::Identity() * q.vrw_m_s_sqrt_s * q.vrw_m_s_sqrt_s * kDt;
        blk(Q, Block::att, Block::att) = Mat3::Identity() * q.arw_rad_sqrt_s * q.arw_rad_sqrt_s * kDt;
        blk(Q, Block::accel_bias, Block::accel_bias) =
            Mat3::Identity() * q.accel_bias_sigma_m_s2 * q.accel_bias_sigma_m_s2 * (1 - fa * fa);
        blk(Q, Block::gyro_bias, Block::gyro_bias) =
            Mat3::Identity() * q.gyro_bias_sigma_rad_s * q.gyro_bias_sigma_rad_s * (1 - fg * fg);
        for (Block b : {Block::accel_scale, Block::gyro_scale})
            if (L.has(b))
                blk(Q, b, b) = Mat3::Identity() * q.scale_rw_per_sqrt_s * q.scale_rw_per_sqrt_s * kDt;
        if (L.has(Block::cam_misalign))
            blk(Q, Block::cam_misalign, Block::cam_misalign) =
                Mat3::Identity() * q.misalign_rw_rad_sqrt_s * q.misalign_rw_rad_sqrt_s * kDt;
        const Eigen::MatrixXd ref = F * p0 * F.transpose() + Q;
        f->propagate(imu);
        const Eigen::MatrixXd got = f->covariance();
        RS_CHECK((got - ref).cwiseAbs().maxCoeff() <= 1e-14 * ref.cwiseAbs().maxCoeff() * n);
        RS_CHECK((got - got.transpose()).cwiseAbs().maxCoeff() == 0.0);
    }
}

// Every SIMD width of the covariance propagation gives bit-for-bit the same filter (same operations lane by
// lane, no FMA), so the replay's output does not depend on the CPU it runs on; widths the CPU lacks are skipped.
static void every_simd_width_gives_the_same_bits()
{
    const EarthModel e = earth_at(45.0, 200.0);
    ProcessNoise q;
    q.arw_rad_sqrt_s = 1e-4;
    q.vrw_m_s_sqrt_s = 2e-3;
    q.gyro_bias_sigma_rad_s = 5e-5;
    q.accel_bias_sigma_m_s2 = 5e-4;
    int widths = 0;
    for (int opt = 0; opt < 8; opt++) {
        const StateLayout L = StateLayout::make(opt & 1, opt & 2, opt & 4);
        const int n = L.dim;
        Eigen::MatrixXd a(n, n);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                a(i, j) = std::cos(0.3 + 1.7 * i - 0.9 * j);
        const Eigen::MatrixXd p0 = 1e-2 * (a * a.transpose()) / n + 1e-3 * Eigen::MatrixXd::Identity(n, n);
        std::vector<Eigen::MatrixXd> got;
        std::vector<Vec3> pos;
        for (EkfIsa isa : {EkfIsa::sse2, EkfIsa::avx, EkfIsa::avx512}) {
            if (!ekf_isa_supported(isa))
                continue;
            auto f = ekf_create(L, e, q, isa);
            RS_CHECK(f != nullptr && f->isa() == isa);
            if (!f)
                continue;
            widths += opt == 0;
            f->x.q_site_from_body = quat_from_ypr(0.4, 0.1, -0.2);
            f->x.v_m_s = Vec3(1.0, -0.5, 0.2);
            f->set_covariance(p0);
            for (int k = 0; k < 200; k++) {
                ImuInterval imu;
                imu.dt_s = k % 7 == 3 ? 0.6 * kDt : kDt;  // split intervals too
                imu.dtheta_rad = Vec3(0.002 * std::sin(0.1 * k), -0.001, 0.003 * std::cos(0.05 * k));
                imu.dvel_m_s = Vec3(0.01, 0.02 * std::sin(0.2 * k), 0.049);
                f->propagate(imu);
                if (k % 20 == 0) {
                    Measurement m;
                    m.init(3);
                    m.residual = Vec3(0.01, -0.02, 0.005);
                    m.r = Mat3::Identity() * 1e-4;
                    m.jac(Block::pos) = Mat3::Identity();
                    RS_CHECK(f->update(m).accepted);
                }
            }
            RS_CHECK(f->covariance_finite());
            got.push_back(f->covariance());
            pos.push_back(f->x.p_m);
        }
        for (size_t i = 1; i < got.size(); i++) {
            RS_CHECK(std::memcmp(got[i].data(), got[0].data(), sizeof(double) * n * n) == 0);
            RS_CHECK(std::memcmp(pos[i].data(), pos[0].data(), sizeof(double) * 3) == 0);
        }
    }
    printf("  (%d SIMD widths compared: sse2%s%s)\n", widths, ekf_isa_supported(EkfIsa::avx) ? ", avx" : "",
           ekf_isa_supported(EkfIsa::avx512) ? ", avx512" : "");
    RS_CHECK(widths >= 1);
}

// A rig on a table, then an abrupt push (1 m/s^2, no fixes): the full ZUPT held the position while still, and the
// first moving sample lets it go, so the position follows the motion from that sample on, at every phase of the
// push against the ZUPT's 10 Hz steps (released only at the next due step, up to 19 samples of motion, 4.5 mm, would
// be lost). While held, the position's covariance does not follow the velocity's.
static void a_held_position_lets_go_at_the_first_moving_sample()
{
    const EarthModel e = earth_at(45.0, 200.0);
    const Quat q = quat_from_ypr(0.5, 0.01, -0.02);
    const Vec3 a(1.0, -0.3, 0.0);
    double worst = 0.0, worst_free = 0.0;
    for (int phase = 0; phase < 20; phase++) {
        for (bool hold : {true, false}) {
            EstimatorConfig cfg;
            cfg.aiding.get<ZuptFullConfig>().position_hold = hold;
            Rig rig = test_rig();
            Estimator est(cfg, rig);
            std::vector<PoseRecord> poses;
            std::vector<InnovationRecord> innov;
            const int k_push = 800 + phase, k_end = k_push + 100;
            Mat3 pp_still = Mat3::Zero();
            for (int k = 0; k <= k_end; k++) {
                const int64_t t = kT0 + k * 5000000LL;
                ImuInput in;
                if (k <= k_push) {
                    in = perfect_imu(e, q, Vec3::Zero(), t);
                } else {  // constant acceleration over (t - dt, t]: v at the middle for the Coriolis term
                    const double tm = (k - k_push - 0.5) * kDt;
                    const Mat3 c = q.toRotationMatrix();
                    in.t_ns = t;
                    in.dtheta_rad = c.transpose() * e.omega_ie_site_rad_s * kDt;
                    in.dvel_m_s = c.transpose() * (a - e.g_site_m_s2 + 2.0 * e.omega_ie_site_rad_s.cross(a * tm)) * kDt;
                }
                est.on_imu(in, poses, innov);
                if (k % 13 == 2 && k < 700)
                    est.on_fix(fix_at(t, Vec3::Zero(), q), innov);
                if (k == 720 && est.ekf())
                    pp_still = est.ekf()->cov(Block::pos, Block::pos);
                if (k == 790 && hold && est.ekf()) {  // 0.35 s still without fixes: the covariance held as well
                    const Mat3 pp = est.ekf()->cov(Block::pos, Block::pos);
                    RS_CHECK(est.ekf()->x.position_held);
                    RS_CHECK_MSG(pp(0, 0) <= pp_still(0, 0) * 1.001, "held cov %g -> %g", pp_still(0, 0), pp(0, 0));
                }
            }
            RS_CHECK(est.started() && est.ekf());
            if (!est.ekf())
                return;
            const double tp = (k_end - k_push) * kDt;
            const Vec3 truth = 0.5 * a * tp * tp;
            const double err = (est.ekf()->x.p_m - truth).head<2>().norm();
            double &w = hold ? worst : worst_free;
            w = std::max(w, err);
            RS_CHECK(!est.ekf()->x.position_held);
        }
    }
    RS_CHECK_MSG(worst <= 1e-3, "held position %.4f m behind the push (without the hold %.4f m)", worst, worst_free);
}

// IMU increments for a body at attitude q (no rotation) accelerating at a_site (site frame).
static ImuInput accel_imu(const EarthModel &e, const Quat &q, const Vec3 &a_site, int64_t t_ns)
{
    ImuInput in = perfect_imu(e, q, Vec3::Zero(), t_ns);
    in.dvel_m_s += q.toRotationMatrix().transpose() * a_site * kDt;
    return in;
}

// A hand's sway: 3 mm at 6 Hz east and 4 mm at 7.8 Hz north (the window is not still: ~4 m/s^2 peaks); its
// displacement and (its second derivative) its acceleration.
static Vec3 sway(double s, bool accel)
{
    const double w1 = 2 * M_PI * 6.0, w2 = 2 * M_PI * 7.8;
    const Vec3 x(0.003 * std::sin(w1 * s + 0.4), 0.004 * std::sin(w2 * s + 1.1), 0.0);
    return accel ? Vec3(-w1 * w1 * x.x(), -w2 * w2 * x.y(), 0.0) : x;
}

// A hand-held start: the window sways, the rig at roll 4 deg, pitch -3 deg; the first fix's attitude is 15 deg off
// in tilt with a stated 8 deg 1-sigma (an ambiguous single tag). The start levels from the window with a sigma
// that covers its error, the fix's tilt weighed by its own covariance (before: the fix's tilt at the still
// window's 2 deg, 15 deg off).
static void a_swaying_start_levels_from_the_window_not_an_ambiguous_fix_tilt()
{
    const double d = M_PI / 180.0;
    EstimatorConfig cfg;
    Estimator est(cfg, test_rig());
    const EarthModel e = earth_at(45.0, 200.0);
    const double roll = 4 * d, pitch = -3 * d;
    const Quat q = quat_from_ypr(1.0, pitch, roll);
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    int k = 0;
    for (; k < 400; k++)  // a swaying window levels over its full still_window_s (2 s)
        est.on_imu(accel_imu(e, q, sway(k * kDt, true), kT0 + k * 5000000LL), poses, innov);
    FixInput f = fix_at(kT0 + (k - 1) * 5000000LL - 1000000LL, sway((k - 1) * kDt, false),
                        quat_from_ypr(1.0, pitch + 12 * d, roll - 9 * d));
    f.cov_att_rad2 = Vec3(8 * d * 8 * d, 8 * d * 8 * d, 35 * d * 35 * d).asDiagonal();
    est.on_fix(f, innov);
    RS_CHECK(est.started() && est.ekf());
    if (!est.ekf())
        return;
    const Mat3 c = est.ekf()->x.q_site_from_body.toRotationMatrix();
    const double er = std::abs(std::atan2(c(2, 1), c(2, 2)) - roll) / d, ep = std::abs(std::asin(-c(2, 0)) - pitch) / d;
    const Mat3 pa = est.ekf()->cov(Block::att, Block::att);
    const double sigma = std::sqrt(std::max(pa(0, 0), pa(1, 1))) / d;
    RS_CHECK_MSG(std::max(er, ep) <= 3.0 * sigma && std::max(er, ep) < 3.0,
                 "tilt %.2f, %.2f deg off at a sigma of %.2f", er, ep, sigma);
    RS_CHECK_MSG(sigma > 1.0 && sigma < 8.0, "tilt sigma %.2f deg", sigma);  // the fix weighed in, not taken
}

// The heading bank, no attitude on the fixes: while the rig stands (swaying) no fix tells one heading from another,
// so no hypothesis is pruned; once it accelerates, the fixes settle it on the true heading.
static void the_heading_bank_prunes_only_once_the_fixes_show_motion()
{
    EstimatorConfig cfg;
    EstimatorBank bank(cfg, test_rig());
    const EarthModel e = earth_at(45.0, 200.0);
    const double yaw = 2.2;
    const Quat q = quat_from_ypr(yaw, 0.0, 0.0);
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    Vec3 p = Vec3::Zero(), v = Vec3::Zero();
    const Vec3 fwd = q.toRotationMatrix().col(0);
    size_t standing = 0;
    for (int k = 0; k < 1600; k++) {
        const double s = k * kDt;
        const Vec3 a = s < 3.0 ? Vec3::Zero() : s < 5.0 ? Vec3(fwd * 1.0) : Vec3(-fwd * 0.5);  // walk off, then slow
        v += a * kDt;
        p += v * kDt;
        bank.on_imu(accel_imu(e, q, a + sway(s, true), kT0 + k * 5000000LL), poses, innov);
        if (k % 13 == 5) {
            FixInput f = fix_at(kT0 + k * 5000000LL, p + sway(s, false), Quat::Identity());
            f.has_attitude = false;
            bank.on_fix(f, innov);
        }
        if (k == 590)
            standing = bank.hypotheses();
    }
    RS_CHECK_MSG(standing == (size_t)cfg.heading_hypotheses, "%zu hypotheses left while standing", standing);
    RS_CHECK_MSG(bank.hypotheses() == 1, "%zu hypotheses left after 5 s of motion", bank.hypotheses());
    if (bank.ekf()) {
        const double err = std::abs(wrap_pi(yaw_of(bank.ekf()->x.q_site_from_body) - yaw));
        RS_CHECK_MSG(err < 5.0 * M_PI / 180.0, "settled %.1f deg off", err * 180.0 / M_PI);
    }
}

// A still rig, an IMU gap beyond imu.max_gap_s (a clean restart) over which it was set down 1 deg steeper, then
// still again: the restarted filter's full ZUPTs run. The detector's drift check compares the window's mean
// specific force with the one its still run began with; a reference kept from before the restart (the run never
// ended: the detector is not due while the filter waits for its fixes) was 0.17 m/s^2 off and held every ZUPT of
// the new still run off as "accelerating".
static void a_restart_begins_the_full_zupts_drift_reference_anew()
{
    const double d = M_PI / 180.0;
    const EarthModel e = earth_at(45.0, 200.0);
    const Quat q1 = quat_from_ypr(0.5, 0.0, 0.0), q2 = quat_from_ypr(0.5, 1.0 * d, 0.0);
    EstimatorConfig cfg;
    Estimator est(cfg, test_rig());
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    const int k_gap = 1000, k_end = 3000;
    size_t before = 0;
    for (int k = 0; k < k_end; k++) {
        if (k > k_gap && k < k_gap + 200)
            continue;  // 1 s of IMU lost
        const Quat &q = k < k_gap ? q1 : q2;
        const int64_t t = kT0 + k * 5000000LL;
        est.on_imu(perfect_imu(e, q, Vec3::Zero(), t), poses, innov);
        if (k % 13 == 2)
            est.on_fix(fix_at(t, Vec3::Zero(), q), innov);
        if (k == k_gap)
            before = innov.size();
    }
    RS_CHECK(est.counters().restarts == 1 && est.started());
    int accepted_before = 0, accepted_after = 0;
    for (size_t i = 0; i < innov.size(); i++)
        if (innov[i].source == "zupt_full" && innov[i].accepted)
            (i < before ? accepted_before : accepted_after)++;
    RS_CHECK(accepted_before > 20);
    // after the restart: 2 s of levelling, then ~4 s still at 10 Hz
    RS_CHECK_MSG(accepted_after > 20, "%d full ZUPTs accepted after the restart (%d before)", accepted_after,
                 accepted_before);
}

// A still rig whose fixes jump 20 m (the filter, not the camera, is wrong: a reset to the fixes after 1.5 s of them
// gated), and a fix inside the reset fix's IMU interval that arrives 150 ms late: the re-propagation repeats the
// reset as the first pass made it, the velocity's covariance too (no full ZUPT until the fixes know the velocity
// again: a replay that kept the velocity's covariance let the ZUPTs back in at once), to the same state as the fix
// on time.
static Estimator run_reset_scene(int extra_delay, int64_t t_extra, int64_t *t_reset)
{
    const EarthModel e = earth_at(45.0, 200.0);
    const Quat q = quat_from_ypr(0.5, 0.0, 0.0);
    EstimatorConfig cfg;
    Estimator est(cfg, test_rig());
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    for (int k = 0; k < 1800; k++) {
        const int64_t t = kT0 + k * 5000000LL;
        if (k % 13 == 2) {
            FixInput f = fix_at(t - 2000000, Vec3(k < 800 ? 0.0 : 20.0, 0.0, 0.0), q);
            est.on_fix(f, innov);
        }
        if (t_extra > 0 && t_extra > t - 5000000 && t_extra <= t && extra_delay == 0)
            est.on_fix(fix_at(t_extra, Vec3(20.0, 0.0, 0.0), q, 100.0), innov);
        const int64_t resets = est.counters().resets;
        est.on_imu(perfect_imu(e, q, Vec3::Zero(), t), poses, innov);  // (the fix of this interval applied here)
        if (t_reset && *t_reset < 0 && est.counters().resets > resets)
            *t_reset = t - 2000000;
        if (t_extra > 0 && extra_delay > 0 && t == t_extra + 1000000 + extra_delay * 5000000LL)
            est.on_fix(fix_at(t_extra, Vec3(20.0, 0.0, 0.0), q, 100.0), innov);
    }
    return est;
}

static void a_late_fix_repeats_a_reset_to_the_same_state()
{
    int64_t t_reset = -1;
    run_reset_scene(0, -1, &t_reset);
    RS_CHECK(t_reset > 0);
    if (t_reset <= 0)
        return;
    Estimator a = run_reset_scene(0, t_reset + 1000000, nullptr);
    Estimator b = run_reset_scene(30, t_reset + 1000000, nullptr);
    RS_CHECK(a.counters().resets == 1 && b.counters().resets == 1);
    RS_CHECK(b.counters().fixes_late == 1 && a.counters().fixes_late == 0);
    const Vec3 pa = a.ekf()->x.p_m, pb = b.ekf()->x.p_m;
    RS_CHECK_MSG((pa - pb).norm() < 1e-9, "on time %.6f %.6f, late %.6f %.6f", pa.x(), pa.y(), pb.x(), pb.y());
    const double va = a.ekf()->cov(Block::vel, Block::vel)(0, 0), vb = b.ekf()->cov(Block::vel, Block::vel)(0, 0);
    RS_CHECK_MSG(std::abs(va - vb) <= 1e-12 + 1e-9 * va, "velocity variance on time %.6g, late %.6g", va, vb);
}

// The heading bank over a clean restart while it stands unsettled (all hypotheses, no fix has shown motion yet): the
// rig is carried 1 m over a 1 s IMU gap and stands (swaying) again. The fixes after the restart show no motion of
// their own; the reference from before it must not make their first one look like motion.
static void the_heading_bank_forgets_its_motion_reference_over_a_restart()
{
    EstimatorConfig cfg;
    EstimatorBank bank(cfg, test_rig());
    const EarthModel e = earth_at(45.0, 200.0);
    const Quat q = quat_from_ypr(2.2, 0.0, 0.0);
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    size_t after = 0;
    for (int k = 0; k < 2600; k++) {
        if (k > 800 && k < 1000)
            continue;  // 1 s lost: a restart; the rig carried 1 m north meanwhile
        const double s = k * kDt;
        const Vec3 p(0.0, k < 800 ? 0.0 : 1.0, 0.0);
        bank.on_imu(accel_imu(e, q, sway(s, true), kT0 + k * 5000000LL), poses, innov);
        if (k % 13 == 5) {
            FixInput f = fix_at(kT0 + k * 5000000LL, p + sway(s, false), Quat::Identity());
            f.has_attitude = false;
            bank.on_fix(f, innov);
        }
        if (k == 2599)
            after = bank.hypotheses();
    }
    RS_CHECK(bank.counters().restarts >= 1);
    RS_CHECK_MSG(after == (size_t)cfg.heading_hypotheses, "%zu hypotheses left standing after the restart", after);
}

// A fix at the IMU's first sample (one sample in the levelling window, its increments zero as a first DMU-11 message's
// can be): the window cannot level, the fix's attitude does (a level from that one sample left the whole-rig
// simulation 8 deg off in tilt and metres off in position).
static void a_start_on_the_first_imu_sample_levels_from_the_fix()
{
    const double d = M_PI / 180.0;
    const EarthModel e = earth_at(45.0, 200.0);
    const Quat q = quat_from_ypr(0.5, 3.0 * d, -5.0 * d);
    EstimatorConfig cfg;
    Estimator est(cfg, test_rig());
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    ImuInput first = perfect_imu(e, q, Vec3::Zero(), kT0);
    first.dvel_m_s.setZero();
    est.on_imu(first, poses, innov);
    FixInput f = fix_at(kT0, Vec3::Zero(), q);
    f.cov_att_rad2 = Mat3::Identity() * (8.0 * d) * (8.0 * d);  // a single tag: the fix weighs little against a level
    est.on_fix(f, innov);
    est.on_imu(perfect_imu(e, q, Vec3::Zero(), kT0 + 5000000LL), poses, innov);
    RS_CHECK(est.started() && est.ekf());
    if (!est.ekf())
        return;
    const double err = quat_log(est.ekf()->x.q_site_from_body * q.conjugate()).head<2>().norm() / d;
    RS_CHECK_MSG(err < 0.5, "tilt %.2f deg off after a start on the first IMU sample", err);
}

int main()
{
    RS_RUN(earth_model_matches_wgs84_normal_gravity);
    RS_RUN(static_perfect_imu_stays_put_and_covariance_stays_symmetric);
    RS_RUN(blockwise_propagation_matches_dense_reference);
    RS_RUN(every_simd_width_gives_the_same_bits);
    RS_RUN(generic_update_is_joseph_and_names_blocks);
    RS_RUN(glrt_detects_still_and_motion);
    RS_RUN(a_held_position_lets_go_at_the_first_moving_sample);
    RS_RUN(late_fix_repropagates_to_the_same_state_as_an_on_time_fix);
    RS_RUN(replay_of_the_same_inputs_is_bit_identical);
    RS_RUN(pose_waits_for_the_first_fix_and_reports_reliability);
    RS_RUN(fix_inside_an_imu_interval_is_applied_at_its_instant);
    RS_RUN(implausible_imu_increments_are_rejected_and_the_state_stays_sane);
    RS_RUN(tuning_file_errors_name_the_key);
    RS_RUN(platform_presets_sit_under_the_tuning_file);
    RS_RUN(a_swaying_start_levels_from_the_window_not_an_ambiguous_fix_tilt);
    RS_RUN(the_heading_bank_prunes_only_once_the_fixes_show_motion);
    RS_RUN(a_restart_begins_the_full_zupts_drift_reference_anew);
    RS_RUN(a_late_fix_repeats_a_reset_to_the_same_state);
    RS_RUN(the_heading_bank_forgets_its_motion_reference_over_a_restart);
    RS_RUN(a_start_on_the_first_imu_sample_levels_from_the_fix);
    RS_DONE();
}
