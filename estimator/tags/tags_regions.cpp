// Detection where the tags are: predicted regions, crops at full resolution, the decimated whole-frame search.
//
// Why a crop gives the full frame's corners: libapriltag's threshold works on 4 x 4 px tiles counted from the
// image origin and looks one tile further each way; the segmentation, quad fit, edge refinement and decoding
// only look at a tag's own boundary and the pixels near it. A crop whose origin is on the tile grid (kAlign) and
// that leaves guard_px around the tag sees the same pixels, the same tiles and so the same quads, but libapriltag's
// quad fit still moves its corners by up to 0.05 px with the crop (float rounding of the shifted coordinates); the
// final corner refinement (tags_refine.cpp) on the whole frame's pixels makes them equal
// (tests/integration/test_tags_regions.py: <= 0.01 px).
#include "tags_regions.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <ctime>
#include <exception>
#include <functional>
#include <thread>

#include "tags_pose.hpp"

namespace rigsync
{

namespace
{
constexpr int kAlign = 8;  // crop origins on libapriltag's threshold tile grid (4 px), with room to spare

int floor_to(int v, int a)
{
    return v >= 0 ? v / a * a : -((-v + a - 1) / a * a);
}

TagsRegion box_of(const TagsDetection &d)
{
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto &c : d.corners_px) {
        x0 = std::min(x0, c[0]), x1 = std::max(x1, c[0]);
        y0 = std::min(y0, c[1]), y1 = std::max(y1, c[1]);
    }
    return {(int)std::floor(x0), (int)std::floor(y0), (int)std::ceil(x1) + 1, (int)std::ceil(y1) + 1};
}

// grown by `grow` px each way, origin on the tile grid, clipped to the frame; empty (area 0) when outside
TagsRegion grow_clip(double x0, double y0, double x1, double y1, double grow, int w, int h)
{
    TagsRegion r;
    r.x0 = std::max(0, floor_to((int)std::floor(x0 - grow), kAlign));
    r.y0 = std::max(0, floor_to((int)std::floor(y0 - grow), kAlign));
    r.x1 = std::min(w, (int)std::ceil(x1 + grow));
    r.y1 = std::min(h, (int)std::ceil(y1 + grow));
    if (r.x1 <= r.x0 || r.y1 <= r.y0)
        return {};
    return r;
}

bool overlap(const TagsRegion &a, const TagsRegion &b)
{
    return a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
}

// overlapping regions become their bounding box (until none overlap): a tag is never split between two crops
std::vector<TagsRegion> merge(std::vector<TagsRegion> rs)
{
    bool changed = true;
    while (changed) {
        changed = false;
        for (size_t i = 0; i < rs.size() && !changed; i++)
            for (size_t j = i + 1; j < rs.size() && !changed; j++)
                if (overlap(rs[i], rs[j])) {
                    rs[i] = {std::min(rs[i].x0, rs[j].x0), std::min(rs[i].y0, rs[j].y0), std::max(rs[i].x1, rs[j].x1),
                             std::max(rs[i].y1, rs[j].y1)};
                    rs.erase(rs.begin() + (long)j);
                    changed = true;
                }
    }
    return rs;
}

double tag_size_px(const TagsDetection &d)
{
    TagsRegion b = box_of(d);
    return std::max(b.x1 - b.x0, b.y1 - b.y0);
}

bool same_tag(const TagsDetection &a, const TagsDetection &b)
{
    const double dx = a.center_px[0] - b.center_px[0], dy = a.center_px[1] - b.center_px[1];
    const double tol = std::max(3.0, 0.25 * std::min(tag_size_px(a), tag_size_px(b)));
    return a.id == b.id && dx * dx + dy * dy <= tol * tol;
}

void sort_dets(std::vector<TagsDetection> &v)
{
    std::sort(v.begin(), v.end(), [](const TagsDetection &a, const TagsDetection &b) {
        return a.id != b.id ? a.id < b.id : a.center_px[0] < b.center_px[0];
    });
}

TagsDetectorOptions full_res(TagsDetectorOptions o, int threads)
{
    o.quad_decimate = 1.0f;
    if (threads > 0)
        o.nthreads = threads;
    return o;
}
}  // namespace

