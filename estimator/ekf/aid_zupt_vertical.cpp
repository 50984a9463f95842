// Vertical ZUPT: the hand-held rig's vertical velocity is zero on average (the study's height stabiliser).
#include "aid_zupt.hpp"

namespace rigsync {

void zupt_vertical_apply(Ekf &ekf, const EstimatorConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out)
{
    Measurement m;
    m.init(1);
    m.residual(0) = 0.0 - ekf.x.v_m_s.z();
    m.r(0, 0) = cfg.zupt_vertical_sigma_m_s * cfg.zupt_vertical_sigma_m_s;
    m.gate_chi2 = cfg.zupt_vertical_gate_chi2;
    MeasJac &h = m.jac(Block::vel);
    h(0, 2) = 1.0;
    const UpdateResult r = ekf.update(m);
    out.push_back(innovation_record(t_ns, "zupt_vertical", m, r));
}

}  // namespace rigsync
