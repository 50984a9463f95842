// Camera fix fusion: p_cam = p + C l (lever arm), Joseph update through the generic EKF update, gating and reset.
#include "aid_camera.hpp"

#include <algorithm>

#include "yaml_read.hpp"

namespace rigsync {

CameraAid::CameraAid(const CameraAidConfig &c, double reset_vel_sigma_m_s, const Rig &rig)
    : cfg_(c), reset_vel_sigma_m_s_(reset_vel_sigma_m_s), lever_m_(rig.camera.p_cam_in_body_m)
{
}

// the fix's covariance scaled by sigma_scale^2 (the fix noise scale: a tag front-end that under- or overstates its
// errors), then floored per axis
static Mat3 fix_cov(const Mat3 &c_in, double sigma_scale, double floor_m)
{
    Mat3 c = 0.5 * (c_in + c_in.transpose());
    if (!c.allFinite() || c.trace() <= 0.0)
        c = Mat3::Identity() * 0.05 * 0.05;  // a fix without covariance: 5 cm per axis
    c *= sigma_scale * sigma_scale;
    for (int i = 0; i < 3; i++)
        c(i, i) = std::max(c(i, i), floor_m * floor_m);
    return c;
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
    const Mat3 c = ekf.x.q_site_from_body.toRotationMatrix();
    Measurement m;
    m.init(3);
    m.r = fix_cov(fix.cov_p_m2, cfg_.pos_sigma_scale, cfg_.pos_sigma_floor_m);
    m.gate_chi2 = cfg_.gate_chi2;
    const bool lever = cfg_.lever_arm && fix.has_attitude && lever_m_.squaredNorm() > 0.0;
    if (lever) {
        // the camera centre is what the tags measured; the fix moved it to the IMU with the camera's own attitude
        const Vec3 p_cam_meas = fix.p_body_m + fix.q_site_from_body.toRotationMatrix() * lever_m_;
        const Vec3 l_site = c * lever_m_;
        m.residual = p_cam_meas - (ekf.x.p_m + l_site);
        m.jac(Block::pos) = Mat3::Identity();
        m.jac(Block::att) = -skew(l_site);
    } else {
        m.residual = fix.p_body_m - ekf.x.p_m;
        m.jac(Block::pos) = Mat3::Identity();
    }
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
            ekf.x.p_m = fix.p_body_m;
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
