// Full ZUPT: GLRT stationary detector on the IMU window, then zero velocity and zero Earth-relative rate.
#include <algorithm>
#include <cmath>

#include "aid_zupt.hpp"
#include "ekf_config.hpp"
#include "yaml_read.hpp"

namespace rigsync {

GlrtDetector::GlrtDetector(int window, double accel_sigma_m_s2, double gyro_sigma_rad_s, double threshold)
    : window_(window), inv_var_a_(1.0 / (accel_sigma_m_s2 * accel_sigma_m_s2)),
      inv_var_g_(1.0 / (gyro_sigma_rad_s * gyro_sigma_rad_s)), threshold_(threshold), gyro_(window), accel_(window)
{
}

void GlrtDetector::push(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2)
{
    if (n_ == window_) {
        sum_gyro_ -= gyro_[head_];
        sum_accel_ -= accel_[head_];
    } else {
        n_++;
    }
    gyro_[head_] = gyro_rad_s;
    accel_[head_] = accel_m_s2;
    sum_gyro_ += gyro_rad_s;
    sum_accel_ += accel_m_s2;
    head_ = (head_ + 1) % window_;
}

double GlrtDetector::last_sample_statistic() const
{
    if (n_ == 0)
        return 0.0;
    const int last = (head_ + window_ - 1) % window_;
    const Vec3 gu = sum_accel_ / (double)n_;
    return (accel_[last] - gu).squaredNorm() * inv_var_a_ + gyro_[last].squaredNorm() * inv_var_g_;
}

bool GlrtDetector::stationary()
{
    if (n_ < window_) {
        stat_ = 0.0;
        return false;
    }
    // T = 1/W sum( |a_k - g u|^2 / sa^2 + |w_k|^2 / sg^2 ), g u = the mean specific force (direction and size)
    const Vec3 gu = sum_accel_ / (double)window_;
    if (!(gu.norm() > 0.0)) {
        stat_ = 1e300;
        return false;
    }
    double t = 0.0;
    for (int k = 0; k < window_; k++)
        t += (accel_[k] - gu).squaredNorm() * inv_var_a_ + gyro_[k].squaredNorm() * inv_var_g_;
    stat_ = t / window_;
    return stat_ < threshold_;
}

bool zupt_full_apply(Ekf &ekf, const ZuptFullConfig &cfg, const EarthModel &earth, int64_t t_ns,
                     const Vec3 &mean_gyro_rad_s, double rate_sigma_rad_s, std::vector<InnovationRecord> &out)
{
    Measurement m;
    m.init(6);
    // velocity: z = 0
    m.residual.head<3>() = -ekf.x.v_m_s;
    m.jac(Block::vel).topRows<3>() = Mat3::Identity();
    // rate: the gyros should read bias + Earth rate; the rest is bias error
    const Mat3 c = ekf.x.q_site_from_body.toRotationMatrix();
    const Vec3 w_ie_body = c.transpose() * earth.omega_ie_site_rad_s;
    const Vec3 w_corr = mean_gyro_rad_s.cwiseQuotient(Vec3::Ones() + ekf.x.gyro_scale);
    m.residual.tail<3>() = w_corr - w_ie_body - ekf.x.gyro_bias_rad_s;
    m.jac(Block::gyro_bias).bottomRows<3>() = Mat3::Identity();
    const double sv = cfg.vel_sigma_m_s, sw = rate_sigma_rad_s;
    for (int i = 0; i < 3; i++) {
        m.r(i, i) = sv * sv;
        m.r(i + 3, i + 3) = sw * sw;
    }
    m.gate_chi2 = cfg.gate_chi2;
    const UpdateResult r = ekf.update(m);
    out.push_back(innovation_record(t_ns, "zupt_full", m, r));
    return r.accepted;
}

double zupt_full_rate_sigma(const ZuptFullConfig &cfg, double arw_rad_sqrt_s, double imu_rate_hz)
{
    if (cfg.rate_sigma_rad_s > 0.0)
        return cfg.rate_sigma_rad_s;
    const double window_s = std::max(1, cfg.window) / imu_rate_hz;
    return std::max(1e-7, 1.5 * arw_rad_sqrt_s / std::sqrt(window_s));
}

namespace {

// The detector sees every IMU sample; it is evaluated only where the ZUPT is due (its statistic costs O(window)).
class ZuptFull : public RateAid {
public:
    ZuptFull(const ZuptFullConfig &c, const EarthModel &earth, double rate_sigma_rad_s)
        : c_(c), earth_(earth), glrt_(c.window, c.accel_sigma_m_s2, c.gyro_sigma_rad_s, c.threshold),
          rate_sigma_(rate_sigma_rad_s)
    {
    }
    bool enabled() const override { return c_.enabled; }
    double rate_hz() const override { return c_.rate_hz; }
    void observe(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2, bool due, AidNote &note) override
    {
        glrt_.push(gyro_rad_s, accel_m_s2);
        note.moving = glrt_.last_sample_statistic() > c_.release_threshold;
        note.stationary = due && glrt_.stationary();
        note.mean_gyro_rad_s = glrt_.mean_gyro_rad_s();
        if (!due)
            return;
        // the still run's reference specific force, from the IMU alone (a re-propagation reuses the notes)
        if (!note.stationary) {
            run_ = false;
        } else if (!run_) {
            run_ = true;
            f_sum_ = glrt_.mean_accel_m_s2();
            n_ref_ = 1;
        } else if ((glrt_.mean_accel_m_s2() - f_sum_ / (double)n_ref_).norm() > c_.drift_accel_m_s2) {
            note.stationary = false;  // accelerating smoothly: the reference stays until the detector sees motion
        } else {
            f_sum_ += glrt_.mean_accel_m_s2();  // the reference: the mean over the run's still steps
            n_ref_++;
        }
    }
    void apply(Ekf &ekf, AidStep &step, std::vector<InnovationRecord> &out) override
    {
        NominalState &x = ekf.x;
        x.position_held = false;
        if (!step.note.stationary || step.t_ns < x.zupt_veto_until_ns) {
            x.still_since_ns = -1;  // moving, or still to the IMU while moving to the fixes
            return;
        }
        // after a reset the filter does not know its velocity and cannot tell a stop from a glide (a constant
        // velocity is still to the detector): the ZUPT would pin whatever the platform does; it waits until the
        // fixes know the velocity again
        if (x.velocity_reset) {
            const Mat3 pv = ekf.cov(Block::vel, Block::vel);
            if (!(std::sqrt(std::max(pv(0, 0), pv(1, 1))) <= c_.max_vel_sigma_m_s))
                return;
            x.velocity_reset = false;
        }
        step.velocity_held = true;
        if (zupt_full_apply(ekf, c_, earth_, step.t_ns, step.note.mean_gyro_rad_s, rate_sigma_, out)) {
            step.zero_velocity_accepted = true;
            x.position_held = c_.position_hold;
            if (x.still_since_ns < 0) {
                x.still_since_ns = step.t_ns;
                x.still_fix_nis = x.still_fix_dof = 0.0;
            }
        }  // a gated update leaves the spell open: its fixes go on counting while the detector says still
    }

