// Velocity constraints: vertical ZUPT (hand-held), full ZUPT when the GLRT detector fires, trolley NHC.
#pragma once

#include <deque>

#include "aiding.hpp"
#include "ekf_config.hpp"

namespace rigsync {

// Generalised likelihood ratio test on a window of specific force and rate (Skog et al., IEEE TBME 2010).
class GlrtDetector {
public:
    GlrtDetector(int window, double accel_sigma_m_s2, double gyro_sigma_rad_s, double threshold);
    // Adds one sample (rates and specific force, body frame); returns true when the window is stationary.
    bool add(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2);
    double statistic() const { return stat_; }
    Vec3 mean_gyro_rad_s() const { return sum_gyro_ / (double)gyro_.size(); }
    Vec3 mean_accel_m_s2() const { return sum_accel_ / (double)accel_.size(); }

private:
    int window_;
    double inv_var_a_, inv_var_g_, threshold_;
    std::deque<Vec3> gyro_, accel_;
    Vec3 sum_gyro_ = Vec3::Zero(), sum_accel_ = Vec3::Zero();
    double stat_ = 0.0;
};

// z = 0 on the vertical velocity.
void zupt_vertical_apply(Ekf &ekf, const EstimatorConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out);
// z = 0 on the body-frame lateral and vertical velocity (wheeled trolley; aid_nhc.cpp).
void nhc_apply(Ekf &ekf, const EstimatorConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out);
// z = 0 on the velocity and the Earth-relative angular rate (gyro bias observed).
bool zupt_full_apply(Ekf &ekf, const EstimatorConfig &cfg, const EarthModel &earth, int64_t t_ns,
                     const Vec3 &mean_gyro_rad_s, std::vector<InnovationRecord> &out);

}  // namespace rigsync
