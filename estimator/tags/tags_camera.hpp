// Camera model for the tags service: pinhole (plumb-bob) or equidistant, undistortion to an ideal pinhole.
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "rig.hpp"

namespace rigsync {

// Undistorts to "ideal pixels": the pixels of the same camera matrix K with no distortion.
class TagsCamera {
public:
    explicit TagsCamera(const RigCamera &cam);
    const RigCamera &rig() const { return cam_; }
    Eigen::Matrix3d K() const;
    // ideal pixel of a distorted pixel
    Eigen::Vector2d undistort(const Eigen::Vector2d &px) const;
    // d(ideal)/d(distorted) at px, by central differences
    Eigen::Matrix2d undistort_jacobian(const Eigen::Vector2d &px) const;
    // distorted pixel of a point in the camera frame (x right, y down, z forward); z must be > 0
    Eigen::Vector2d project(const Eigen::Vector3d &p_cam_m) const;

private:
    RigCamera cam_;
};

}  // namespace rigsync
