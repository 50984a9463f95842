// Estimator tuning: sensor noise figures, state options, aiding switches and gates (from the tuning YAML file).
#pragma once

#include <string>

#include "ekf.hpp"

namespace rigsync {

struct EstimatorConfig {
    // imu: noise figures of the DMU-11 class (filter assumptions, see README)
    double imu_rate_hz = 200.0;
    double arw_deg_sqrt_h = 0.4;
    double vrw_m_s_sqrt_h = 0.05;
    double gyro_bias_instability_deg_h = 10.0;
    double gyro_bias_tau_s = 300.0;
    double accel_bias_instability_mg = 0.05;
    double accel_bias_tau_s = 300.0;
    double gyro_bias_turn_on_deg_h = 200.0;   // initial 1-sigma of the gyro bias
    double accel_bias_turn_on_mg = 3.0;       // initial 1-sigma of the accelerometer bias
    double scale_turn_on_ppm = 500.0;         // initial 1-sigma of the scale factors (when estimated)
    double pos_rw_m_sqrt_s = 0.001;

    // state options
    bool estimate_accel_scale = false;
    bool estimate_gyro_scale = false;
    bool estimate_cam_misalign = false;
    double cam_misalign_sigma_deg = 1.0;

    // start
    double still_window_s = 2.0;              // accelerometer levelling (and gyro bias) window
    double still_accel_std_m_s2 = 0.05;       // the window counts as still below these
    double still_gyro_std_rad_s = 0.01;
    bool gyro_bias_from_still = true;
    double init_vel_sigma_m_s = 0.5;          // when not still at the first fix
    double init_tilt_sigma_deg = 2.0;
    double init_heading_sigma_deg = 3.0;      // heading from the INS, or a fix without attitude covariance
    double init_heading_sigma_unknown_deg = 30.0;

    // camera fix
    bool camera_enabled = true;
    bool camera_use_attitude = false;         // full pose when the fix has one
    bool camera_lever_arm = true;             // model the camera position with the rig's lever arm
    double camera_pos_sigma_floor_m = 0.003;
    double camera_att_sigma_deg = 1.0;        // when the fix carries no attitude covariance
    double camera_gate_chi2 = 16.27;          // 3 dof, 99.9 %
    double camera_att_gate_chi2 = 16.27;
    int camera_median_window = 0;             // the study's median filter on fix positions (0: off)
    double camera_median_max_dev_m = 0.5;
    int camera_reset_after_rejections = 8;    // consecutive rejected fixes that force a reset to the fix
    double camera_reset_min_s = 1.5;          // ... spanning at least this long
    double max_fix_latency_s = 0.5;           // history kept for late fixes

    // vertical ZUPT
    bool zupt_vertical_enabled = true;
    double zupt_vertical_sigma_m_s = 0.25;
    double zupt_vertical_rate_hz = 10.0;
    double zupt_vertical_gate_chi2 = 0.0;     // 0: never gated (a pseudo-measurement)

    // full ZUPT with a GLRT stationary detector
    bool zupt_full_enabled = true;
    int glrt_window = 20;                     // IMU samples
    double glrt_threshold = 50.0;             // T per sample ~ 6 at rest for the DMU-11 class
    double glrt_accel_sigma_m_s2 = 0.01;      // detector noise figures
    double glrt_gyro_sigma_rad_s = 0.002;
    double zupt_full_vel_sigma_m_s = 0.01;
    double zupt_full_rate_sigma_rad_s = 0.0005;  // ~ ARW over the 0.1 s window, with margin
    double zupt_full_rate_hz = 10.0;
    double zupt_full_gate_chi2 = 22.46;       // 6 dof, 99.9 %

    // non-holonomic constraint (trolley set-up): zero lateral and vertical body velocity
    bool nhc_enabled = false;
    double nhc_sigma_m_s = 0.03;
    double nhc_rate_hz = 20.0;
    double nhc_gate_chi2 = 0.0;

    // INS aiding
    bool ins_heading_enabled = false;
    bool ins_attitude_enabled = false;
    double ins_sigma_floor_deg = 0.05;
    double ins_gate_chi2 = 16.27;

    // output
    double tolerance_m = 0.25;                // reliable when the 2-sigma horizontal error is within it
    double camera_aiding_hold_s = 1.0;        // aiding = CAMERA while the last accepted fix is this recent

    ProcessNoise process_noise() const;
    StateLayout layout() const;
};

// Loads a tuning file over the defaults; throws RigError naming the file and the key.
EstimatorConfig config_load(const std::string &path);
EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name);

}  // namespace rigsync
