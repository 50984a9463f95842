// The filter's model: strapdown mechanisation, error-state transition F and process noise Q, by named block.
#pragma once

#include <Eigen/Core>

#include "earth.hpp"
#include "ekf_state.hpp"

namespace rigsync {

// The model over one IMU interval of length dt, in the notation of ekf_state.hpp. C = C_site_from_body at the start
// of the interval, w = the Earth's rate in the site frame, g = normal gravity there, [a]x = skew(a):
//
//   corrected increments  dth = (dth_imu - b_g dt) / (1 + s_g),   dv = (dv_imu - b_a dt) / (1 + s_a)
//   rotation in the step  dv += dth x dv / 2
//   specific force, site  dv_site = C dv - dt/2 w x (C dv)         (the site frame turns too: half of it)
//   velocity              v' = v + dv_site + (g - 2 w x v) dt       (Coriolis with the old velocity)
//   position              p' = p + (v + v') dt / 2
//   attitude              q' = exp(-w dt) q exp(dth), normalised
//
// The error state (pos, vel, att, accel_bias, gyro_bias, options accel_scale, gyro_scale, cam_misalign) moves as
// dx' = F dx + n, n ~ N(0, Q), with F the identity except
//
//   F[pos, vel]         = I dt
//   F[vel, vel]         = I - 2 dt [w]x           F[att, att]        = I - dt [w]x
//   F[vel, att]         = -[dv_site]x
//   F[vel, accel_bias]  = -C dt                   F[att, gyro_bias]  = -C dt
//   F[vel, accel_scale] = -C diag(dv)             F[att, gyro_scale] = -C diag(dth)
//   F[vel, gyro_bias]   = C [dv0]x dt / 2         F[vel, gyro_scale] = C [dv0]x diag(dth) / 2
//   F[accel_bias, accel_bias] = exp(-dt / tau_a) I,   F[gyro_bias, gyro_bias] = exp(-dt / tau_g) I
//
// (dv0: the corrected velocity increment before the rotation term; the last two are the gyro errors' share in
// dth x dv / 2.) Left out on purpose, as products of two small increments: the position's half interval of velocity
// change (F[pos, att], F[pos, accel_bias], ...: ProcessNoise::pos_rw_m_sqrt_s stands for them) and the rotation
// within the interval in the accelerometer blocks; test_ekf_model checks F against differences of the strapdown
// within exactly these omissions.
//
// Q is block-diagonal, a variance times I per block: the random walks grow with dt (pos, vel, att, scales,
// misalignment), the first-order Gauss-Markov biases by sigma^2 (1 - f^2), f their decay over dt.
//
// The SIMD kernels (cov_kernels.hpp) rely on this shape: F[vel, vel] and F[att, att] are I plus a skew matrix,
// F[vel, att] is skew. test_ekf_model compares them with propagate_covariance_reference.

// Process noise and bias models, SI units (see the tuning file).
struct ProcessNoise {
    double arw_rad_sqrt_s = 0.0;          // angle random walk
    double vrw_m_s_sqrt_s = 0.0;          // velocity random walk
    double gyro_bias_sigma_rad_s = 0.0;   // bias instability (Gauss-Markov steady-state sigma)
    double gyro_bias_tau_s = 300.0;
    double accel_bias_sigma_m_s2 = 0.0;
    double accel_bias_tau_s = 300.0;
    double scale_rw_per_sqrt_s = 1e-7;    // scale factors drift as a slow random walk
    double misalign_rw_rad_sqrt_s = 1e-7;
    double pos_rw_m_sqrt_s = 0.0;         // extra position noise (unmodelled second-order terms)
    double pos_hold_rw_m_sqrt_s = 0.0;    // the position's noise while held (NominalState::position_held)
};

// What depends on the interval length alone (nearly every interval has the nominal one: the filter keeps a few).
struct IntervalTerms {
    double dt_s = -1.0;
    Quat q_earth_turn = Quat::Identity();  // exp(-w dt): the site frame's turn over the interval
    Mat3 F_vel_vel = Mat3::Identity();
    Mat3 F_att_att = Mat3::Identity();
    double F_accel_bias = 1.0;             // decay of the bias blocks (times I)
    double F_gyro_bias = 1.0;
    // Q's blocks, each a variance times I
    double Q_pos_m2 = 0.0, Q_vel_m2_s2 = 0.0, Q_att_rad2 = 0.0;
    double Q_pos_held_m2 = 0.0;  // Q_pos while the position is held
    double Q_accel_bias_m2_s4 = 0.0, Q_gyro_bias_rad2_s2 = 0.0;
    double Q_scale = 0.0, Q_cam_misalign_rad2 = 0.0;
};
IntervalTerms interval_terms(const EarthModel &earth, const ProcessNoise &noise, double dt_s);

// F of one interval: its blocks other than the identity, named F[row block, column block] -> row_column.
struct Transition {
    double dt_s = 0.0;  // F[pos, vel] = I dt
    Mat3 vel_vel, vel_att, vel_accel_bias, vel_accel_scale, vel_gyro_bias, vel_gyro_scale;
    Mat3 att_att, att_gyro_bias, att_gyro_scale;
    double accel_bias = 1.0;  // F[accel_bias, accel_bias] = accel_bias I
    double gyro_bias = 1.0;   // F[gyro_bias, gyro_bias] = gyro_bias I
};

// Moves the nominal state over one IMU interval (terms: interval_terms(earth, noise, imu.dt_s)) and returns the
// interval's F, linearised about the state at its start. x.position_held: the position stays, F[pos, vel] = 0.
Transition strapdown(NominalState &x, const ImuInterval &imu, const EarthModel &earth, const IntervalTerms &terms);

// F and Q as dense matrices for a layout (f, q: dim x dim).
void transition_matrix(const StateLayout &layout, const Transition &F, Eigen::Ref<Eigen::MatrixXd> f);
// position_held: the position's block is Q_pos_held_m2 (NominalState::position_held).
void process_noise_matrix(const StateLayout &layout, const IntervalTerms &terms, Eigen::Ref<Eigen::MatrixXd> q,
                          bool position_held = false);
// Q's diagonal (q_diag: dim entries).
void process_noise_diagonal(const StateLayout &layout, const IntervalTerms &terms, double *q_diag,
                            bool position_held = false);

// The error's reset at an injection (an error-state filter's third step, after the update): the update estimates
// the error dx and moves the nominal state by it, and what is left of the error is then measured about the new
// nominal. Additive blocks keep their meaning; the rotations do not. With C_true = exp(phi) C and C <- exp(d) C, the
// error left over is exp(phi+) = exp(d + e) exp(-d) = exp(J_l(d) e) to first order in the estimation error e, so
// P <- G P G' with G = J_l(d) on the attitude block; with the misalignment's right error, q_true = q exp(m) and
// q <- q exp(d), G = J_l(-d). Without it a 15 degree heading correction (a heading hypothesis settling) left the
// tilt's correlation with the accelerometer bias expressed about the old heading: on the independent family the
// tilt's NEES was 1.5 to 1.8 per degree of freedom with matched tuning, 1.0 to 1.3 with the reset.
// J_l(a) = I + (1 - cos t) / t^2 [a]x + (t - sin t) / t^3 [a]x^2, t = |a| (the SO(3) left Jacobian).
Mat3 so3_left_jacobian(const Vec3 &a);

// The reference covariance propagation, P = F P F' + Q in dense products, made exactly symmetric.
void propagate_covariance_reference(const StateLayout &layout, const Transition &F, const IntervalTerms &terms,
                                    Eigen::Ref<Eigen::MatrixXd> p, bool position_held = false);

}  // namespace rigsync
