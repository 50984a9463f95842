// Velocity constraints: vertical ZUPT (hand-held), full ZUPT when the GLRT detector fires, trolley NHC.
#pragma once

#include <vector>

#include "aiding.hpp"
#include "ekf_config.hpp"

namespace rigsync {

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
    Vec3 mean_gyro_rad_s() const { return n_ ? Vec3(sum_gyro_ / (double)n_) : Vec3::Zero(); }

private:
    int window_;
    double inv_var_a_, inv_var_g_, threshold_;
    std::vector<Vec3> gyro_, accel_;   // rings of `window_` samples
    int head_ = 0, n_ = 0;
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
