// INS heading / attitude fusion: the INS body is taken as aligned with the IMU body (one rigid mount).
#include "aid_ins.hpp"

#include <algorithm>

namespace rigsync {

void ins_apply(Ekf &ekf, const EstimatorConfig &cfg, const InsInput &ins, std::vector<InnovationRecord> &out)
{
    const double d = M_PI / 180.0;
    const double floor = cfg.ins_sigma_floor_deg * d;
    const Quat q_ins = ins.q_site_from_body();
    if (cfg.ins_attitude_enabled) {
        Measurement m;
        m.init(3);
        m.residual = quat_log(q_ins * ekf.x.q_site_from_body.conjugate());
        m.jac(Block::att) = Mat3::Identity();
        // roll/pitch sigmas are about body axes, heading about up: a diagonal in the site frame is close enough
        const double sr = std::max(ins.roll_sigma_deg * d, floor), sp = std::max(ins.pitch_sigma_deg * d, floor);
        const double sh = std::max(ins.heading_sigma_deg * d, floor);
        m.r(0, 0) = sr * sr;
        m.r(1, 1) = sp * sp;
        m.r(2, 2) = sh * sh;
        m.gate_chi2 = cfg.ins_gate_chi2;
        const UpdateResult r = ekf.update(m);
        out.push_back(innovation_record(ins.t_ns, "ins_attitude", m, r));
        return;
    }
    if (cfg.ins_heading_enabled) {
        Measurement m;
        m.init(1);
        const Mat3 c = ekf.x.q_site_from_body.toRotationMatrix();
        m.residual(0) = wrap_pi(yaw_of(q_ins) - yaw_of(ekf.x.q_site_from_body));
        // d yaw / d phi for C_true = (I + [phi]x) C, yaw = atan2(C10, C00)
        const double den = c(0, 0) * c(0, 0) + c(1, 0) * c(1, 0);
        MeasJac &h = m.jac(Block::att);
        if (den > 1e-9) {
            h(0, 0) = -c(0, 0) * c(2, 0) / den;
            h(0, 1) = -c(1, 0) * c(2, 0) / den;
        }
        h(0, 2) = 1.0;
        const double sh = std::max(ins.heading_sigma_deg * d, floor);
        m.r(0, 0) = sh * sh;
        m.gate_chi2 = cfg.ins_gate_chi2 > 0 ? 10.83 * cfg.ins_gate_chi2 / 16.27 : 0.0;  // 1 dof at 99.9 %
        const UpdateResult r = ekf.update(m);
        out.push_back(innovation_record(ins.t_ns, "ins_heading", m, r));
    }
}

}  // namespace rigsync
