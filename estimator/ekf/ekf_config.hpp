// Estimator tuning: sensor noise figures, state options, start, output, and each aiding source's own section (from the tuning YAML file).
#pragma once

#include <string>

#include "aid_camera.hpp"
#include "aid_ins.hpp"
#include "aid_zupt.hpp"
#include "aiding.hpp"
#include "ekf.hpp"

namespace rigsync {

struct EstimatorConfig {
    // imu: noise figures of the DMU-11 class (filter assumptions, see README), twice the class's typical figures:
    // the covariance stays honest for a unit up to 2x worse than typical (and is a little pessimistic for a good one)
    double imu_rate_hz = 200.0;
    double arw_deg_sqrt_h = 0.8;
    double vrw_m_s_sqrt_h = 0.1;
    double gyro_bias_instability_deg_h = 20.0;
    double gyro_bias_tau_s = 300.0;
    double accel_bias_instability_mg = 0.1;
    double accel_bias_tau_s = 300.0;
    double gyro_bias_turn_on_deg_h = 400.0;   // initial 1-sigma of the gyro bias
    double accel_bias_turn_on_mg = 6.0;       // initial 1-sigma of the accelerometer bias
    double scale_turn_on_ppm = 500.0;         // initial 1-sigma of the scale factors (when estimated)
    double pos_rw_m_sqrt_s = 0.001;
    // lost samples (a gap in the stamps): unknown motion up to max_gap_s, the covariance grown by what the
    // platform can do (a white acceleration, a rate); longer: a clean restart. A stamp not after the previous one
    // or more than max_jump_s after it is rejected (a restart when the next samples keep to it).
    double imu_max_gap_s = 0.5;
    double imu_gap_accel_m_s2 = 1.5;
    double imu_gap_rate_deg_s = 30.0;
    double imu_max_jump_s = 60.0;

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
    // a start whose heading is this uncertain (no attitude on the fix, no INS, an ambiguous attitude) runs a bank
    // of heading_hypotheses filters over the full circle; the fixes' likelihood keeps the one that fits
    int heading_hypotheses = 12;
    double heading_bank_above_deg = 10.0;

    // every aiding source's own section (camera, ins, zupt_full, zupt_vertical, nhc: see aiding_sources.def),
    // e.g. aiding.get<NhcConfig>().enabled
    AidingConfigs aiding;

    // output
    double tolerance_m = 0.25;                // reliable when reliable_drms x the horizontal DRMS is within it
    double reliable_drms = 3.0;               // 3 DRMS: a consistent filter's error is beyond it 1e-4 of the time
    double camera_aiding_hold_s = 1.0;        // aiding = CAMERA while the last accepted fix is this recent
    // reliable also needs: the heading known (2-sigma) within this, the mean NIS of the last nis_window camera
    // fixes inside its 99 % chi-square bound, and fewer than gated_in_a_row fixes rejected in a row
    double heading_tolerance_deg = 10.0;
    int nis_window = 10;
    int gated_in_a_row = 2;

    ProcessNoise process_noise() const;
    StateLayout layout() const;
};

// The defaults for a platform (the rig file's `platform`): handheld is the built-in set; trolley adds the
// non-holonomic constraint (0.05 m/s) and a vertical ZUPT (flat floor, 0.1 m/s) at 1 Hz, and a pushed trolley's
// gap dynamics (0.3 m/s^2, 10 deg/s).
// Throws RigError for another name.
EstimatorConfig config_preset(const std::string &platform);
// Loads a tuning file over the defaults (or over base); throws RigError naming the file and the key.
EstimatorConfig config_load(const std::string &path);
EstimatorConfig config_load(const std::string &path, const EstimatorConfig &base);
EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name);
EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name, const EstimatorConfig &base);

}  // namespace rigsync
