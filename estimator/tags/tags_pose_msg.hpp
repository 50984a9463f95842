// The fused POSE (pose_t) as the tags service uses it: the attitude prior and the region prediction's pose.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>

namespace rigsync {

struct TagsFusedPose {
    int64_t t_ns = 0;
    Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
    double sigma_rad = 0;
    Eigen::Vector3d p = Eigen::Vector3d::Zero(), v = Eigen::Vector3d::Zero();
    double sigma_p_m = -1.0;  // < 0: no usable position (attitude only)
};

enum { TAGS_POSE_MALFORMED = -1, TAGS_POSE_UNUSABLE = 0, TAGS_POSE_OK = 1 };

// Any bytes: TAGS_POSE_MALFORMED when they are not exactly one pose_t (counted by the service), TAGS_POSE_UNUSABLE
// when the pose has no usable attitude (zero quaternion, a covariance trace that is negative or not finite),
// TAGS_POSE_OK with out filled (unit quaternion, finite sigmas).
int tags_fused_pose_from_lcm(const void *data, int size, TagsFusedPose &out);

}  // namespace rigsync
