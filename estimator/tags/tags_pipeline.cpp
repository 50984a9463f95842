// One frame through the tags service: timing of detection and solving, tag sizes from the map.
#include "tags_pipeline.hpp"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <string>

namespace rigsync {

TagsPipeline::TagsPipeline(const TagsDetectorOptions &det_opt, std::optional<Rig> rig, const TagsFixOptions &fix_opt,
                           const TagsRegionOptions &region_opt)
    : det_opt_(det_opt), rig_(std::move(rig)), fix_opt_(fix_opt)
{
    if (rig_) cam_.emplace(rig_->camera);
    regions_ = std::make_unique<TagsRegionDetector>(det_opt, region_opt, rig_ ? &*rig_ : nullptr,
                                                    cam_ ? &*cam_ : nullptr);
}

TagsFrameResult TagsPipeline::process(const uint8_t *gray, int width, int height, int stride_bytes,
                                      const TagsAttitudePrior *prior, int64_t t_ns, const TagsPosePrediction *pose)
{
    using clk = std::chrono::steady_clock;
    TagsFrameResult r;
    // the rig's intrinsics hold for its camera's frame size only: another size is another camera (or binning)
    if (rig_ && (width != rig_->camera.width_px || height != rig_->camera.height_px)) {
        r.wrong_size = true;
        r.fix.why = "frame " + std::to_string(width) + "x" + std::to_string(height) + " px, the rig's camera is " +
                    std::to_string(rig_->camera.width_px) + "x" + std::to_string(rig_->camera.height_px);
        return r;
    }
    const double c0 = tags_thread_cpu_ms();
    auto t0 = clk::now();
    r.regions = regions_->detect(gray, width, height, stride_bytes, t_ns, pose);
    r.detections = std::move(r.regions.detections);
    r.regions.detections.clear();
    auto t1 = clk::now();
    r.detect_cpu_ms = tags_thread_cpu_ms() - c0 + r.regions.crop_thread_cpu_ms;
    r.tag_poses.resize(r.detections.size());
    if (rig_) {
        r.fix = tags_solve_fix(*cam_, rig_->tags, rig_->camera.q_body_from_cam, rig_->camera.p_cam_in_body_m,
                               r.detections, fix_opt_, prior);
        for (size_t i = 0; i < r.detections.size(); i++) {
            const RigTag *t = rig_->tags.find(r.detections[i].id);
            const bool in_fix = r.fix.ok && t &&
                                std::find(r.fix.tag_ids.begin(), r.fix.tag_ids.end(), r.detections[i].id) !=
                                    r.fix.tag_ids.end();
            r.tag_poses[i] = in_fix ? tags_tag_pose_from_fix(*cam_, r.fix, *t, r.detections[i])
                                    : tags_tag_pose(*cam_, r.detections[i], t ? t->size_m : rig_->tags.default_size_m);
        }
    } else {
        r.fix.why = "no rig file";
    }
    auto t2 = clk::now();
    r.detect_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    r.solve_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
    return r;
}

}  // namespace rigsync
