// Camera fix aiding: position (with the lever arm), optional attitude, chi-square gate, median window, reset.
#pragma once

#include <deque>

#include "aiding.hpp"
#include "ekf_config.hpp"
#include "rig.hpp"

namespace rigsync {

class CameraAid {
public:
    CameraAid(const EstimatorConfig &c, const Rig &rig);
    // Applies one fix at the filter's current instant (the caller propagated to fix.t_ns).
    // Appends the records; returns true when the position was accepted (or the filter was reset to it).
    bool apply(Ekf &ekf, const FixInput &fix, std::vector<InnovationRecord> &out);
    // The median-window check runs once per fix, on arrival (not again on re-propagation).
    bool median_ok(const FixInput &fix);

private:
    const EstimatorConfig &cfg_;
    Vec3 lever_m_;                 // camera centre in the body frame
    std::deque<Vec3> recent_m_;    // recent fix positions for the median window
    int consecutive_rejected_ = 0;
    int64_t first_rejected_ns_ = 0;
};

}  // namespace rigsync
