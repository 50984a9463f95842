// Tuning file parser: every key optional over the defaults, every bad value an error naming the key and file.
#include "ekf_config.hpp"

#include <algorithm>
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
    n.pos_hold_rw_m_sqrt_s = aiding.get<ZuptFullConfig>().hold_pos_rw_m_sqrt_s;
    return n;
}

StateLayout EstimatorConfig::layout() const
{
    return StateLayout::make(estimate_accel_scale, estimate_gyro_scale, estimate_cam_misalign);
}

EstimatorConfig config_preset(const std::string &platform)
{
    EstimatorConfig c;
    if (platform == "handheld")
        return c;
    if (platform != "trolley")
        throw RigError("platform: '" + platform + "': expected handheld or trolley");
    // wheels: no sideways or vertical body velocity; a flat floor: no vertical velocity. Both hold only roughly
    // (an IMU off the rear axle moves sideways in a turn, the chassis sways) and their errors are slow, not white:
    // loose and at 1 Hz (0.03 m/s at 20 Hz made the filter confidently wrong on the independent family)
    NhcConfig &nhc = c.aiding.get<NhcConfig>();
    nhc.enabled = true;
    nhc.sigma_m_s = 0.05;
    nhc.rate_hz = 1.0;
    ZuptVerticalConfig &zv = c.aiding.get<ZuptVerticalConfig>();
    zv.sigma_m_s = 0.1;
    zv.rate_hz = 1.0;
    c.imu_gap_accel_m_s2 = 0.3;  // smooth motion (imu.max_gap_s stays 0.5 s: 1.5 s diverged at 0.3 Hz fixes)
    c.imu_gap_rate_deg_s = 10.0;
    return c;
}

static EstimatorConfig config_parse_checked(const std::string &text, const std::string &name,
                                            const EstimatorConfig &base)
{
    EstimatorConfig c = base;
    const YamlAt top{name, ""};
    const YAML::Node root = yaml_load_text(text, name);
    if (!root.IsDefined() || root.IsNull())
        return c;
    // the top-level sections: the filter's own, then one per registered aiding source
    std::vector<std::string> known = {"imu", "state", "start", "output"};
    for (const AidingSourceInfo *src : aiding_sources())
        known.push_back(src->section);
    if (!root.IsMap())
        top.fail("expected a mapping of sections");
    for (const auto &kv : root) {
        const std::string k = kv.first.IsScalar() ? kv.first.Scalar() : std::string("?");
        if (std::find(known.begin(), known.end(), k) == known.end()) {
            std::string list;
            for (const auto &n : known)
                list += (list.empty() ? "" : ", ") + n;
            top.child(k).fail("unknown key (known here: " + list + ")");
        }
    }
    const double big = 1e9;

    const YamlAt ia = top.child("imu");
    const YAML::Node i = root["imu"];
    if (yaml_is_map_or_absent(i, ia)) {
        yaml_check_keys(i, ia,
                        {"rate_hz", "arw_deg_sqrt_h", "vrw_m_s_sqrt_h", "gyro_bias_instability_deg_h",
                         "gyro_bias_tau_s", "accel_bias_instability_mg", "accel_bias_tau_s", "gyro_bias_turn_on_deg_h",
                         "accel_bias_turn_on_mg", "scale_turn_on_ppm", "pos_rw_m_sqrt_s", "max_gap_s", "gap_accel_m_s2",
                         "gap_rate_deg_s", "max_jump_s"});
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
        yaml_opt(i, "max_gap_s", ia, c.imu_max_gap_s, 0.0, 3600.0);
        yaml_opt(i, "gap_accel_m_s2", ia, c.imu_gap_accel_m_s2, 0.0, 1000.0);
        yaml_opt(i, "gap_rate_deg_s", ia, c.imu_gap_rate_deg_s, 0.0, 10000.0);
        yaml_opt(i, "max_jump_s", ia, c.imu_max_jump_s, 1e-3, 1e6);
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
                         "init_heading_sigma_unknown_deg", "heading_hypotheses", "heading_bank_above_deg"});
        yaml_opt(t, "still_window_s", ta, c.still_window_s, 0.05, 60.0);
        yaml_opt(t, "still_accel_std_m_s2", ta, c.still_accel_std_m_s2, 0.0, 100.0);
        yaml_opt(t, "still_gyro_std_rad_s", ta, c.still_gyro_std_rad_s, 0.0, 100.0);
        yaml_opt(t, "gyro_bias_from_still", ta, c.gyro_bias_from_still);
        yaml_opt(t, "init_vel_sigma_m_s", ta, c.init_vel_sigma_m_s, 1e-4, 100.0);
        yaml_opt(t, "init_tilt_sigma_deg", ta, c.init_tilt_sigma_deg, 1e-4, 90.0);
        yaml_opt(t, "init_heading_sigma_deg", ta, c.init_heading_sigma_deg, 1e-4, 180.0);
        yaml_opt(t, "init_heading_sigma_unknown_deg", ta, c.init_heading_sigma_unknown_deg, 1e-4, 180.0);
        yaml_opt(t, "heading_hypotheses", ta, c.heading_hypotheses, 1, 72);
        yaml_opt(t, "heading_bank_above_deg", ta, c.heading_bank_above_deg, 0.0, 180.0);
    }
    const auto &sources = aiding_sources();
    for (size_t k = 0; k < sources.size(); k++) {
        const YamlAt at = top.child(sources[k]->section);
        const YAML::Node n = root[sources[k]->section];
        if (yaml_is_map_or_absent(n, at))
            sources[k]->parse(n, at, c.aiding.at(k));
    }
    const YamlAt oa = top.child("output");
    const YAML::Node o = root["output"];
    if (yaml_is_map_or_absent(o, oa)) {
        yaml_check_keys(o, oa,
                        {"tolerance_m", "reliable_drms", "camera_aiding_hold_s", "heading_tolerance_deg", "nis_window",
                         "gated_in_a_row"});
        yaml_opt(o, "tolerance_m", oa, c.tolerance_m, 1e-4, 1e4);
        yaml_opt(o, "reliable_drms", oa, c.reliable_drms, 0.1, 100.0);
        yaml_opt(o, "camera_aiding_hold_s", oa, c.camera_aiding_hold_s, 0.0, 3600.0);
        yaml_opt(o, "heading_tolerance_deg", oa, c.heading_tolerance_deg, 0.0, 360.0);
        yaml_opt(o, "nis_window", oa, c.nis_window, 0, 1000);
        yaml_opt(o, "gated_in_a_row", oa, c.gated_in_a_row, 0, 100000);
    }
    return c;
}

EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name)
{
    return config_parse(yaml_text, name, EstimatorConfig());
}

EstimatorConfig config_parse(const std::string &yaml_text, const std::string &name, const EstimatorConfig &base)
{
    try {
        return config_parse_checked(yaml_text, name, base);
    } catch (const YAML::Exception &e) {
        throw RigError(name + ": unexpected YAML structure: " + e.msg);
    }
}

EstimatorConfig config_load(const std::string &path) { return config_parse(yaml_read_file(path), path); }

EstimatorConfig config_load(const std::string &path, const EstimatorConfig &base)
{
    return config_parse(yaml_read_file(path), path, base);
}

}  // namespace rigsync
