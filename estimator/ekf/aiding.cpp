// Shared pieces of the aiding sources: the innovation record, the INS attitude convention, the registry and the configs.
#include "aiding.hpp"

namespace rigsync {

#define RIGSYNC_AIDING_SOURCE(name) extern const AidingSourceInfo name;
#include "aiding_sources.def"
#undef RIGSYNC_AIDING_SOURCE

const std::vector<const AidingSourceInfo *> &aiding_sources()
{
    static const std::vector<const AidingSourceInfo *> all = {
#define RIGSYNC_AIDING_SOURCE(name) &name,
#include "aiding_sources.def"
#undef RIGSYNC_AIDING_SOURCE
    };
    return all;
}

AidingConfigs::AidingConfigs()
{
    for (const AidingSourceInfo *s : aiding_sources())
        v_.push_back(s->defaults());
}

AidingConfigs::AidingConfigs(const AidingConfigs &o)
{
    for (const auto &c : o.v_)
        v_.push_back(c->clone());
}

AidingConfigs &AidingConfigs::operator=(const AidingConfigs &o)
{
    if (this != &o) {
        AidingConfigs copy(o);
        v_.swap(copy.v_);
    }
    return *this;
}

InnovationRecord innovation_record(int64_t t_ns, const char *source, const Measurement &m, const UpdateResult &r)
{
    InnovationRecord rec;
    rec.t_ns = t_ns;
    rec.source = source;
    rec.dim = m.dim;
    for (int i = 0; i < m.dim; i++) {
        rec.innovation[i] = m.residual(i);
        rec.variance[i] = r.s_diag.size() > i ? r.s_diag(i) : 0.0;
    }
    rec.test_ratio = r.test_ratio;
    rec.nis = r.nis;
    rec.log_det_s = r.log_det_s;
    rec.accepted = r.accepted;
    rec.reason = r.accepted ? "" : (r.numeric_failure ? "numeric" : "gate");
    return rec;
}

Quat InsInput::q_site_from_body() const
{
    // iXblue: heading clockwise from north, roll positive port up, pitch positive bow down;
    // with a forward-left-up body in the ENU site frame: C = Rz(90deg - heading) Ry(pitch) Rx(roll)
    const double d = M_PI / 180.0;
    return quat_from_ypr(wrap_pi((90.0 - heading_deg) * d), pitch_deg * d, roll_deg * d);
}

}  // namespace rigsync