    void restart() override
    {
        run_ = false;  // a new still run, a new reference
        f_sum_.setZero();
        n_ref_ = 0;
    }

private:
    const ZuptFullConfig &c_;
    const EarthModel &earth_;
    GlrtDetector glrt_;
    double rate_sigma_;
    bool run_ = false;           // the detector has said still at every due step since the run began
    Vec3 f_sum_ = Vec3::Zero();  // the window means of the run's still steps, and their count
    int64_t n_ref_ = 0;
};

void parse(const YAML::Node &n, const YamlAt &at, AidingConfig &base)
{
    auto &c = static_cast<ZuptFullConfig &>(base);
    yaml_check_keys(n, at,
                    {"enabled", "window", "threshold", "accel_sigma_m_s2", "gyro_sigma_rad_s", "vel_sigma_m_s",
                     "rate_sigma_rad_s", "rate_hz", "gate_chi2", "position_hold", "hold_pos_rw_m_sqrt_s",
                     "release_threshold", "veto_creep_m_s", "veto_s", "max_vel_sigma_m_s", "drift_accel_m_s2"});
    yaml_opt(n, "enabled", at, c.enabled);
    yaml_opt(n, "window", at, c.window, 2, 10000);
    yaml_opt(n, "threshold", at, c.threshold, 0.0, 1e12);
    yaml_opt(n, "accel_sigma_m_s2", at, c.accel_sigma_m_s2, 1e-6, 100.0);
    yaml_opt(n, "gyro_sigma_rad_s", at, c.gyro_sigma_rad_s, 1e-7, 100.0);
    yaml_opt(n, "vel_sigma_m_s", at, c.vel_sigma_m_s, 1e-5, 100.0);
    yaml_opt(n, "rate_sigma_rad_s", at, c.rate_sigma_rad_s, 0.0, 100.0);
    yaml_opt(n, "rate_hz", at, c.rate_hz, 0.01, 100000.0);
    yaml_opt(n, "gate_chi2", at, c.gate_chi2, 0.0, 1e6);
    yaml_opt(n, "position_hold", at, c.position_hold);
    yaml_opt(n, "hold_pos_rw_m_sqrt_s", at, c.hold_pos_rw_m_sqrt_s, 0.0, 10.0);
    yaml_opt(n, "release_threshold", at, c.release_threshold, 0.0, 1e12);
    yaml_opt(n, "veto_creep_m_s", at, c.veto_creep_m_s, 0.0, 100.0);
    yaml_opt(n, "veto_s", at, c.veto_s, 0.0, 3600.0);
    yaml_opt(n, "max_vel_sigma_m_s", at, c.max_vel_sigma_m_s, 0.0, 1000.0);
    yaml_opt(n, "drift_accel_m_s2", at, c.drift_accel_m_s2, 0.0, 1000.0);
}

}  // namespace

extern const AidingSourceInfo aid_zupt_full = {
    "zupt_full", AidingKind::imu_rate, [] { return std::unique_ptr<AidingConfig>(new ZuptFullConfig); }, parse,
    [](const EstimatorConfig &cfg, const EarthModel &earth) -> std::unique_ptr<AidSource> {
        const ZuptFullConfig &z = cfg.aiding.get<ZuptFullConfig>();
        return std::make_unique<ZuptFull>(z, earth,
                                          zupt_full_rate_sigma(z, cfg.process_noise().arw_rad_sqrt_s, cfg.imu_rate_hz));
    }};

}  // namespace rigsync
