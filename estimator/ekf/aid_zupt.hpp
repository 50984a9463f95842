// Velocity constraints: vertical ZUPT (hand-held), full ZUPT when the GLRT detector fires, trolley NHC.
#pragma once

#include <vector>

#include "aiding.hpp"

namespace rigsync {

// the tuning of a velocity pseudo-measurement at a fixed rate (zupt_vertical, nhc): one section, four keys
struct VelocityConstraintTuning {
    bool enabled;
    double sigma_m_s;
    double rate_hz;
    double gate_chi2;           // 0: never gated (a pseudo-measurement)
};
// reads enabled, sigma_m_s, rate_hz and gate_chi2 of such a section, refusing any other key (aid_zupt_vertical.cpp)
void parse_velocity_constraint(const YAML::Node &n, const YamlAt &at, VelocityConstraintTuning &c);

// tuning section zupt_vertical (aid_zupt_vertical.cpp)
struct ZuptVerticalConfig : AidingConfigOf<ZuptVerticalConfig>, VelocityConstraintTuning {
    ZuptVerticalConfig() : VelocityConstraintTuning{true, 0.25, 10.0, 0.0} {}
};

// tuning section zupt_full: the full ZUPT with a GLRT stationary detector (aid_zupt_full.cpp)
struct ZuptFullConfig : AidingConfigOf<ZuptFullConfig> {
    bool enabled = true;
    int window = 20;                      // IMU samples
    double threshold = 50.0;              // T per sample ~ 6 at rest for the DMU-11 class
    double accel_sigma_m_s2 = 0.01;       // detector noise figures
    double gyro_sigma_rad_s = 0.002;
    double vel_sigma_m_s = 0.01;
    // the rate measurement's 1-sigma; 0: 1.5 x the tuning's ARW over the window (imu.arw_deg_sqrt_h: 0.8 and 20
    // samples at 200 Hz give 1.1e-3 rad/s; the former fixed 5e-4 was below the noise of a unit at the tuned ARW
    // and left the horizontal gyro bias overconfident after a still start)
    double rate_sigma_rad_s = 0.0;
    double rate_hz = 10.0;
    double gate_chi2 = 22.46;             // 6 dof, 99.9 %
    // position hold: after an accepted update the position is not integrated (the velocity estimate's errors are
    // not motion; integrating them made the stated position walk ~3 mm/sqrt(s) on a still rig, 4x the real error)
    // until the next due step, or until one sample's own statistic exceeds release_threshold (motion within a step)
    bool position_hold = true;
    double hold_pos_rw_m_sqrt_s = 5e-5;  // the held position's noise (creep below the detector; 1.2 mm in 10 min)
    double release_threshold = 250.0;    // one sample's |a - mean|^2 / sa^2 + |w|^2 / sg^2
    // the fixes' veto: a constant velocity (a trolley gliding, a creep, a smooth start) is still to the detector;
    // when the fixes of a still spell disagree with it (their weighted NIS beyond its 99.99 % bound) the spell ends,
    // the velocity and position covariance grow by what a creep of veto_creep_m_s could have done over the spell
    // (at most veto_s of it), and no full ZUPT runs for veto_s (the fixes meanwhile find the velocity the ZUPTs held
    // at zero: a veto ended by the first moving step let the next ZUPT pin it again)
    double veto_creep_m_s = 0.3;
    double max_vel_sigma_m_s = 0.1;  // after a reset or veto, no full ZUPT until the velocity's 1-sigma is below
    // a smooth acceleration is still to the detector too (it compares each sample with its 0.1 s window's mean):
    // while the detector says still, the window's mean specific force is compared with the one where the still run
    // began, and a drift beyond this (a tilt of the specific force without rotation) is motion
    double drift_accel_m_s2 = 0.05;
    double veto_s = 5.0;
};

// tuning section nhc: non-holonomic constraint, zero lateral and vertical body velocity (aid_nhc.cpp)
struct NhcConfig : AidingConfigOf<NhcConfig>, VelocityConstraintTuning {
    NhcConfig() : VelocityConstraintTuning{false, 0.03, 20.0, 0.0} {}
};

// Generalised likelihood ratio test on a window of specific force and rate (Skog et al., IEEE TBME 2010).
class GlrtDetector {
public:
    GlrtDetector(int window, double accel_sigma_m_s2, double gyro_sigma_rad_s, double threshold);
    // Adds one sample (rates and specific force, body frame).
    void push(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2);
    // Evaluates the test on the current window (only when a ZUPT could be due: the statistic costs O(window)).
    bool stationary();
    // push + stationary
    bool add(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2)
    {
        push(gyro_rad_s, accel_m_s2);
        return stationary();
    }
    double statistic() const { return stat_; }
    // the newest sample's own term of the statistic against the window's mean specific force
    double last_sample_statistic() const;
    Vec3 mean_gyro_rad_s() const { return n_ ? Vec3(sum_gyro_ / (double)n_) : Vec3::Zero(); }
    Vec3 mean_accel_m_s2() const { return n_ ? Vec3(sum_accel_ / (double)n_) : Vec3::Zero(); }

private:
    int window_;
    double inv_var_a_, inv_var_g_, threshold_;
    std::vector<Vec3> gyro_, accel_;   // rings of `window_` samples
    int head_ = 0, n_ = 0;
    Vec3 sum_gyro_ = Vec3::Zero(), sum_accel_ = Vec3::Zero();
    double stat_ = 0.0;
};

// z = 0 on the vertical velocity.
void zupt_vertical_apply(Ekf &ekf, const ZuptVerticalConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out);
// z = 0 on the body-frame lateral and vertical velocity (wheeled trolley; aid_nhc.cpp).
void nhc_apply(Ekf &ekf, const NhcConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out);
// z = 0 on the velocity and the Earth-relative angular rate (gyro bias observed); true when accepted.
// rate_sigma_rad_s: the rate measurement's 1-sigma (zupt_full_rate_sigma)
bool zupt_full_apply(Ekf &ekf, const ZuptFullConfig &cfg, const EarthModel &earth, int64_t t_ns,
                     const Vec3 &mean_gyro_rad_s, double rate_sigma_rad_s, std::vector<InnovationRecord> &out);
// cfg.rate_sigma_rad_s, or when 0 1.5 x the ARW of arw_rad_sqrt_s averaged over the window at imu_rate_hz
double zupt_full_rate_sigma(const ZuptFullConfig &cfg, double arw_rad_sqrt_s, double imu_rate_hz);

}  // namespace rigsync
