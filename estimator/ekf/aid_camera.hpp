// Camera fix aiding: the body-origin position (the lever move's second-order error modelled), optional attitude, chi-square gate, median window, reset.
#pragma once

#include <deque>

#include "aiding.hpp"
#include "rig.hpp"

namespace rigsync {

// tuning section camera (events: FIX)
struct CameraAidConfig : AidingConfigOf<CameraAidConfig> {
    bool enabled = true;
    bool use_attitude = false;         // full pose when the fix has one
    bool lever_arm = true;             // model the front-end's lever move (its second-order attitude error)
    double pos_sigma_scale = 1.0;      // each fix's stated position sigma times this (rigsync tune sets it)
    double pos_sigma_floor_m = 0.003;
    double att_sigma_deg = 1.0;        // when the fix carries no attitude covariance
    double gate_chi2 = 16.27;          // 3 dof, 99.9 %
    double att_gate_chi2 = 16.27;
    int median_window = 0;             // the study's median filter on fix positions (0: off)
    double median_max_dev_m = 0.5;
    int reset_after_rejections = 3;    // consecutive rejected fixes that force a reset to the fix (and reset_min_s)
    double reset_min_s = 1.5;          // ... spanning at least this long
    double max_latency_s = 0.5;        // history kept for late fixes
};

class CameraAid {
public:
    // reset_vel_sigma_m_s: the velocity 1-sigma after a reset to a fix (the start section's init_vel_sigma_m_s)
    CameraAid(const CameraAidConfig &c, double reset_vel_sigma_m_s, const Rig &rig);
    // Applies one fix at the filter's current instant (the caller propagated to fix.t_ns).
    // Appends the records; returns true when the position was accepted (or the filter was reset to it).
    bool apply(Ekf &ekf, const FixInput &fix, std::vector<InnovationRecord> &out);
    // The median-window check runs once per fix, on arrival (not again on re-propagation).
    bool median_ok(const FixInput &fix);
    // The body origin the fix measures and that measurement's covariance (scaled and floored as the update takes
    // it): p_body_m less the mean of the lever move's second-order error, cov_p_m2 plus that error's covariance.
    void body_fix(const FixInput &fix, Vec3 &p_m, Mat3 &cov_m2) const;
    // A filter started at the fix's p_body_m with cov_p_m2 (Estimator::start): the same correction.
    void correct_start(Ekf &ekf, const FixInput &fix) const;

private:
    // the mean and covariance of the second-order error of the front-end's lever move (zero without one)
    void lever_move(const FixInput &fix, Vec3 &mean_m, Mat3 &cov_m2) const;
    const CameraAidConfig &cfg_;
    double reset_vel_sigma_m_s_;
    Vec3 lever_m_;                 // camera centre in the body frame
    std::deque<Vec3> recent_m_;    // recent fix positions for the median window
    int consecutive_rejected_ = 0;
    int64_t first_rejected_ns_ = 0;
};

}  // namespace rigsync
