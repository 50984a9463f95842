// INS aiding (iXblue Rovins FOG): heading, or the full attitude, when configured.
#pragma once

#include "aiding.hpp"

namespace rigsync {

// tuning section ins (events: INS)
struct InsAidConfig : AidingConfigOf<InsAidConfig> {
    bool heading_enabled = false;   // key heading
    bool attitude_enabled = false;  // key attitude
    double sigma_floor_deg = 0.05;
    double gate_chi2 = 16.27;
    bool enabled() const { return heading_enabled || attitude_enabled; }
};

void ins_apply(Ekf &ekf, const InsAidConfig &cfg, const InsInput &ins, std::vector<InnovationRecord> &out);

}  // namespace rigsync
