// Camera fix fusion: the fix's body origin (the lever move's second-order error modelled), Joseph update through the
// generic EKF update, gating and reset.
//
// The fix is the IMU origin: rigsync-tags solved the camera centre p_c and attitude, moved the centre to the body
// with its own attitude (p_body = p_c - R_fix l, camera_fix_t) and stated cov_p_m2 = Jb C6 Jb', Jb = [[R_fix l]x, I]
// over the solve's [attitude, centre] covariance C6: the lever times the attitude's uncertainty, correlated with the
// centre's error as the corners made it (a lone tag's centre and attitude errors are one rotation about the tag).
// The message carries neither that correlation nor the centre's own covariance, so the centre cannot be rebuilt
// with an honest covariance: the filter takes the body origin with cov_p_m2 (exact to first order whatever the
// correlation). It used to add R_fix l back and weigh that centre with cov_p_m2, whose lever term the rebuild had
// cancelled: with an ambiguous single-tag attitude (35 deg of yaw through a 0.3 m lever, 0.16 m across the lever)
// that discarded the centre's information along an axis that jumped with the fix's noisy attitude, and with
// rigsync-tags' correlated C6 the rebuilt centre's real error can exceed cov_p_m2 (over simulated lone-tag solves,
// 1-6 m, 0.05-0.3 m levers: by 2x or more in some direction in 15 % of them); subtracting the lever term instead is
// exact only for a centre error independent of the attitude's (not positive definite in 9 % of those solves).
// What the first order misses is the move's curvature: with R_fix = exp([e]x) R (e the fix's attitude error, site
// frame), p_body - p = dp_c + [v]x e + 1/2 [e]x^2 v + O(e^3), v = R_fix l. The second-order term has the mean
// 1/2 (E - tr(E) I) v (E = cov_att_rad2) and, e Gaussian, the covariance 2 tr(M_a E M_b E) (q_a = e' M_a e); it is
// uncorrelated with the first-order terms (odd moments). At 35 deg it is 5 cm along the lever, where cov_p_m2 says
// 1.5 cm: fusing p_body_m as it stands, the walk through a 0.3 m lever had 3600 reliable poses beyond 0.25 m.
#include "aid_camera.hpp"

#include <algorithm>

#include "yaml_read.hpp"

