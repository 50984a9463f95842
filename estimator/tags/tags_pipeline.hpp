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
    // same order; ok=false when the camera or the size is unknown. A tag the fix used: its pose from the
    // refined fix (agrees with it); any other: from its own corners, refined
    std::vector<TagsTagPose> tag_poses;
    TagsFix fix;                         // ok=false when no rig, or no mapped tag seen, or rejected (why)
    bool wrong_size = false;             // the frame is not the rig camera's size: not detected (fix.why says)
    double detect_ms = 0.0;              // detection wall time
    double solve_ms = 0.0;               // pose and fix wall time
};

class TagsPipeline {
public:
    // rig may be empty: detections only (no poses, no fix)
    TagsPipeline(const TagsDetectorOptions &det_opt, std::optional<Rig> rig, const TagsFixOptions &fix_opt = {});
    // prior: the predicted attitude at the frame's instant, or null (see tags_solve_fix)
    TagsFrameResult process(const uint8_t *gray, int width, int height, int stride_bytes,
                            const TagsAttitudePrior *prior = nullptr);
    const std::optional<Rig> &rig() const { return rig_; }
    const TagsDetectorOptions &detector_options() const { return detector_.options(); }

private:
    TagsDetector detector_;
    std::optional<Rig> rig_;
    std::optional<TagsCamera> cam_;
    TagsFixOptions fix_opt_;
};

}  // namespace rigsync
