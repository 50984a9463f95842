// One frame through the tags service: detect, each tag's pose in the camera frame, the site fix.
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "rig.hpp"
#include "tags_camera.hpp"
#include "tags_detector.hpp"
#include "tags_pose.hpp"

namespace rigsync {

struct TagsFrameResult {
    std::vector<TagsDetection> detections;
    std::vector<TagsTagPose> tag_poses;  // same order; ok=false when the camera or the size is unknown
    TagsFix fix;                         // ok=false when no rig, or no mapped tag seen, or rejected (why)
    double detect_ms = 0.0;              // detection wall time
    double solve_ms = 0.0;               // pose and fix wall time
};

class TagsPipeline {
public:
    // rig may be empty: detections only (no poses, no fix)
    TagsPipeline(const TagsDetectorOptions &det_opt, std::optional<Rig> rig, const TagsFixOptions &fix_opt = {});
    TagsFrameResult process(const uint8_t *gray, int width, int height, int stride_bytes);
    const std::optional<Rig> &rig() const { return rig_; }
    const TagsDetectorOptions &detector_options() const { return detector_.options(); }

private:
    TagsDetector detector_;
    std::optional<Rig> rig_;
    std::optional<TagsCamera> cam_;
    TagsFixOptions fix_opt_;
};

}  // namespace rigsync