namespace rigsync {

CameraAid::CameraAid(const CameraAidConfig &c, double reset_vel_sigma_m_s, const Rig &rig)
    : cfg_(c), reset_vel_sigma_m_s_(reset_vel_sigma_m_s), lever_m_(rig.camera.p_cam_in_body_m)
{
}

// the fix's covariance plus the lever move's second-order term, scaled by sigma_scale^2 (the fix noise scale: a tag
// front-end that under- or overstates its errors), then floored per axis
static Mat3 fix_cov(const Mat3 &c_in, const Mat3 &lever_term, double sigma_scale, double floor_m)
{
    Mat3 c = 0.5 * (c_in + c_in.transpose());
    if (!c.allFinite() || c.trace() <= 0.0)
        c = Mat3::Identity() * 0.05 * 0.05;  // a fix without covariance: 5 cm per axis
    c += lever_term;
    c *= sigma_scale * sigma_scale;
    for (int i = 0; i < 3; i++)
        c(i, i) = std::max(c(i, i), floor_m * floor_m);
    return c;
}

void CameraAid::lever_move(const FixInput &fix, Vec3 &mean_m, Mat3 &cov_m2) const
{
    mean_m.setZero();
    cov_m2.setZero();
    if (!cfg_.lever_arm || !fix.has_attitude || lever_m_.squaredNorm() <= 0.0)
        return;
    const Mat3 e = 0.5 * (fix.cov_att_rad2 + fix.cov_att_rad2.transpose());
    if (!e.allFinite() || e.trace() <= 0.0)
        return;
    const Vec3 v = fix.q_site_from_body.toRotationMatrix() * lever_m_;
    // q_a = 1/2 (e_a (e . v) - |e|^2 v_a) = e' M_a e
    Mat3 m[3];
    for (int a = 0; a < 3; a++) {
        const Vec3 u = Vec3::Unit(a);
        m[a] = 0.25 * (u * v.transpose() + v * u.transpose()) - 0.5 * v(a) * Mat3::Identity();
        mean_m(a) = (m[a] * e).trace();
    }
    for (int a = 0; a < 3; a++)
        for (int b = 0; b <= a; b++)
            cov_m2(a, b) = cov_m2(b, a) = 2.0 * (m[a] * e * m[b] * e).trace();
}

void CameraAid::body_fix(const FixInput &fix, Vec3 &p_m, Mat3 &cov_m2) const
{
    Vec3 mean;
    Mat3 cov;
    lever_move(fix, mean, cov);
    p_m = fix.p_body_m - mean;
    cov_m2 = fix_cov(fix.cov_p_m2, cov, cfg_.pos_sigma_scale, cfg_.pos_sigma_floor_m);
}

void CameraAid::correct_start(Ekf &ekf, const FixInput &fix) const
{
    Vec3 mean;
    Mat3 cov;
    lever_move(fix, mean, cov);
    if (mean.squaredNorm() <= 0.0 && cov.trace() <= 0.0)
        return;
    ekf.x.p_m -= mean;
    Eigen::MatrixXd p = ekf.covariance();
    const int at = ekf.layout().at(Block::pos);
    p.block<3, 3>(at, at) += cov;
    ekf.set_covariance(p);
}

bool CameraAid::median_ok(const FixInput &fix)
{
    if (cfg_.median_window <= 0)
        return true;
    recent_m_.push_back(fix.p_body_m);
    while ((int)recent_m_.size() > cfg_.median_window)
        recent_m_.pop_front();
    if ((int)recent_m_.size() < cfg_.median_window)
        return true;
    Vec3 med;
    for (int a = 0; a < 3; a++) {
        std::vector<double> v;
        for (const auto &p : recent_m_)
            v.push_back(p(a));
        std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
        med(a) = v[v.size() / 2];
    }
    return (fix.p_body_m - med).norm() <= cfg_.median_max_dev_m;
}

bool CameraAid::apply(Ekf &ekf, const FixInput &fix, std::vector<InnovationRecord> &out)
{
    Measurement m;
    m.init(3);
    Vec3 p_fix;
    Mat3 r_fix;
    body_fix(fix, p_fix, r_fix);
    m.r = r_fix;
    m.gate_chi2 = cfg_.gate_chi2;
    m.residual = p_fix - ekf.x.p_m;
    m.jac(Block::pos) = Mat3::Identity();
    UpdateResult r = ekf.update(m);
    InnovationRecord rec = innovation_record(fix.t_ns, "camera", m, r);
    bool used = r.accepted;
    if (r.accepted) {
        consecutive_rejected_ = 0;
    } else {
        if (consecutive_rejected_ == 0)
            first_rejected_ns_ = fix.t_ns;
        consecutive_rejected_++;
        // persistent disagreement: the filter, not the camera, is wrong; restart position and velocity
        if (cfg_.reset_after_rejections > 0 && consecutive_rejected_ >= cfg_.reset_after_rejections &&
            (fix.t_ns - first_rejected_ns_) * 1e-9 >= cfg_.reset_min_s) {
            ekf.x.p_m = p_fix;
            ekf.reset_block(Block::pos, m.r);
            ekf.reset_block(Block::vel, Mat3::Identity() * reset_vel_sigma_m_s_ * reset_vel_sigma_m_s_);
            rec.accepted = true;
            rec.reason = "reset";
            consecutive_rejected_ = 0;
            used = true;
        }
    }
    out.push_back(rec);

    if (used && cfg_.use_attitude && fix.has_attitude) {
        Measurement a;
        a.init(3);
        Mat3 ca = 0.5 * (fix.cov_att_rad2 + fix.cov_att_rad2.transpose());
        if (!ca.allFinite() || ca.trace() <= 0.0) {
            const double s = cfg_.att_sigma_deg * M_PI / 180.0;
            ca = Mat3::Identity() * s * s;
        }
        a.r = ca;
        a.gate_chi2 = cfg_.att_gate_chi2;
        const Quat q_pred = ekf.x.q_site_from_body * ekf.x.q_body_from_camfix;
        a.residual = quat_log(fix.q_site_from_body * q_pred.conjugate());  // sign-continuous: w >= 0 branch
        a.jac(Block::att) = Mat3::Identity();
        if (ekf.layout().has(Block::cam_misalign))
            a.jac(Block::cam_misalign) = q_pred.toRotationMatrix();
        UpdateResult ra = ekf.update(a);
        out.push_back(innovation_record(fix.t_ns, "camera_attitude", a, ra));
    }
    return used;
}

namespace {

void parse(const YAML::Node &n, const YamlAt &at, AidingConfig &base)
{
    auto &c = static_cast<CameraAidConfig &>(base);
    yaml_check_keys(n, at,
                    {"enabled", "use_attitude", "lever_arm", "pos_sigma_scale", "pos_sigma_floor_m", "att_sigma_deg",
                     "gate_chi2", "att_gate_chi2", "median_window", "median_max_dev_m", "reset_after_rejections",
                     "reset_min_s", "max_latency_s"});
    yaml_opt(n, "enabled", at, c.enabled);
    yaml_opt(n, "use_attitude", at, c.use_attitude);
    yaml_opt(n, "lever_arm", at, c.lever_arm);
    yaml_opt(n, "pos_sigma_scale", at, c.pos_sigma_scale, 0.01, 100.0);
    yaml_opt(n, "pos_sigma_floor_m", at, c.pos_sigma_floor_m, 0.0, 100.0);
    yaml_opt(n, "att_sigma_deg", at, c.att_sigma_deg, 1e-4, 180.0);
    yaml_opt(n, "gate_chi2", at, c.gate_chi2, 0.0, 1e6);
    yaml_opt(n, "att_gate_chi2", at, c.att_gate_chi2, 0.0, 1e6);
    yaml_opt(n, "median_window", at, c.median_window, 0, 101);
    yaml_opt(n, "median_max_dev_m", at, c.median_max_dev_m, 0.0, 1000.0);
    yaml_opt(n, "reset_after_rejections", at, c.reset_after_rejections, 0, 100000);
    yaml_opt(n, "reset_min_s", at, c.reset_min_s, 0.0, 3600.0);
    yaml_opt(n, "max_latency_s", at, c.max_latency_s, 0.0, 2.0);
}

}  // namespace

extern const AidingSourceInfo aid_camera = {
    "camera", AidingKind::fix_event, [] { return std::unique_ptr<AidingConfig>(new CameraAidConfig); }, parse,
    nullptr};

}  // namespace rigsync
