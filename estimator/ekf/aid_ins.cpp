// INS heading / attitude fusion: the INS body is taken as aligned with the IMU body (one rigid mount).
#include "aid_ins.hpp"

#include <algorithm>

#include "ekf_config.hpp"
#include "yaml_read.hpp"

namespace rigsync {

void ins_apply(Ekf &ekf, const InsAidConfig &cfg, const InsInput &ins, std::vector<InnovationRecord> &out)
{
    const double d = M_PI / 180.0;
    const double floor = cfg.sigma_floor_deg * d;
    const Quat q_ins = ins.q_site_from_body();
    if (cfg.attitude_enabled) {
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
        m.gate_chi2 = cfg.gate_chi2;
        const UpdateResult r = ekf.update(m);
        out.push_back(innovation_record(ins.t_ns, "ins_attitude", m, r));
        return;
    }
    if (cfg.heading_enabled) {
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
        m.gate_chi2 = cfg.gate_chi2 > 0 ? 10.83 * cfg.gate_chi2 / 16.27 : 0.0;  // 1 dof at 99.9 %
        const UpdateResult r = ekf.update(m);
        out.push_back(innovation_record(ins.t_ns, "ins_heading", m, r));
    }
}

namespace {

class InsAttitude : public InsAid {
public:
    explicit InsAttitude(const InsAidConfig &c) : c_(c) {}
    bool enabled() const override { return c_.enabled(); }
    void apply(Ekf &ekf, const InsInput &ins, std::vector<InnovationRecord> &out) override
    {
        ins_apply(ekf, c_, ins, out);
    }

private:
    const InsAidConfig &c_;
};

void parse(const YAML::Node &n, const YamlAt &at, AidingConfig &base)
{
    auto &c = static_cast<InsAidConfig &>(base);
    yaml_check_keys(n, at, {"heading", "attitude", "sigma_floor_deg", "gate_chi2"});
    yaml_opt(n, "heading", at, c.heading_enabled);
    yaml_opt(n, "attitude", at, c.attitude_enabled);
    yaml_opt(n, "sigma_floor_deg", at, c.sigma_floor_deg, 0.0, 180.0);
    yaml_opt(n, "gate_chi2", at, c.gate_chi2, 0.0, 1e6);
}

}  // namespace

extern const AidingSourceInfo aid_ins = {
    "ins", AidingKind::ins_event, [] { return std::unique_ptr<AidingConfig>(new InsAidConfig); }, parse,
    [](const EstimatorConfig &cfg, const EarthModel &) -> std::unique_ptr<AidSource> {
        return std::make_unique<InsAttitude>(cfg.aiding.get<InsAidConfig>());
    }};

}  // namespace rigsync
