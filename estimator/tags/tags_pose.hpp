// Tag poses in the camera frame and the camera/IMU fix in the site frame (solvePnP), with covariance.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "rig.hpp"
#include "tags_camera.hpp"
#include "tags_detector.hpp"

namespace rigsync {

// Corner k of a tag of edge size_m in the tag frame (x right, y up, z out of the printed face), m.
Eigen::Vector3d tags_corner_in_tag(int k, double size_m);

struct TagsTagPose {
    bool ok = false;
    Eigen::Quaterniond q_cam_from_tag = Eigen::Quaterniond::Identity();
    Eigen::Vector3d p_tag_in_cam_m = Eigen::Vector3d::Zero();
    double reproj_rms_px = 0.0;
};

// One tag's pose from its four corners alone: both IPPE solutions for a square, each refined on the corners
// (Levenberg-Marquardt), the lower-error one.
TagsTagPose tags_tag_pose(const TagsCamera &cam, const TagsDetection &det, double size_m);

// The attitude the filter predicts for the frame's instant (the fused POSE), to choose between the two poses a
// lone tag cannot tell apart.
struct TagsAttitudePrior {
    Eigen::Quaterniond q_site_from_body = Eigen::Quaterniond::Identity();
    double sigma_rad = 0.0;  // 1-sigma of the predicted attitude (root of the trace of its covariance)
};

struct TagsFixOptions {
    double max_reproj_rms_px = 4.0;  // reject a solution whose corners reproject worse than this
    double pixel_noise_px = -1.0;    // corner 1-sigma; < 0: the rig's camera.pixel_noise_px
    double single_tag_noise_scale = 2.0;  // a lone tag's corners: sigma x this (their errors are correlated)
    double ambiguity_chi2 = 16.0;     // a second pose this close in chi-square widens the covariance to cover it
    double prior_margin_sigma = 3.0;  // a prior chooses a pose only if the other is this many of its sigmas further
};

struct TagsFix {
    bool ok = false;
    std::string why;                          // reason when !ok
    std::vector<int> tag_ids;                 // mapped tags used
    int npoints = 0;                          // corners used
    double reproj_rms_px = 0.0;               // RMS over the corners used, px (distorted image)
    bool ambiguous = false;                   // a second pose fits nearly as well (covariance widened)
    bool resolved_by_prior = false;           // it did, and the predicted attitude chose between them
                                              // (covariance: the chosen pose's own)
    Eigen::Vector3d p_cam_in_site_m = Eigen::Vector3d::Zero();
    Eigen::Quaterniond q_site_from_cam = Eigen::Quaterniond::Identity();
    Eigen::Vector3d p_body_in_site_m = Eigen::Vector3d::Zero();
    Eigen::Quaterniond q_site_from_body = Eigen::Quaterniond::Identity();
    // covariance of [attitude error (site-frame small angles, rad), camera position (m)]
    Eigen::Matrix<double, 6, 6> cov_cam = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix3d cov_p_body_m2 = Eigen::Matrix3d::Zero();
    Eigen::Matrix3d cov_att_rad2 = Eigen::Matrix3d::Zero();
};

// Solves the camera pose in the site frame from the corners of every mapped tag seen (unmapped tags ignored),
// then the IMU's pose through the extrinsics. Covariance: Gauss-Newton information of the corner reprojection
// with the corner noise mapped through the undistortion.
TagsFix tags_solve_fix(const TagsCamera &cam, const RigTags &tags, const Eigen::Quaterniond &q_body_from_cam,
                       const Eigen::Vector3d &p_cam_in_body_m, const std::vector<TagsDetection> &dets,
                       const TagsFixOptions &opt = {}, const TagsAttitudePrior *prior = nullptr);

// A mapped tag's pose in the camera frame as the (refined) fix sees it: the fix's camera pose and the map, so
// it agrees with FIX. fix must be ok.
TagsTagPose tags_tag_pose_from_fix(const TagsCamera &cam, const TagsFix &fix, const RigTag &tag,
                                   const TagsDetection &det);

}  // namespace rigsync
