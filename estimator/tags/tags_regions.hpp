// Detection where the tags are: each tag's image region predicted from the last detections and the fused pose,
// libapriltag on those crops at full resolution, a whole-frame search (decimated) periodically or when a
// predicted tag is not where it was expected. Corners from a region are the full-frame corners.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "rig.hpp"
#include "tags_camera.hpp"
#include "tags_detector.hpp"
#include "tags_refine.hpp"

namespace rigsync
{

// A rectangle of the frame, [x0, x1) x [y0, y1) px.
struct TagsRegion {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    long area() const { return (long)(x1 - x0) * (y1 - y0); }
};

// The fused pose predicted for the frame's instant (POSE), for the regions.
struct TagsPosePrediction {
    Eigen::Vector3d p_body_in_site_m = Eigen::Vector3d::Zero();
    Eigen::Quaterniond q_site_from_body = Eigen::Quaterniond::Identity();
    double sigma_p_m = 0.0;      // root of the trace of the position covariance
    double sigma_att_rad = 0.0;  // root of the trace of the attitude covariance
};

struct TagsRegionOptions {
    bool enabled = true;
    int search_every = 50;              // frames between periodic whole-frame searches (5 s at 10 fps)
    float search_decimate = 0.0f;       // the search's quad decimation; 0: tags_auto_search_decimate
    double margin_px = 24.0;            // around each predicted tag box...
    double margin_frac = 0.5;           // ...or this fraction of its size, whichever is larger
    double pose_sigmas = 3.0;           // a pose prediction's box grows by this many of its projected sigmas
    double max_pose_margin_px = 300.0;  // a pose too uncertain for that: not used for the regions
    double guard_px = 16.0;             // a detection nearer its crop's edge than this is redone in a grown crop
    double max_area_frac = 0.6;         // regions covering more of the frame: the whole frame at full resolution
    double max_age_s = 3.0;             // last detections older than this (frame time) predict nothing
    // the periodic search on a copy of the frame in a background thread (nice 10), its finds predicted from the
    // next frame on, so it never holds up a frame; false: on the frame itself (offline, deterministic)
    bool async_search = false;
    long crop_threads_px = 1000000;  // crops smaller than this in total: one thread (the pool costs more)
};

// The search's quad decimation for a frame size and thread count: the smallest whole d with
// (w/d)(h/d)/threads <= kTagsSearchPxPerThread (2452 x 2056 on 2 threads: 2; on 1: 3; 1226 x 1028 on 2: 1).
constexpr double kTagsSearchPxPerThread = 700e3;
float tags_auto_search_decimate(int width, int height, int threads);
// Detector threads: the CPUs this process may run on (sched_getaffinity), at most 8.
int tags_auto_threads();
// The calling thread's CPU time, ms (CLOCK_THREAD_CPUTIME_ID): what a frame's detection costs, thread by thread.
double tags_thread_cpu_ms();

struct TagsRegionResult {
    std::vector<TagsDetection> detections;  // sorted by id, then centre x
    std::string mode;                       // "full" (regions off), "regions", "search"
    std::string search_reason;              // search: "first frame", "periodic", "no prediction", "missed N"
    int nregions = 0;                       // crops detected (both passes)
    long region_px = 0;                     // their pixels
    int from_regions = 0;                   // detections from the region pass
    int from_search = 0;                    // detections the search added
    std::vector<int> missed;                // predicted but not found in their region
    bool search_started = false;            // a background search took a copy of this frame
    int from_background = 0;                // tags a finished background search added to this frame's prediction
    int pose_predicted = 0;                 // tags the pose put in view (their regions from it)
    double crop_thread_cpu_ms = 0.0;        // CPU time of the second crop thread (tags-crops) for this frame
    int refined = 0;                        // detections whose corners tags_refine_corners gave
    int refine_kept = 0;                    // ...and those it left at libapriltag's (not converged, moved too far)
    int refine_iterations_max = 0;          // the most iterations one detection's refinement took
    double refine_cpu_ms = 0.0;             // the refinement's CPU time (the calling thread's) for this frame
};

class TagsCropThread;

class TagsRegionDetector
{
public:
    // rig may be null (no map, no camera: regions from the last detections only)
    TagsRegionDetector(const TagsDetectorOptions &det_opt, const TagsRegionOptions &opt, const Rig *rig,
                       const TagsCamera *cam);
    ~TagsRegionDetector();
    TagsRegionDetector(const TagsRegionDetector &) = delete;
    TagsRegionDetector &operator=(const TagsRegionDetector &) = delete;
    // t_ns: the frame's instant (0 offline: the last frame is the previous one); pose may be null
    TagsRegionResult detect(const uint8_t *gray, int width, int height, int stride_bytes, int64_t t_ns = 0,
                            const TagsPosePrediction *pose = nullptr);
    const TagsRegionOptions &options() const { return opt_; }
    float search_decimate() const { return search_.options().quad_decimate; }
    // the predicted regions for this frame, by tag id (before merging); for tests and the bench
    std::map<int, TagsRegion> predict(int width, int height, int64_t t_ns, const TagsPosePrediction *pose,
                                      std::set<int> *wholly_inside = nullptr, int *from_pose = nullptr) const;
    void reset() { last_.clear(), have_last_ = false, since_search_ = 0, missed_by_search_.clear(); }

private:
    // second: a second one-thread detector, so that two small crops are detected at a time (null: one at a time)
    std::vector<TagsDetection> detect_regions(TagsDetector &one, TagsDetector &many, const uint8_t *gray, int width,
                                              int height, int stride, std::vector<TagsRegion> regions,
                                              TagsRegionResult &r, TagsDetector *second = nullptr);
    // the whole frame decimated, its finds (not in `known`) detected again in full-resolution crops
    std::vector<TagsDetection> search(TagsDetector &search, TagsDetector &one, TagsDetector &many, const uint8_t *gray,
                                      int width, int height, int stride, const std::vector<TagsDetection> &known,
                                      TagsRegionResult &r);
    void background();
    void refine(const uint8_t *gray, int width, int height, int stride, TagsRegionResult &r);
    TagsRegionOptions opt_;
    const Rig *rig_;
    const TagsCamera *cam_;
    TagsDetector full_;     // full resolution, one thread: the crops
    TagsDetector full_mt_;  // full resolution, all threads: the whole frame when regions cover most of it
    std::unique_ptr<TagsDetector> second_;  // with 2 threads or more: full resolution, one thread, the other crops
    std::unique_ptr<TagsCropThread> crop_thread_;  // ...on this thread
    TagsDetector search_;  // the decimated whole-frame search
    bool search_decimate_auto_;
    bool corner_refine_;
    std::vector<TagsDetection> last_;
    bool have_last_ = false;
    int64_t last_t_ns_ = 0;
    int since_search_ = 0;
    std::set<int> missed_by_search_;  // predicted but not found by the last search either: no new search for them
    // the background search: its own detectors (one detect at a time each), a copy of the frame, its finds
    std::unique_ptr<TagsDetector> bg_search_, bg_full_, bg_full_mt_;
    std::thread bg_;
    std::mutex bg_mu_;
    std::condition_variable bg_cv_;
    std::vector<uint8_t> bg_frame_;
    int bg_w_ = 0, bg_h_ = 0;
    bool bg_work_ = false, bg_busy_ = false, bg_ready_ = false, bg_stop_ = false;
    std::vector<TagsDetection> bg_found_;
};

}  // namespace rigsync
