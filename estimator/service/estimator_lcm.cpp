// LCM <-> estimator conversions: field by field, units as the type files state them.
#include "estimator_lcm.hpp"

#include <cmath>
#include <cstring>

namespace rigsync {

// A 3-vector stored the way Eigen's SSE code reads it back (a pair, then one): reading a pair across two fresh
// scalar stores would stall on store forwarding. Its inputs are read one by one for the same reason.
static void put_vec3(Vec3 &v, double x, double y, double z)
{
    typedef double Pair __attribute__((vector_size(16)));
    const Pair xy = {x, y};
    std::memcpy(v.data(), &xy, sizeof xy);
    v[2] = z;
}

ImuInput imu_from_lcm(const imu_t &m, double rate_hz)
{
    ImuInput in;
    in.t_ns = m.header.t_ns;
    const double *th = m.dtheta_rad, *dv = m.dvel_m_s;
    if (th[0] == 0.0 && th[1] == 0.0 && th[2] == 0.0 && dv[0] == 0.0 && dv[1] == 0.0 && dv[2] == 0.0) {
        // a source that filled only the rates: integrate them over one nominal interval
        const double dt = 1.0 / rate_hz;
        put_vec3(in.dtheta_rad, m.gyro_rad_s[0] * dt, m.gyro_rad_s[1] * dt, m.gyro_rad_s[2] * dt);
        put_vec3(in.dvel_m_s, m.accel_m_s2[0] * dt, m.accel_m_s2[1] * dt, m.accel_m_s2[2] * dt);
        return in;
    }
    put_vec3(in.dtheta_rad, th[0], th[1], th[2]);
    put_vec3(in.dvel_m_s, dv[0], dv[1], dv[2]);
    return in;
}

static Mat3 mat3_rowmajor(const double *v)
{
    Mat3 c;
    c << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
    return c;
}

static void mat3_store(const Mat3 &c, double *v)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            v[3 * i + j] = c(i, j);
}

FixInput fix_from_lcm(const camera_fix_t &m)
{
    FixInput f;
    f.t_ns = m.header.t_ns;
    f.p_body_m = Vec3(m.p_body_m[0], m.p_body_m[1], m.p_body_m[2]);
    f.cov_p_m2 = mat3_rowmajor(m.cov_p_m2);
    f.has_attitude = m.has_attitude == 1;
    if (f.has_attitude) {
        Quat q(m.q_site_from_body[0], m.q_site_from_body[1], m.q_site_from_body[2], m.q_site_from_body[3]);
        const double nq = q.norm();
        if (std::isfinite(nq) && std::fabs(nq - 1.0) < 0.1) {
            f.q_site_from_body = q.normalized();
            f.cov_att_rad2 = mat3_rowmajor(m.cov_att_rad2);
            if (!f.cov_att_rad2.allFinite())
                f.cov_att_rad2.setZero();
        } else {
            f.has_attitude = false;  // not a rotation: use the position only
        }
    }
    return f;
}

InsInput ins_from_lcm(const ins_t &m)
{
    InsInput i;
    i.t_ns = m.header.t_ns;
    i.heading_deg = m.heading_deg;
    i.roll_deg = m.roll_deg;
    i.pitch_deg = m.pitch_deg;
    i.heading_sigma_deg = m.heading_sigma_deg;
    i.roll_sigma_deg = m.roll_sigma_deg;
    i.pitch_sigma_deg = m.pitch_sigma_deg;
    i.valid = m.navigation && !m.failure && std::isfinite(m.heading_deg) && std::isfinite(m.roll_deg) &&
              std::isfinite(m.pitch_deg);
    return i;
}

pose_t pose_to_lcm(const PoseRecord &p, const header_t &src, int64_t seq)
{
    pose_t o;
    o.header = src;
    o.header.t_ns = p.t_ns;
    o.header.seq = seq;
    for (int i = 0; i < 3; i++) {
        o.p_m[i] = p.x.p_m(i);
        o.v_m_s[i] = p.x.v_m_s(i);
        o.accel_bias_m_s2[i] = p.x.accel_bias_m_s2(i);
        o.gyro_bias_rad_s[i] = p.x.gyro_bias_rad_s(i);
    }
    Quat q = p.x.q_site_from_body;
    if (q.w() < 0)
        q.coeffs() = -q.coeffs();  // sign-continuous output: w >= 0
    o.q_site_from_body[0] = q.w();
    o.q_site_from_body[1] = q.x();
    o.q_site_from_body[2] = q.y();
    o.q_site_from_body[3] = q.z();
    mat3_store(p.cov_p_m2, o.cov_p_m2);
    mat3_store(p.cov_v_m2_s2, o.cov_v_m2_s2);
    mat3_store(p.cov_att_rad2, o.cov_att_rad2);
    o.aiding = (int8_t)p.aiding;
    o.reliable = p.reliable;
    o.since_fix_s = p.since_fix_s;
    o.horiz_err_2sigma_m = p.horiz_err_2sigma_m;
    return o;
}

void innovation_to_lcm(const InnovationRecord &r, int64_t seq, int8_t sync, innovation_t &o)
{
    o.header.t_ns = r.t_ns;
    o.header.t_host_ns = 0;
    o.header.t_dev = 0;
    o.header.seq = seq;
    o.header.sync = sync;
    o.header.t_sigma_ns = 0;
    o.source = r.source;
    o.dim = r.dim;
    o.innovation.assign(r.innovation, r.innovation + r.dim);
    o.variance.assign(r.variance, r.variance + r.dim);
    o.test_ratio = r.test_ratio;
    o.accepted = r.accepted;
    o.reason = r.reason;
}

innovation_t innovation_to_lcm(const InnovationRecord &r, int64_t seq, int8_t sync)
{
    innovation_t o;
    innovation_to_lcm(r, seq, sync, o);
    return o;
}

}  // namespace rigsync
