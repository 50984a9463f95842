// One frame through the tags service: timing of detection and solving, tag sizes from the map.
#include "tags_pipeline.hpp"

#include <chrono>

namespace rigsync {

TagsPipeline::TagsPipeline(const TagsDetectorOptions &det_opt, std::optional<Rig> rig, const TagsFixOptions &fix_opt)
    : detector_(det_opt), rig_(std::move(rig)), fix_opt_(fix_opt)
{
    if (rig_) cam_.emplace(rig_->camera);
}

TagsFrameResult TagsPipeline::process(const uint8_t *gray, int width, int height, int stride_bytes)
{
    using clk = std::chrono::steady_clock;
    TagsFrameResult r;
    auto t0 = clk::now();
    r.detections = detector_.detect(gray, width, height, stride_bytes);
    auto t1 = clk::now();
    r.tag_poses.resize(r.detections.size());
    if (rig_) {
        for (size_t i = 0; i < r.detections.size(); i++) {
            const RigTag *t = rig_->tags.find(r.detections[i].id);
            r.tag_poses[i] = tags_tag_pose(*cam_, r.detections[i], t ? t->size_m : rig_->tags.default_size_m);
        }
        r.fix = tags_solve_fix(*cam_, rig_->tags, rig_->camera.q_body_from_cam, rig_->camera.p_cam_in_body_m,
                               r.detections, fix_opt_);
    } else {
        r.fix.why = "no rig file";
    }
    auto t2 = clk::now();
    r.detect_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    r.solve_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
    return r;
}

}  // namespace rigsync
