// INS aiding (iXblue Rovins FOG): heading, or the full attitude, when configured.
#pragma once

#include "aiding.hpp"
#include "ekf_config.hpp"

namespace rigsync {

void ins_apply(Ekf &ekf, const EstimatorConfig &cfg, const InsInput &ins, std::vector<InnovationRecord> &out);

}  // namespace rigsync
