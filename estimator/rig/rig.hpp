// Rig description (site origin, camera intrinsics/extrinsics, tag map) loaded from a YAML rig file.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <stdexcept>
#include <string>
#include <vector>

namespace rigsync {

// Any problem with a rig or tuning file; what() names the file and the key.
class RigError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

struct RigSiteOrigin {
    double lat_deg = 0.0;   // WGS84 latitude of the site frame origin, deg
    double lon_deg = 0.0;   // WGS84 longitude, deg
    double alt_m = 0.0;     // height above the WGS84 ellipsoid, m
};

enum class RigCameraModel { pinhole, equidistant };

struct RigCamera {
    RigCameraModel model = RigCameraModel::pinhole;  // pinhole = plumb-bob [k1,k2,p1,p2,k3]; equidistant = [k1..k4]
    int width_px = 2452;                              // Manta G-504B sensor
    int height_px = 2056;
    double fx_px = 2400.0;
    double fy_px = 2400.0;
    double cx_px = 1226.0;
    double cy_px = 1028.0;
    std::vector<double> distortion{0, 0, 0, 0, 0};    // 5 (pinhole) or 4 (equidistant) coefficients
    double pixel_noise_px = 0.5;                      // 1-sigma corner noise, px
    Eigen::Quaterniond q_body_from_cam = Eigen::Quaterniond::Identity();  // rotation camera -> body (IMU)
    Eigen::Vector3d p_cam_in_body_m = Eigen::Vector3d::Zero();            // camera centre in the body frame, m
};

struct RigTag {
    int id = 0;
    double size_m = 0.16;                                                 // black-square edge, m
    Eigen::Vector3d p_tag_in_site_m = Eigen::Vector3d::Zero();           // tag centre, site frame (ENU), m
    Eigen::Quaterniond q_site_from_tag = Eigen::Quaterniond::Identity(); // rotation tag -> site
};

struct RigTags {
    std::string family = "tag36h11";
    double default_size_m = 0.16;
    std::vector<RigTag> map;            // mapped tags, in file order; ids unique
    const RigTag *find(int id) const;   // nullptr when the id is not mapped
};

// Where the INS sits on the rig (the simulator drives the INS through it; the INS reports its own point and axes).
struct RigIns {
    Eigen::Quaterniond q_body_from_ins = Eigen::Quaterniond::Identity();  // rotation INS (x fwd, y port, z up) -> body
    Eigen::Vector3d p_ins_in_body_m = Eigen::Vector3d::Zero();            // the INS's reference point, body frame, m
};

struct Rig {
    std::string path;                   // file it came from
    RigSiteOrigin origin;               // site.origin (required)
    RigCamera camera;
    RigTags tags;
    RigIns ins;  // ins: the INS's mounting (optional)
    std::string platform = "handheld";  // handheld | trolley: the estimator's tuning preset (ekf_config.hpp)
};

// Loads and validates a rig file. Throws RigError("<file>: <key>: <problem>") on any bad value.
Rig rig_load(const std::string &path);
// Same, from YAML text; `name` stands for the file in error messages.
Rig rig_parse(const std::string &yaml_text, const std::string &name);

}  // namespace rigsync
