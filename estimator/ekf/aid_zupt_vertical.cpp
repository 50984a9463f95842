// Vertical ZUPT: the hand-held rig's vertical velocity is zero on average (the study's height stabiliser).
#include "aid_zupt.hpp"
#include "ekf_config.hpp"
#include "yaml_read.hpp"

namespace rigsync {

void zupt_vertical_apply(Ekf &ekf, const ZuptVerticalConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out)
{
    Measurement m;
    m.init(1);
    m.residual(0) = 0.0 - ekf.x.v_m_s.z();
    m.r(0, 0) = cfg.sigma_m_s * cfg.sigma_m_s;
    m.gate_chi2 = cfg.gate_chi2;
    MeasJac &h = m.jac(Block::vel);
    h(0, 2) = 1.0;
    const UpdateResult r = ekf.update(m);
    out.push_back(innovation_record(t_ns, "zupt_vertical", m, r));
}

void parse_velocity_constraint(const YAML::Node &n, const YamlAt &at, VelocityConstraintTuning &c)
{
    yaml_check_keys(n, at, {"enabled", "sigma_m_s", "rate_hz", "gate_chi2"});
    yaml_opt(n, "enabled", at, c.enabled);
    yaml_opt(n, "sigma_m_s", at, c.sigma_m_s, 1e-5, 100.0);
    yaml_opt(n, "rate_hz", at, c.rate_hz, 0.01, 100000.0);
    yaml_opt(n, "gate_chi2", at, c.gate_chi2, 0.0, 1e6);
}

namespace {

class ZuptVertical : public RateAid {
public:
    explicit ZuptVertical(const ZuptVerticalConfig &c) : c_(c) {}
    bool enabled() const override { return c_.enabled; }
    double rate_hz() const override { return c_.rate_hz; }
    void apply(Ekf &ekf, AidStep &step, std::vector<InnovationRecord> &out) override
    {
        if (step.velocity_held)
            return;  // a full ZUPT at this instant already holds the velocity
        zupt_vertical_apply(ekf, c_, step.t_ns, out);
    }

private:
    const ZuptVerticalConfig &c_;
};

void parse(const YAML::Node &n, const YamlAt &at, AidingConfig &base)
{
    parse_velocity_constraint(n, at, static_cast<ZuptVerticalConfig &>(base));
}

}  // namespace

extern const AidingSourceInfo aid_zupt_vertical = {
    "zupt_vertical", AidingKind::imu_rate, [] { return std::unique_ptr<AidingConfig>(new ZuptVerticalConfig); }, parse,
    [](const EstimatorConfig &cfg, const EarthModel &) -> std::unique_ptr<AidSource> {
        return std::make_unique<ZuptVertical>(cfg.aiding.get<ZuptVerticalConfig>());
    }};

}  // namespace rigsync
