// One frame through the tags service: detect, each tag's pose in the camera frame, the site fix.
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "rig.hpp"
#include "tags_camera.hpp"
#include "tags_detector.hpp"
#include "tags_pose.hpp"
#include "tags_regions.hpp"

namespace rigsync {

struct TagsFrameResult {
    std::vector<TagsDetection> detections;
    // same order; ok=false when the camera or the size is unknown. A tag the fix used: its pose from the
    // refined fix (agrees with it); any other: from its own corners, refined
    std::vector<TagsTagPose> tag_poses;
    TagsFix fix;                         // ok=false when no rig, or no mapped tag seen, or rejected (why)
    bool wrong_size = false;             // the frame is not the rig camera's size: not detected (fix.why says)
    double detect_ms = 0.0;              // detection wall time
    double detect_cpu_ms = 0.0;          // detection CPU time of the calling thread and the second crop thread
                                         // (not libapriltag's pool)
    TagsRegionResult regions;            // how it was detected (mode, search reason, crops); its detections moved out
    double solve_ms = 0.0;               // pose and fix wall time
};

class TagsPipeline {
public:
    // rig may be empty: detections only (no poses, no fix)
    // region_opt.enabled false: every frame detected whole, at det_opt.quad_decimate (the full-frame baseline)
    TagsPipeline(const TagsDetectorOptions &det_opt, std::optional<Rig> rig, const TagsFixOptions &fix_opt = {},
                 const TagsRegionOptions &region_opt = disabled_regions());
    TagsPipeline(const TagsPipeline &) = delete;
    TagsPipeline &operator=(const TagsPipeline &) = delete;
    // prior: the predicted attitude at the frame's instant, or null (see tags_solve_fix); pose: the predicted
    // pose for the regions, or null; t_ns: the frame's instant (0 offline)
    TagsFrameResult process(const uint8_t *gray, int width, int height, int stride_bytes,
                            const TagsAttitudePrior *prior = nullptr, int64_t t_ns = 0,
                            const TagsPosePrediction *pose = nullptr);
    const std::optional<Rig> &rig() const { return rig_; }
    const TagsDetectorOptions &detector_options() const { return det_opt_; }
    const TagsRegionDetector &regions() const { return *regions_; }
    TagsRegionDetector &regions() { return *regions_; }
    static TagsRegionOptions disabled_regions()
    {
        TagsRegionOptions o;
        o.enabled = false;
        return o;
    }

private:
    TagsDetectorOptions det_opt_;
    std::optional<Rig> rig_;
    std::optional<TagsCamera> cam_;
    TagsFixOptions fix_opt_;
    std::unique_ptr<TagsRegionDetector> regions_;  // after rig_ and cam_: it points at them
};

}  // namespace rigsync