float tags_auto_search_decimate(int width, int height, int threads)
{
    threads = std::max(1, threads);
    for (int d = 1; d < 8; d++)
        if ((double)width / d * ((double)height / d) / threads <= kTagsSearchPxPerThread)
            return (float)d;
    return 8.0f;
}

double tags_thread_cpu_ms()
{
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

int tags_auto_threads()
{
    cpu_set_t set;
    int n = 0;
    if (sched_getaffinity(0, sizeof set, &set) == 0)
        n = CPU_COUNT(&set);
    if (n <= 0)
        n = (int)std::thread::hardware_concurrency();
    return std::min(8, std::max(1, n));
}

// The second crop thread, kept for the detector's life and woken for each frame: a thread made per frame starts
// behind every runnable task on a busy box (the scheduler places a new thread a slice late), a woken one does not.
class TagsCropThread
{
public:
    TagsCropThread() : t_([this] { loop(); }) {}
    ~TagsCropThread()
    {
        {
            std::lock_guard<std::mutex> lk(mu_);
            stop_ = true;
        }
        cv_.notify_all();
        t_.join();
    }
    TagsCropThread(const TagsCropThread &) = delete;
    TagsCropThread &operator=(const TagsCropThread &) = delete;
    void start(std::function<void()> job)
    {
        std::lock_guard<std::mutex> lk(mu_);
        job_ = std::move(job);
        done_ = false;
        cv_.notify_all();
    }
    // waits for the job started; what it threw is thrown here
    void wait()
    {
        std::unique_lock<std::mutex> lk(mu_);
        done_cv_.wait(lk, [&] { return done_; });
        if (failed_) {
            std::exception_ptr e = failed_;
            failed_ = nullptr;
            std::rethrow_exception(e);
        }
    }

private:
    void loop()
    {
        pthread_setname_np(pthread_self(), "tags-crops");
        std::unique_lock<std::mutex> lk(mu_);
        while (true) {
            cv_.wait(lk, [&] { return job_ || stop_; });
            if (stop_)
                return;
            std::function<void()> job = std::move(job_);
            job_ = nullptr;
            lk.unlock();
            std::exception_ptr e;
            try {
                job();
            } catch (...) {
                e = std::current_exception();
            }
            lk.lock();
            failed_ = e;
            done_ = true;
            done_cv_.notify_all();
        }
    }
    std::mutex mu_;
    std::condition_variable cv_, done_cv_;
    std::function<void()> job_;
    bool done_ = true, stop_ = false;
    std::exception_ptr failed_;
    std::thread t_;  // last: it starts once the members above are made
};

TagsRegionDetector::TagsRegionDetector(const TagsDetectorOptions &det_opt, const TagsRegionOptions &opt, const Rig *rig,
                                       const TagsCamera *cam)
    : opt_(opt), rig_(rig), cam_(cam), full_(full_res(det_opt, 1)), full_mt_(full_res(det_opt, 0)), search_(det_opt),
      search_decimate_auto_(opt.search_decimate <= 0.0f), corner_refine_(det_opt.corner_refine)
{
    if (opt_.enabled && det_opt.nthreads >= 2) {
        second_ = std::make_unique<TagsDetector>(full_res(det_opt, 1));
        crop_thread_ = std::make_unique<TagsCropThread>();
    }
    if (!search_decimate_auto_)
        search_.set_quad_decimate(opt.search_decimate);
    if (opt_.enabled && rig_ && search_decimate_auto_)
        search_.set_quad_decimate(
            tags_auto_search_decimate(rig_->camera.width_px, rig_->camera.height_px, det_opt.nthreads));
    if (opt_.enabled && opt_.async_search) {
        TagsDetectorOptions so = det_opt;
        so.quad_decimate = search_.options().quad_decimate;
        bg_search_ = std::make_unique<TagsDetector>(so);
        bg_full_ = std::make_unique<TagsDetector>(full_res(det_opt, 1));
        bg_full_mt_ = std::make_unique<TagsDetector>(full_res(det_opt, 0));
        bg_ = std::thread([this] { background(); });
    }
}

TagsRegionDetector::~TagsRegionDetector()
{
    if (bg_.joinable()) {
        {
            std::lock_guard<std::mutex> lk(bg_mu_);
            bg_stop_ = true;
        }
        bg_cv_.notify_all();
        bg_.join();
    }
}

// The background search: nice 10 (its libapriltag threads, made from it, inherit that), so the crops of the
// frames arriving meanwhile come first.
void TagsRegionDetector::background()
{
    setpriority(PRIO_PROCESS, (id_t)syscall(SYS_gettid), 10);
    pthread_setname_np(pthread_self(), "tags-search");  // its CPU apart in top and /proc (and its pool's, inherited)
    while (true) {
        std::unique_lock<std::mutex> lk(bg_mu_);
        bg_cv_.wait(lk, [&] { return bg_work_ || bg_stop_; });
        if (bg_stop_)
            return;
        bg_work_ = false;
        lk.unlock();
        TagsRegionResult r;
        std::vector<TagsDetection> found = search(*bg_search_, *bg_full_, *bg_full_mt_, bg_frame_.data(), bg_w_, bg_h_,
                                                  bg_w_, {}, r);
        lk.lock();
        bg_found_ = std::move(found);
        bg_ready_ = true;
        bg_busy_ = false;
    }
}

std::map<int, TagsRegion> TagsRegionDetector::predict(int w, int h, int64_t t_ns, const TagsPosePrediction *pose,
                                                      std::set<int> *inside, int *from_pose) const
{
    std::map<int, TagsRegion> out;
    auto add = [&](int id, const TagsRegion &r) {
        if (r.area() <= 0)
            return;
        auto it = out.find(id);
        if (it == out.end())
            out[id] = r;
        else
            it->second = {std::min(it->second.x0, r.x0), std::min(it->second.y0, r.y0), std::max(it->second.x1, r.x1),
                          std::max(it->second.y1, r.y1)};
    };
    // the last detections, where they were (a tag seen twice keeps both places)
    const bool fresh = have_last_ && (t_ns == 0 || last_t_ns_ == 0 ||
                                      std::llabs(t_ns - last_t_ns_) <= (int64_t)(opt_.max_age_s * 1e9));
    std::map<int, double> last_margin;  // the margin each tag seen last got
    if (fresh)
        for (const auto &d : last_) {
            TagsRegion b = box_of(d);
            const double m = std::max(opt_.margin_px, opt_.margin_frac * tag_size_px(d));
            add(d.id, grow_clip(b.x0, b.y0, b.x1, b.y1, m, w, h));
            last_margin[d.id] = std::max(last_margin[d.id], m);
            if (inside && b.x0 >= 1 && b.y0 >= 1 && b.x1 <= w - 1 && b.y1 <= h - 1)
                inside->insert(d.id);
        }
    // the mapped tags where the fused pose puts them
    if (pose && rig_ && cam_) {
        const RigCamera &c = rig_->camera;
        const Eigen::Matrix3d R_sb = pose->q_site_from_body.normalized().toRotationMatrix();
        const Eigen::Matrix3d R_sc = R_sb * c.q_body_from_cam.normalized().toRotationMatrix();
        const Eigen::Vector3d p_c = pose->p_body_in_site_m + R_sb * c.p_cam_in_body_m;
        for (const RigTag &t : rig_->tags.map) {
            const Eigen::Matrix3d R_st = t.q_site_from_tag.normalized().toRotationMatrix();
            if ((p_c - t.p_tag_in_site_m).dot(R_st.col(2)) <= 0)
                continue;  // its back to the camera
            double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300, zmin = 1e300;
            bool ok = true;
            for (int k = 0; k < 4 && ok; k++) {
                const Eigen::Vector3d X = R_sc.transpose() *
                                          (t.p_tag_in_site_m + R_st * tags_corner_in_tag(k, t.size_m) - p_c);
                if (!(X.z() > 0.05)) {
                    ok = false;
                    break;
                }
                // far outside the view a lens model folds back into the image: only near-view points are projected
                const double u = c.fx_px * X.x() / X.z() + c.cx_px, v = c.fy_px * X.y() / X.z() + c.cy_px;
                if (u < -0.5 * w || u > 1.5 * w || v < -0.5 * h || v > 1.5 * h) {
                    ok = false;
                    break;
                }
                const Eigen::Vector2d px = cam_->project(X);
                if (!px.allFinite())
                    ok = false;
                x0 = std::min(x0, px.x()), x1 = std::max(x1, px.x()), y0 = std::min(y0, px.y()),
                y1 = std::max(y1, px.y());
                zmin = std::min(zmin, X.z());
            }
            if (!ok)
                continue;
            const double f = std::max(c.fx_px, c.fy_px);
            const double m_pose = opt_.pose_sigmas * (pose->sigma_att_rad * f + pose->sigma_p_m * f / zmin);
            if (!(m_pose <= opt_.max_pose_margin_px))
                continue;
            // a tag seen last frame keeps that region unless the pose is the sharper prediction (its 3 sigmas in
            // the image under that region's margin): a wide pose box would only make the crop larger
            auto lm = last_margin.find(t.id);
            if (lm != last_margin.end() && m_pose >= lm->second)
                continue;
            const double m = std::max(opt_.margin_px, opt_.margin_frac * std::max(x1 - x0, y1 - y0)) + m_pose;
            add(t.id, grow_clip(x0, y0, x1, y1, m, w, h));
            if (from_pose && grow_clip(x0, y0, x1, y1, m, w, h).area() > 0)
                (*from_pose)++;
            if (inside && x0 >= 1 && y0 >= 1 && x1 <= w - 1 && y1 <= h - 1)
                inside->insert(t.id);
        }
    }
    return out;
}

std::vector<TagsDetection> TagsRegionDetector::detect_regions(TagsDetector &one, TagsDetector &many,
                                                              const uint8_t *gray, int w, int h, int stride,
                                                              std::vector<TagsRegion> regions, TagsRegionResult &r,
                                                              TagsDetector *second)
{
    regions = merge(std::move(regions));
    long total = 0;
    for (const auto &g : regions)
        total += g.area();
    // one crop's detections (frame coordinates), with `det` and its own redo of those near the crop's edge
    auto crop = [&](TagsDetector &det, TagsDetector &redo, const TagsRegion &g, std::vector<TagsDetection> &found,
                    int &ncrops, long &px) {
        ncrops++;
        px += g.area();
        std::vector<TagsDetection> ds = det.detect(gray + (size_t)g.y0 * stride + g.x0, g.x1 - g.x0, g.y1 - g.y0,
                                                   stride);
        for (auto &d : ds) {
            for (auto &c : d.corners_px)
                c[0] += g.x0, c[1] += g.y0;
            d.center_px[0] += g.x0, d.center_px[1] += g.y0;
            // too near its crop's edge (where the crop is not the frame's): the threshold and segmentation there
            // saw less than the full frame does; detect it again in a crop that leaves the guard around it
            const TagsRegion b = box_of(d);
            const double gp = opt_.guard_px;
            const bool near = (g.x0 > 0 && b.x0 - g.x0 < gp) || (g.y0 > 0 && b.y0 - g.y0 < gp) ||
                              (g.x1 < w && g.x1 - b.x1 < gp) || (g.y1 < h && g.y1 - b.y1 < gp);
            if (near) {
                const TagsRegion g2 = grow_clip(b.x0, b.y0, b.x1, b.y1,
                                                std::max(opt_.margin_px, opt_.margin_frac * tag_size_px(d)) + gp, w, h);
                ncrops++;
                px += g2.area();
                std::vector<TagsDetection> ds2 = redo.detect(gray + (size_t)g2.y0 * stride + g2.x0, g2.x1 - g2.x0,
                                                             g2.y1 - g2.y0, stride);
                for (auto &d2 : ds2) {
                    for (auto &c : d2.corners_px)
                        c[0] += g2.x0, c[1] += g2.y0;
                    d2.center_px[0] += g2.x0, d2.center_px[1] += g2.y0;
                    if (same_tag(d, d2)) {
                        d = d2;
                        break;
                    }
                }
            }
        }
        found = std::move(ds);
    };
    std::vector<std::vector<TagsDetection>> per(regions.size());
    int ncrops[2] = {0, 0};
    long px[2] = {0, 0};
    if (total >= opt_.crop_threads_px || !second || !crop_thread_ || regions.size() < 2) {
        // small crops on one thread: libapriltag's pool costs more than it gains there (README, Regions)
        TagsDetector &det = total < opt_.crop_threads_px ? one : many;
        for (size_t i = 0; i < regions.size(); i++)
            crop(det, one, regions[i], per[i], ncrops[0], px[0]);
    } else {
        // two crops at a time, each on one thread with its own detector (the larger crops first, each to the less
        // loaded side): the same crops with the same settings, so the same corners as one after the other
        std::vector<size_t> order(regions.size());
        for (size_t i = 0; i < order.size(); i++)
            order[i] = i;
        std::stable_sort(order.begin(), order.end(),
                         [&](size_t a, size_t b) { return regions[a].area() > regions[b].area(); });
        std::vector<size_t> side[2];
        long load[2] = {0, 0};
        for (size_t i : order) {
            const int k = load[1] < load[0];
            side[k].push_back(i);
            load[k] += regions[i].area();
        }
        double cpu_ms = 0.0;
        crop_thread_->start([&] {
            const double c0 = tags_thread_cpu_ms();
            for (size_t i : side[1])
                crop(*second, *second, regions[i], per[i], ncrops[1], px[1]);
            cpu_ms = tags_thread_cpu_ms() - c0;
        });
        try {
            for (size_t i : side[0])
                crop(one, one, regions[i], per[i], ncrops[0], px[0]);
        } catch (...) {
            try {
                crop_thread_->wait();
            } catch (...) {
            }
            throw;
        }
        crop_thread_->wait();
        r.crop_thread_cpu_ms += cpu_ms;
    }
    r.nregions += ncrops[0] + ncrops[1];
    r.region_px += px[0] + px[1];
    std::vector<TagsDetection> out;  // in the crops' order, a tag two crops saw once
    for (const auto &ds : per)
        for (const auto &d : ds) {
            bool dup = false;
            for (const auto &o : out)
                dup = dup || same_tag(o, d);
            if (!dup)
                out.push_back(d);
        }
    return out;
}

std::vector<TagsDetection> TagsRegionDetector::search(TagsDetector &search, TagsDetector &one, TagsDetector &many,
                                                      const uint8_t *gray, int w, int h, int stride,
                                                      const std::vector<TagsDetection> &known, TagsRegionResult &r)
{
    std::vector<TagsDetection> s = search.detect(gray, w, h, stride);
    r.region_px += (long)w * h;
    // a decimated search finds the tags; their corners come from full-resolution crops around them, so every
    // published corner is a full-resolution one
    std::vector<TagsDetection> fresh, out;
    std::vector<TagsRegion> around;
    for (const auto &d : s) {
        bool seen = false;
        for (const auto &o : known)
            seen = seen || same_tag(o, d);
        if (seen)
            continue;
        fresh.push_back(d);
        const TagsRegion b = box_of(d);
        around.push_back(grow_clip(b.x0, b.y0, b.x1, b.y1,
                                   std::max(opt_.margin_px, opt_.margin_frac * tag_size_px(d)) + opt_.guard_px, w, h));
    }
    if (search.options().quad_decimate <= 1.0f)
        return fresh;
    if (fresh.empty())
        return out;
    std::vector<TagsDetection> full = detect_regions(one, many, gray, w, h, stride, around, r);
    for (const auto &d : fresh) {
        const TagsDetection *best = &d;  // kept as the search found it if the crop does not see it
        for (const auto &f : full)
            if (same_tag(f, d))
                best = &f;
        bool dup = false;
        for (const auto &o : out)
            dup = dup || same_tag(o, *best);
        if (!dup)
            out.push_back(*best);
    }
    return out;
}

TagsRegionResult TagsRegionDetector::detect(const uint8_t *gray, int w, int h, int stride, int64_t t_ns,
                                            const TagsPosePrediction *pose)
{
    TagsRegionResult r;
    if (!gray || w <= 0 || h <= 0 || stride < w)
        return r;
    if (!opt_.enabled) {
        r.mode = "full";
        r.detections = search_.detect(gray, w, h, stride);
        r.from_search = (int)r.detections.size();
        refine(gray, w, h, stride, r);
        return r;
    }
    if (search_decimate_auto_ && !rig_)
        search_.set_quad_decimate(tags_auto_search_decimate(w, h, search_.options().nthreads));
    // a finished background search: the tags it found that are not tracked now are predicted where it saw them
    if (bg_.joinable()) {
        std::lock_guard<std::mutex> lk(bg_mu_);
        if (bg_ready_) {
            bg_ready_ = false;
            for (const auto &d : bg_found_) {
                bool tracked = false;
                for (const auto &o : last_)
                    tracked = tracked || o.id == d.id;
                if (!tracked)
                    last_.push_back(d), r.from_background++;
            }
        }
    }
    // every predicted tag is expected in its region (one cut by the frame's edge too: if the search does not find
    // it either, it waits for the next periodic search)
    const std::map<int, TagsRegion> pred = predict(w, h, t_ns, pose, nullptr, &r.pose_predicted);
    std::set<int> inside;
    for (const auto &kv : pred)
        inside.insert(kv.first);
    std::vector<TagsRegion> regions;
    long area = 0;
    for (const auto &kv : pred)
        regions.push_back(kv.second), area += kv.second.area();
    std::string reason;
    bool periodic_async = false;
    if (!have_last_)
        reason = "first frame";
    else if (pred.empty())
        reason = "no prediction";
    else if (since_search_ + 1 >= opt_.search_every) {
        if (bg_.joinable())
            periodic_async = true;
        else
            reason = "periodic";
    }
    std::vector<TagsDetection> dets;
    if (reason.empty()) {
        if (area > opt_.max_area_frac * w * h)
            regions = {{0, 0, w, h}};  // most of the frame: all of it
        dets = detect_regions(full_, full_mt_, gray, w, h, stride, regions, r, second_.get());
        r.from_regions = (int)dets.size();
        for (int id : inside) {
            bool found = false;
            for (const auto &d : dets)
                found = found || d.id == id;
            if (!found)
                r.missed.push_back(id);
        }
        int new_missed = 0;
        for (int id : r.missed)
            new_missed += !missed_by_search_.count(id);
        if (new_missed)
            reason = "missed " + std::to_string(new_missed);
        for (const auto &d : dets)
            missed_by_search_.erase(d.id);
    }
    if (!reason.empty()) {
        r.mode = "search";
        r.search_reason = reason;
        std::vector<TagsDetection> more = search(search_, full_, full_mt_, gray, w, h, stride, dets, r);
        for (auto &d : more)
            dets.push_back(d), r.from_search++;
        missed_by_search_.clear();
        for (int id : inside) {
            bool found = false;
            for (const auto &d : dets)
                found = found || d.id == id;
            if (!found)
                missed_by_search_.insert(id);
        }
        since_search_ = 0;
    } else {
        r.mode = "regions";
        since_search_++;
        if (periodic_async) {
            std::lock_guard<std::mutex> lk(bg_mu_);
            if (!bg_busy_) {  // the copy is the frame's only cost here; a search still running is let finish
                bg_frame_.resize((size_t)w * h);
                for (int y = 0; y < h; y++)
                    std::copy(gray + (size_t)y * stride, gray + (size_t)y * stride + w,
                              bg_frame_.begin() + (long)y * w);
                bg_w_ = w, bg_h_ = h;
                bg_search_->set_quad_decimate(search_.options().quad_decimate);  // idle: safe to set
                bg_work_ = bg_busy_ = true;
                bg_cv_.notify_all();
                r.search_started = true;
                since_search_ = 0;
            }
        }
    }
    r.detections = std::move(dets);
    refine(gray, w, h, stride, r);
    last_ = r.detections;
    have_last_ = true;
    last_t_ns_ = t_ns;
    return r;
}

// every detection, in every mode, by the same refinement on the whole frame's pixels: its corners depend on the
// image near the tag's edges only, not on the crop or decimation libapriltag saw
void TagsRegionDetector::refine(const uint8_t *gray, int w, int h, int stride, TagsRegionResult &r)
{
    if (corner_refine_) {
        const double c0 = tags_thread_cpu_ms();
        for (auto &d : r.detections) {
            const TagsRefineStats st = tags_refine_corners(gray, w, h, stride, d);
            r.refined += st.refined;
            r.refine_kept += !st.refined;
            r.refine_iterations_max = std::max(r.refine_iterations_max, st.iterations);
        }
        r.refine_cpu_ms = tags_thread_cpu_ms() - c0;
    }
    sort_dets(r.detections);
}

}  // namespace rigsync
