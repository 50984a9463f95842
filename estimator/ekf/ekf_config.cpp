// Tuning file parser: every key optional over the defaults, every bad value an error naming the key and file.
#include "ekf_config.hpp"

#include <cmath>

#include "yaml_read.hpp"

namespace rigsync {

ProcessNoise EstimatorConfig::process_noise() const
{
    ProcessNoise n;
    const double deg = M_PI / 180.0;
    n.arw_rad_sqrt_s = arw_deg_sqrt_h * deg / 60.0;
    n.vrw_m_s_sqrt_s = vrw_m_s_sqrt_h / 60.0;
    n.gyro_bias_sigma_rad_s = gyro_bias_instability_deg_h * deg / 3600.0;
    n.gyro_bias_tau_s = gyro_bias_tau_s;
    n.accel_bias_sigma_m_s2 = accel_bias_instability_mg * 1e-3 * 9.80665;
    n.accel_bias_tau_s = accel_bias_tau_s;
    n.pos_rw_m_sqrt_s = pos_rw_m_sqrt_s;
    return n;
}

StateLayout EstimatorConfig::layout() const
{
    return StateLayout::make(estimate_accel_scale, estimate_gyro_scale, estimate_cam_misalign);
}

static EstimatorConfig config_parse_checked(const std::string &text, const std::string &name)
{
    EstimatorConfig c;
    const YamlAt top{name, ""};
    const YAML::Node root = yaml_load_text(text, name);
    if (!root.IsDefined() || root.IsNull())
        return c;
    yaml_check_keys(root, top, {"imu", "state", "start", "camera", "zupt_vertical", "zupt_full", "nhc", "ins", "output"});
    const double big = 1e9;

    const YamlAt ia = top.child("imu");
    const YAML::Node i = root["imu"];
    if (yaml_is_map_or_absent(i, ia)) {
        yaml_check_keys(i, ia,
                        {"rate_hz", "arw_deg_sqrt_h", "vrw_m_s_sqrt_h", "gyro_bias_instability_deg_h",
                         "gyro_bias_tau_s", "accel_bias_instability_mg", "accel_bias_tau_s",
                         "gyro_bias_turn_on_deg_h", "accel_bias_turn_on_mg", "scale_turn_on_ppm", "pos_rw_m_sqrt_s"});
        yaml_opt(i, "rate_hz", ia, c.imu_rate_hz, 1.0, 100000.0);
        yaml_opt(i, "arw_deg_sqrt_h", ia, c.arw_deg_sqrt_h, 0.0, 1000.0);
        yaml_opt(i, "vrw_m_s_sqrt_h", ia, c.vrw_m_s_sqrt_h, 0.0, 1000.0);
        yaml_opt(i, "gyro_bias_instability_deg_h", ia, c.gyro_bias_instability_deg_h, 0.0, 1e5);
        yaml_opt(i, "gyro_bias_tau_s", ia, c.gyro_bias_tau_s, 1e-3, big);
        yaml_opt(i, "accel_bias_instability_mg", ia, c.accel_bias_instability_mg, 0.0, 1e4);
        yaml_opt(i, "accel_bias_tau_s", ia, c.accel_bias_tau_s, 1e-3, big);
        yaml_opt(i, "gyro_bias_turn_on_deg_h", ia, c.gyro_bias_turn_on_deg_h, 0.0, 1e6);
        yaml_opt(i, "accel_bias_turn_on_mg", ia, c.accel_bias_turn_on_mg, 0.0, 1e5);
        yaml_opt(i, "scale_turn_on_ppm", ia, c.scale_turn_on_ppm, 0.0, 1e6);
        yaml_opt(i, "pos_rw_m_sqrt_s", ia, c.pos_rw_m_sqrt_s, 0.0, 10.0);
    }
    const YamlAt sa = top.child("state");
    const YAML::Node s = root["state"];
    if (yaml_is_map_or_absent(s, sa)) {
        yaml_check_keys(s, sa, {"accel_scale", "gyro_scale", "cam_misalign", "cam_misalign_sigma_deg"});
        yaml_opt(s, "accel_scale", sa, c.estimate_accel_scale);
        yaml_opt(s, "gyro_scale", sa, c.estimate_gyro_scale);
        yaml_opt(s, "cam_misalign", sa, c.estimate_cam_misalign);
        yaml_opt(s, "cam_misalign_sigma_deg", sa, c.cam_misalign_sigma_deg, 0.0, 90.0);
    }
    const YamlAt ta = top.child("start");
    const YAML::Node t = root["start"];
    if (yaml_is_map_or_absent(t, ta)) {
        yaml_check_keys(t, ta,
                        {"still_window_s", "still_accel_std_m_s2", "still_gyro_std_rad_s", "gyro_bias_from_still",
                         "init_vel_sigma_m_s", "init_tilt_sigma_deg", "init_heading_sigma_deg",
                         "init_heading_sigma_unknown_deg"});
        yaml_opt(t, "still_window_s", ta, c.still_window_s, 0.05, 60.0);
        yaml_opt(t, "still_accel_std_m_s2", ta, c.still_accel_std_m_s2, 0.0, 100.0);
        yaml_opt(t, "still_gyro_std_rad_s", ta, c.still_gyro_std_rad_s, 0.0, 100.0);
        yaml_opt(t, "gyro_bias_from_still", ta, c.gyro_bias_from_still);
        yaml_opt(t, "init_vel_sigma_m_s", ta, c.init_vel_sigma_m_s, 1e-4, 100.0);
        yaml_opt(t, "init_tilt_sigma_deg", ta, c.init_tilt_sigma_deg, 1e-4, 90.0);
        yaml_opt(t, "init_heading_sigma_deg", ta, c.init_heading_sigma_deg, 1e-4, 180.0);
        yaml_opt(t, "init_heading_sigma_unknown_deg", ta, c.init_heading_sigma_unknown_deg, 1e-4, 180.0);
    }
    const YamlAt ca = top.child("camera");
    const YAML::Node cm = root["camera"];
    if (yaml_is_map_or_absent(cm, ca)) {
        yaml_check_keys(cm, ca,
                        {"enabled", "use_attitude", "lever_arm", "pos_sigma_floor_m", "att_sigma_deg", "gate_chi2",
                         "att_gate_chi2", "median_window", "median_max_dev_m", "reset_after_rejections",
                         "reset_min_s", "max_latency_s"});
        yaml_opt(cm, "enabled", ca, c.camera_enabled);
        yaml_opt(cm, "use_attitude", ca, c.camera_use_attitude);
        yaml_opt(cm, "lever_arm", ca, c.camera_lever_arm);
        yaml_opt(cm, "pos_sigma_floor_m", ca, c.camera_pos_sigma_floor_m, 0.0, 100.0);
        yaml_opt(cm, "att_sigma_deg", ca, c.camera_att_sigma_deg, 1e-4, 180.0);
        yaml_opt(cm, "gate_chi2", ca, c.camera_gate_chi2, 0.0, 1e6);
        yaml_opt(cm, "att_gate_chi2", ca, c.camera_att_gate_chi2, 0.0, 1e6);
        yaml_opt(cm, "median_window", ca, c.camera_median_window, 0, 101);
        yaml_opt(cm, "median_max_dev_m", ca, c.camera_median_max_dev_m, 0.0, 1000.0);
        yaml_opt(cm, "reset_after_rejections", ca, c.camera_reset_after_rejections, 0, 100000);
        yaml_opt(cm, "reset_min_s", ca, c.camera_reset_min_s, 0.0, 3600.0);
        yaml_opt(cm, "max_latency_s", ca, c.max_fix_latency_s, 0.0, 2.0);
    }
    const YamlAt va = top.child("zupt_vertical");
    const YAML::Node v = root["zupt_vertical"];
    if (yaml_is_map_or_absent(v, va)) {
        yaml_check_keys(v, va, {"enabled", "sigma_m_s", "rate_hz", "gate_chi2"});
        yaml_opt(v, "enabled", va, c.zupt_vertical_enabled);
        yaml_opt(v, "sigma_m_s", va, c.zupt_vertical_sigma_m_s, 1e-5, 100.0);
        yaml_opt(v, "rate_hz", va, c.zupt_vertical_rate_hz, 0.01, 100000.0);
        yaml_opt(v, "gate_chi2", va, c.zupt_vertical_gate_chi2, 0.0, 1e6);
    }
    const YamlAt fa = top.child("zupt_full");
    const YAML::Node f = root["zupt_full"];
    if (yaml_is_map_or_absent(f, fa)) {
        yaml_check_keys(f, fa,
                        {"enabled", "window", "threshold", "accel_sigma_m_s2", "gyro_sigma_rad_s", "vel_sigma_m_s",
                         "rate_sigma_rad_s", "rate_hz", "gate_chi2"});
        yaml_opt(f, "enabled", fa, c.zupt_full_enabled);
        yaml_opt(f, "window", fa, c.glrt_window, 2, 10000);
        yaml_opt(f, "threshold", fa, c.glrt_threshold, 0.0, 1e12);
        yaml_opt(f, "accel_sigma_m_s2", fa, c.glrt_accel_sigma_m_s2, 1e-6, 100.0);
        yaml_opt(f, "gyro_sigma_rad_s", fa, c.glrt_gyro_sigma_rad_s, 1e-7, 100.0);
        yaml_opt(f, "vel_sigma_m_s", fa, c.zupt_full_vel_sigma_m_s, 1e-5, 100.0);
        yaml_opt(f, "rate_sigma_rad_s", fa, c.zupt_full_rate_sigma_rad_s, 1e-7, 100.0);
        yaml_opt(f, "rate_hz", fa, c.zupt_full_rate_hz, 0.01, 100000.0);
        yaml_opt(f, "gate_chi2", fa, c.zupt_full_gate_chi2, 0.0, 1e6);
    }
    const YamlAt ha = top.child("nhc");
    const YAML::Node h = root["nhc"];
    if (yaml_is_map_or_absent(h, ha)) {
        yaml_check_keys(h, ha, {"enabled", "sigma_m_s", "rate_hz", "gate_chi2"});
        yaml_opt(h, "enabled", ha, c.nhc_enabled);
        yaml_opt(h, "sigma_m_s", ha, c.nhc_sigma_m_s, 1e-5, 100.0);
        yaml_opt(h, "rate_hz", ha, c.nhc_rate_hz, 0.01, 100000.0);
        yaml_opt(h, "gate_chi2", ha, c.nhc_gate_chi2, 0.0, 1e6);
    }
    const YamlAt na = top.child("ins");
    const YAML::Node n = root["ins"];
    if (yaml_is_map_or_absent(n, na)) {
        yaml_check_keys(n, na, {"heading", "attitude", "sigma_floor_deg", "gate_chi2"});
        yaml_opt(n, "heading", na, c.ins_heading_enabled);
        yaml_opt(n, "attitude", na, c.ins_attitude_enabled);
        yaml_opt(n, "sigma_floor_deg", na, c.ins_sigma_floor_deg, 0.0, 180.0);
        yaml_opt(n, "gate_chi2", na, c.ins_gate_chi2, 0.0, 1e6);
    }
    const YamlAt oa = top.child("output");
    const YAML::Node o = root["output"];
    if (yaml_is_map_or_absent(o, oa)) {
        yaml_check_keys(o, oa, {"tolerance_m", "camera_aiding_hold_s"});
        yaml_opt(o, "tolerance_m", oa, c.tolerance_m, 1e-4, 1e4);
        yaml_opt(o, "camera_aiding_hold_s", oa, c.camera_aiding_hold_s, 0.0, 3600.0);
    }
    return c;
}

EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name)
{
    try {
        return config_parse_checked(yaml_text, name);
    } catch (const YAML::Exception &e) {
        throw RigError(name + ": unexpected YAML structure: " + e.msg);
    }
}

EstimatorConfig config_load(const std::string &path) { return config_parse(yaml_read_file(path), path); }

}  // namespace rigsync
