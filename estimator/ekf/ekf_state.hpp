// EKF state: named 3-wide error-state blocks, their layout, the nominal state and quaternion helpers.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <cstdint>

namespace rigsync {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Quat = Eigen::Quaterniond;

// Error-state blocks. Every block is 3 wide; fusion code names blocks, never indices.
enum class Block : int {
    pos = 0,        // position error, site frame (ENU), m
    vel,            // velocity error, site frame, m/s
    att,            // attitude error phi, site frame small angles: C_true = (I + [phi]x) C_est
    accel_bias,     // accelerometer bias error, body frame, m/s^2
    gyro_bias,      // gyro bias error, body frame, rad/s
    accel_scale,    // accelerometer scale-factor error, body axes, unitless (option)
    gyro_scale,     // gyro scale-factor error, body axes, unitless (option)
    cam_misalign,   // camera-IMU misalignment, body frame small angles, rad (option)
    count
};
constexpr int kBlockCount = (int)Block::count;
const char *block_name(Block b);

// Which blocks are in the filter and where; inactive blocks have offset -1.
struct StateLayout {
    std::array<int, kBlockCount> offset{};
    int dim = 0;
    static StateLayout make(bool accel_scale, bool gyro_scale, bool cam_misalign);
    bool has(Block b) const { return offset[(int)b] >= 0; }
    int at(Block b) const { return offset[(int)b]; }
};

// Nominal (total) state.
struct NominalState {
    Vec3 p_m = Vec3::Zero();               // IMU origin, site frame (ENU), m
    Vec3 v_m_s = Vec3::Zero();             // site frame, m/s
    Quat q_site_from_body = Quat::Identity();
    Vec3 accel_bias_m_s2 = Vec3::Zero();   // body frame
    Vec3 gyro_bias_rad_s = Vec3::Zero();   // body frame
    Vec3 accel_scale = Vec3::Zero();       // measured = (1 + s) * true + bias
    Vec3 gyro_scale = Vec3::Zero();
    Quat q_body_from_camfix = Quat::Identity();  // misalignment of the camera attitude fix w.r.t. the body
    // A mode, not an estimate: an accepted full ZUPT found the platform still, so the position is not integrated
    // (the velocity estimate's small errors are not motion) until the detector sees motion again (aid_zupt_full.cpp)
    bool position_held = false;
    // The full ZUPT's still spell (modes kept with the state, so that a re-propagation after a late fix repeats
    // them): its start (-1: none), the fixes' NIS over it (exponentially weighted, with its degrees of freedom), and
    // until when the fixes' veto stands (they moved while the IMU looked still: a glide, a creep)
    int64_t still_since_ns = -1;
    double still_fix_nis = 0.0, still_fix_dof = 0.0;
    int64_t zupt_veto_until_ns = INT64_MIN;
    bool velocity_reset = false;  // a reset (fixes gated in a row) or a veto made the velocity unknown
};

// One IMU interval, as the DMU-11 reports it: increments over (t_ns - dt_s, t_ns].
struct ImuInterval {
    int64_t t_ns = 0;          // end of the interval (the sample instant)
    double dt_s = 0.0;
    Vec3 dtheta_rad = Vec3::Zero();
    Vec3 dvel_m_s = Vec3::Zero();
};

inline Mat3 skew(const Vec3 &v)
{
    Mat3 m;
    m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return m;
}

// Rotation vector -> quaternion (exact, safe near zero). Small angles (every IMU increment) by the series of
// cos(a/2) and sin(a/2)/a, whose first omitted terms are below 1e-20 there: double precision without sincos.
inline Quat quat_exp(double x, double y, double z)
{
    const double a2 = x * x + y * y + z * z;
    if (a2 < 4e-4) {  // a < 0.02 rad: (a/2)^8 / 8! < 3e-21
        const double h2 = 0.25 * a2;
        const double w = 1.0 - h2 * (1.0 / 2 - h2 * (1.0 / 24 - h2 * (1.0 / 720 - h2 * (1.0 / 40320))));
        const double s = 0.5 * (1.0 - h2 * (1.0 / 6 - h2 * (1.0 / 120 - h2 * (1.0 / 5040))));
        return Quat(w, s * x, s * y, s * z);
    }
    const double a = std::sqrt(a2);
    const double s = std::sin(0.5 * a) / a;
    return Quat(std::cos(0.5 * a), s * x, s * y, s * z);
}
// (the components read one by one: a 3-vector just written by scalar stores is not reloaded as a pair)
inline Quat quat_exp(const Vec3 &rv) { return quat_exp(rv.x(), rv.y(), rv.z()); }

// Quaternion -> rotation vector, taking the sign with w >= 0 (shortest rotation).
inline Vec3 quat_log(const Quat &q_in)
{
    Quat q = q_in.w() < 0 ? Quat(-q_in.w(), -q_in.x(), -q_in.y(), -q_in.z()) : q_in;
    const Vec3 u(q.x(), q.y(), q.z());
    const double s = u.norm();
    if (s < 1e-12)
        return 2.0 * u;
    return 2.0 * std::atan2(s, q.w()) / s * u;
}

// Heading of the body x axis, rad, counter-clockwise from east (ENU yaw).
inline double yaw_of(const Quat &q)
{
    const Mat3 c = q.toRotationMatrix();
    return std::atan2(c(1, 0), c(0, 0));
}

// C = Rz(yaw) * Ry(pitch) * Rx(roll), body FLU in site ENU.
inline Quat quat_from_ypr(double yaw_rad, double pitch_rad, double roll_rad)
{
    return Quat(Eigen::AngleAxisd(yaw_rad, Vec3::UnitZ()) * Eigen::AngleAxisd(pitch_rad, Vec3::UnitY()) *
                Eigen::AngleAxisd(roll_rad, Vec3::UnitX()));
}

inline double wrap_pi(double a)
{
    while (a > M_PI)
        a -= 2 * M_PI;
    while (a < -M_PI)
        a += 2 * M_PI;
    return a;
}

}  // namespace rigsync
