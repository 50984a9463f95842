// The filter's model as maths: strapdown, F and Q by named block, and the dense reference propagation.
#include "ekf_model.hpp"

#include <cmath>

namespace rigsync {

IntervalTerms interval_terms(const EarthModel &earth, const ProcessNoise &n, double dt)
{
    const Vec3 &w = earth.omega_ie_site_rad_s;
    IntervalTerms t;
    t.dt_s = dt;
    t.q_earth_turn = quat_exp(-w * dt);
    t.F_vel_vel = Mat3::Identity() - 2.0 * dt * skew(w);
    t.F_att_att = Mat3::Identity() - dt * skew(w);
    t.F_accel_bias = std::exp(-dt / n.accel_bias_tau_s);
    t.F_gyro_bias = std::exp(-dt / n.gyro_bias_tau_s);
    t.Q_pos_m2 = n.pos_rw_m_sqrt_s * n.pos_rw_m_sqrt_s * dt;
    t.Q_pos_held_m2 = n.pos_hold_rw_m_sqrt_s * n.pos_hold_rw_m_sqrt_s * dt;
    t.Q_vel_m2_s2 = n.vrw_m_s_sqrt_s * n.vrw_m_s_sqrt_s * dt;
    t.Q_att_rad2 = n.arw_rad_sqrt_s * n.arw_rad_sqrt_s * dt;
    t.Q_accel_bias_m2_s4 = n.accel_bias_sigma_m_s2 * n.accel_bias_sigma_m_s2 * (1.0 - t.F_accel_bias * t.F_accel_bias);
    t.Q_gyro_bias_rad2_s2 = n.gyro_bias_sigma_rad_s * n.gyro_bias_sigma_rad_s * (1.0 - t.F_gyro_bias * t.F_gyro_bias);
    t.Q_scale = n.scale_rw_per_sqrt_s * n.scale_rw_per_sqrt_s * dt;
    t.Q_cam_misalign_rad2 = n.misalign_rw_rad_sqrt_s * n.misalign_rw_rad_sqrt_s * dt;
    return t;
}

Transition strapdown(NominalState &x, const ImuInterval &imu, const EarthModel &earth, const IntervalTerms &terms)
{
    const double dt = imu.dt_s;
    const Vec3 &w = earth.omega_ie_site_rad_s;
    const Vec3 &g = earth.g_site_m_s2;
    const Mat3 C = x.q_site_from_body.toRotationMatrix();

    // corrected increments: measured = (1 + s) * true + bias * dt
    const Vec3 dth = (imu.dtheta_rad - x.gyro_bias_rad_s * dt).cwiseQuotient(Vec3::Ones() + x.gyro_scale);
    const Vec3 dv0 = (imu.dvel_m_s - x.accel_bias_m_s2 * dt).cwiseQuotient(Vec3::Ones() + x.accel_scale);
    const Vec3 dv = dv0 + 0.5 * dth.cross(dv0);
    const Vec3 c_dv = C * dv;
    const Vec3 dv_site = c_dv - 0.5 * dt * w.cross(c_dv);

    const Vec3 v_old = x.v_m_s;
    x.v_m_s = v_old + dv_site + (g - 2.0 * w.cross(v_old)) * dt;
    if (!x.position_held)
        x.p_m += 0.5 * (v_old + x.v_m_s) * dt;
    x.q_site_from_body = (terms.q_earth_turn * x.q_site_from_body * quat_exp(dth)).normalized();

    Transition F;
    F.dt_s = x.position_held ? 0.0 : dt;  // held: the position does not follow the velocity
    F.vel_vel = terms.F_vel_vel;
    F.vel_att = -skew(dv_site);
    F.vel_accel_bias = -dt * C;
    F.vel_accel_scale = -C * dv.asDiagonal();
    const Mat3 c_dv0x = C * skew(dv0);  // the gyro errors' share in dth x dv / 2
    F.vel_gyro_bias = (0.5 * dt) * c_dv0x;
    F.vel_gyro_scale = 0.5 * c_dv0x * dth.asDiagonal();
    F.att_att = terms.F_att_att;
    F.att_gyro_bias = -dt * C;
    F.att_gyro_scale = -C * dth.asDiagonal();
    F.accel_bias = terms.F_accel_bias;
    F.gyro_bias = terms.F_gyro_bias;
    return F;
}

void transition_matrix(const StateLayout &L, const Transition &F, Eigen::Ref<Eigen::MatrixXd> f)
{
    f.setIdentity();
    auto blk = [&](Block r, Block c) { return f.block<3, 3>(L.at(r), L.at(c)); };
    blk(Block::pos, Block::vel) = Mat3::Identity() * F.dt_s;
    blk(Block::vel, Block::vel) = F.vel_vel;
    blk(Block::vel, Block::att) = F.vel_att;
    blk(Block::vel, Block::accel_bias) = F.vel_accel_bias;
    blk(Block::vel, Block::gyro_bias) = F.vel_gyro_bias;
    blk(Block::att, Block::att) = F.att_att;
    blk(Block::att, Block::gyro_bias) = F.att_gyro_bias;
    blk(Block::accel_bias, Block::accel_bias) = Mat3::Identity() * F.accel_bias;
    blk(Block::gyro_bias, Block::gyro_bias) = Mat3::Identity() * F.gyro_bias;
    if (L.has(Block::accel_scale))
        blk(Block::vel, Block::accel_scale) = F.vel_accel_scale;
    if (L.has(Block::gyro_scale)) {
        blk(Block::att, Block::gyro_scale) = F.att_gyro_scale;
        blk(Block::vel, Block::gyro_scale) = F.vel_gyro_scale;
    }
}

void process_noise_diagonal(const StateLayout &L, const IntervalTerms &t, double *q_diag, bool position_held)
{
    auto set = [&](Block b, double variance) {
        if (L.has(b))
            for (int i = 0; i < 3; i++)
                q_diag[L.at(b) + i] = variance;
    };
    set(Block::pos, position_held ? t.Q_pos_held_m2 : t.Q_pos_m2);
    set(Block::vel, t.Q_vel_m2_s2);
    set(Block::att, t.Q_att_rad2);
    set(Block::accel_bias, t.Q_accel_bias_m2_s4);
    set(Block::gyro_bias, t.Q_gyro_bias_rad2_s2);
    set(Block::accel_scale, t.Q_scale);
    set(Block::gyro_scale, t.Q_scale);
    set(Block::cam_misalign, t.Q_cam_misalign_rad2);
}

void process_noise_matrix(const StateLayout &L, const IntervalTerms &t, Eigen::Ref<Eigen::MatrixXd> q,
                          bool position_held)
{
    Eigen::VectorXd d(L.dim);
    process_noise_diagonal(L, t, d.data(), position_held);
    q = d.asDiagonal();
}

Mat3 so3_left_jacobian(const Vec3 &a)
{
    const double t2 = a.squaredNorm();
    double c1, c2;    // (1 - cos t) / t^2, (t - sin t) / t^3
    if (t2 < 1e-6) {  // the series (nearly every update): the first omitted terms are below 1e-22
        c1 = 0.5 - t2 * (1.0 / 24 - t2 * (1.0 / 720));
        c2 = 1.0 / 6 - t2 * (1.0 / 120 - t2 * (1.0 / 5040));
    } else {
        const double t = std::sqrt(t2);
        c1 = (1.0 - std::cos(t)) / t2;
        c2 = (t - std::sin(t)) / (t2 * t);
    }
    const Mat3 k = skew(a);
    return Mat3::Identity() + c1 * k + c2 * (k * k);
}

void propagate_covariance_reference(const StateLayout &L, const Transition &F, const IntervalTerms &t,
                                    Eigen::Ref<Eigen::MatrixXd> p, bool position_held)
{
    Eigen::MatrixXd f(L.dim, L.dim), q(L.dim, L.dim);
    transition_matrix(L, F, f);
    process_noise_matrix(L, t, q, position_held);
    const Eigen::MatrixXd fpf = f * p * f.transpose() + q;
    p = 0.5 * (fpf + fpf.transpose());
}

}  // namespace rigsync
