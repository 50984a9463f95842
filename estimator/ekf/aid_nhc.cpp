// Non-holonomic constraint for the trolley set-up: no sideways and no vertical velocity in the body frame.
#include "aid_zupt.hpp"
#include "ekf_config.hpp"
#include "yaml_read.hpp"

namespace rigsync {

void nhc_apply(Ekf &ekf, const NhcConfig &cfg, int64_t t_ns, std::vector<InnovationRecord> &out)
{
    // h = (C' v)_{y,z}; with C_true = (I + [phi]x) C: dh = C' dv + C' [v]x phi
    const Mat3 ct = ekf.x.q_site_from_body.toRotationMatrix().transpose();
    const Vec3 v_body = ct * ekf.x.v_m_s;
    const Mat3 h_att = ct * skew(ekf.x.v_m_s);
    Measurement m;
    m.init(2);
    m.residual(0) = -v_body.y();
    m.residual(1) = -v_body.z();
    m.r(0, 0) = m.r(1, 1) = cfg.sigma_m_s * cfg.sigma_m_s;
    m.gate_chi2 = cfg.gate_chi2;
    MeasJac &hv = m.jac(Block::vel);
    hv = ct.bottomRows<2>();
    MeasJac &ha = m.jac(Block::att);
    ha = h_att.bottomRows<2>();
    const UpdateResult r = ekf.update(m);
    out.push_back(innovation_record(t_ns, "nhc", m, r));
}

namespace {

class Nhc : public RateAid {
public:
    explicit Nhc(const NhcConfig &c) : c_(c) {}
    bool enabled() const override { return c_.enabled; }
    double rate_hz() const override { return c_.rate_hz; }
    void apply(Ekf &ekf, AidStep &step, std::vector<InnovationRecord> &out) override
    {
        nhc_apply(ekf, c_, step.t_ns, out);
    }

private:
    const NhcConfig &c_;
};

void parse(const YAML::Node &n, const YamlAt &at, AidingConfig &base)
{
    parse_velocity_constraint(n, at, static_cast<NhcConfig &>(base));
}

}  // namespace

extern const AidingSourceInfo aid_nhc = {
    "nhc", AidingKind::imu_rate, [] { return std::unique_ptr<AidingConfig>(new NhcConfig); }, parse,
    [](const EstimatorConfig &cfg, const EarthModel &) -> std::unique_ptr<AidSource> {
        return std::make_unique<Nhc>(cfg.aiding.get<NhcConfig>());
    }};

}  // namespace rigsync
