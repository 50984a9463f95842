// rigsync-tags: CAMERA frames -> AprilTag detections on TAGS and camera fixes on FIX; or offline on image files.
#include <lcm/lcm-cpp.hpp>

#include <opencv2/imgcodecs.hpp>

#include <pthread.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "rigsync/camera_fix_t.hpp"
#include "rigsync/health_t.hpp"
#include "rigsync/image_t.hpp"
#include "rigsync/pose_t.hpp"
#include "rigsync/tag_detections_t.hpp"
#include "lcm_codec.hpp"
#include "rs_cxx_service.hpp"
#include "tags_image.hpp"
#include "tags_pipeline.hpp"
#include "tags_pose_msg.hpp"

using namespace rigsync;

namespace {

struct Args {
    std::string rig_path;
    std::string lcm_url;
    std::string in_channel = "CAMERA";
    std::string tags_channel = "TAGS";
    std::string fix_channel = "FIX";
    std::string pose_channel = "POSE";
    double prior_max_age_s = 0.5;
    std::vector<std::string> images;
    std::vector<std::string> bench;
    TagsDetectorOptions det;
    TagsRegionOptions regions;
    int regions_set = -1;  // --regions as given, -1: the mode's default (live 1, offline 0)
    int background_set = -1;  // --search-background as given, -1: live 1, offline 0
    bool decimate_set = false;
    TagsFixOptions fix;
    int repeat = 1;
    bool check = false;
};

// 0: run, 1: run with --family given; otherwise 100 + the exit code (after --help / --version, or 2 when bad)
int parse_args(int argc, char **argv, Args &a)
{
    bool family_set = false;
    service::Cli cli(
        "rigsync-tags",
        "usage: rigsync-tags [--rig RIG.yaml] [--lcm URL] [options]\n"
        "       rigsync-tags [--rig RIG.yaml] [options] --images FILE... (offline: one JSON line per file)\n"
        "       rigsync-tags [--rig RIG.yaml] [options] --bench FILE... (full frame vs regions)",
        "CAMERA frames (image_t) -> AprilTag detections on TAGS and camera fixes on FIX.");
    cli.string("rig", "FILE", "camera model, extrinsics and tag map (without it: detections only)", &a.rig_path);
    cli.channel("camera", &a.in_channel, "frames in (image_t)");
    cli.channel("tags", &a.tags_channel, "detections out (tag_detections_t)");
    cli.channel("fix", &a.fix_channel, "camera fixes out (camera_fix_t)");
    cli.channel("pose", &a.pose_channel, "fused pose in (pose_t): its attitude chooses between a lone tag's two poses");
    cli.value("prior-max-age-s", "S", "use a POSE only this close to the frame's instant (default 0.5)",
              cli.number("prior-max-age-s", 0, 60, [&](double v) { a.prior_max_age_s = v; }));
    cli.alias("in", "camera-channel");
    cli.alias("tags", "tags-channel");
    cli.alias("fix", "fix-channel");
    cli.alias("pose", "pose-channel");
    cli.value("family", "NAME", "tag family (default: the rig's, else tag36h11)", [&](const std::string &v) {
        a.det.family = v;
        family_set = true;
        return true;
    });
    cli.value("regions", "0|1",
              "detect in the tags' predicted regions at full resolution, the whole frame decimated every "
              "--search-every frames or when a predicted tag is not found (default 1 live, 0 with --images)",
              cli.number("regions", 0, 1, [&](double v) { a.regions_set = v != 0; }));
    cli.value("search-every", "N", "with regions: a whole-frame search every N frames (default 50)",
              cli.number("search-every", 1, 1e6, [&](double v) { a.regions.search_every = (int)v; }));
    cli.value("search-background", "0|1",
              "with regions: the periodic search on a copy of the frame in a background thread (nice 10), its "
              "finds tracked from the next frame on, so it never holds up a frame (default 1 live, 0 offline)",
              cli.number("search-background", 0, 1, [&](double v) { a.background_set = v != 0; }));
    cli.value("region-margin-px", "X", "with regions: margin around a predicted tag, px (default 24, or half its size)",
              cli.number("region-margin-px", 4, 1e4, [&](double v) { a.regions.margin_px = v; }));
    cli.value("quad-decimate", "X",
              "decimation of a whole-frame detection: without regions every frame's (default 1 = full resolution); "
              "with regions the search's (default: the smallest whole d with (width/d)(height/d)/threads <= 0.7 Mpx, "
              "2452x2056 on 2 threads: 2); region crops are always at full resolution",
              cli.number("quad-decimate", 1, 8, [&](double v) {
                  a.det.quad_decimate = (float)v;
                  a.decimate_set = true;
              }));
    cli.value("quad-sigma", "X", "blur before the quad search, px (default 0)",
              cli.number("quad-sigma", 0, 10, [&](double v) { a.det.quad_sigma = (float)v; }));
    cli.value("threads", "N", "detector threads (default: the CPUs this process may use, at most 8)",
              cli.number("threads", 1, 64, [&](double v) { a.det.nthreads = (int)v; }));
    cli.value("refine-edges", "0|1", "snap quad edges to gradients (default 1)",
              cli.number("refine-edges", 0, 1, [&](double v) { a.det.refine_edges = v != 0; }));
    cli.value("corner-refine", "0|1",
              "after libapriltag, each tag's corners from its four edges fitted to the full-resolution frame's "
              "gradients, so a region crop gives the whole frame's corners (default 1; 0: libapriltag's)",
              cli.number("corner-refine", 0, 1, [&](double v) { a.det.corner_refine = v != 0; }));
    cli.value("decode-sharpening", "X", "(default 0.25)",
              cli.number("decode-sharpening", 0, 10, [&](double v) { a.det.decode_sharpening = v; }));
    cli.value("max-hamming", "N", "bits corrected (default 2)",
              cli.number("max-hamming", 0, 3, [&](double v) { a.det.max_hamming = (int)v; }));
    cli.value("min-margin", "X", "drop detections with a lower decision margin (default 0)",
              cli.number("min-margin", 0, 1e6, [&](double v) { a.det.min_decision_margin = (float)v; }));
    cli.value("max-reproj-px", "X", "reject fixes reprojecting worse (default 4)",
              cli.number("max-reproj-px", 0, 1e6, [&](double v) { a.fix.max_reproj_rms_px = v; }));
    cli.value("pixel-noise-px", "X", "corner 1-sigma for the covariance (default: the rig's)",
              cli.number("pixel-noise-px", 1e-6, 1e3, [&](double v) { a.fix.pixel_noise_px = v; }));
    cli.value("single-tag-noise-scale", "X", "corner sigma factor for a fix from one tag (default 2)",
              cli.number("single-tag-noise-scale", 1, 100, [&](double v) { a.fix.single_tag_noise_scale = v; }));
    cli.value("repeat", "N", "offline: detect each image N times (timing)",
              cli.number("repeat", 1, 1e6, [&](double v) { a.repeat = (int)v; }));
    cli.list("images", "FILE", "offline: run on these image files, print one JSON line each", &a.images);
    cli.list("bench", "FILE",
             "offline: these frames as one camera's sequence, each detected whole at full resolution and by "
             "regions in the same run (--repeat N: each frame N times in a row); per-frame times and the corner "
             "and fix differences, then a summary with the load average",
             &a.bench);
    const service::Cli::Result r = cli.parse(argc, argv);
    if (r == service::Cli::exit_ok)
        return 100;
    if (r == service::Cli::exit_usage)
        return 102;
    a.lcm_url = cli.lcm_url;
    a.check = cli.check_config;
    return family_set ? 1 : 0;
}

void json_q(std::string &s, const Eigen::Quaterniond &q)
{
    char b[160];
    std::snprintf(b, sizeof b, "[%.9f, %.9f, %.9f, %.9f]", q.w(), q.x(), q.y(), q.z());
    s += b;
}
void json_v(std::string &s, const double *v, int n)
{
    s += "[";
    char b[40];
    for (int i = 0; i < n; i++) {
        std::snprintf(b, sizeof b, "%s%.9g", i ? ", " : "", v[i]);
        s += b;
    }
    s += "]";
}
std::string json_escape(const std::string &in)
{
    std::string o;
    for (char c : in) {
        if (c == '"' || c == '\\') o += '\\';
        if ((unsigned char)c < 0x20) continue;
        o += c;
    }
    return o;
}

std::string result_json(const std::string &file, const TagsFrameResult &r, double detect_ms_min)
{
    std::string s = "{\"file\": \"" + json_escape(file) + "\", ";
    char b[256];
    std::snprintf(b, sizeof b, "\"detect_ms\": %.3f, \"detect_ms_min\": %.3f, \"solve_ms\": %.3f, ", r.detect_ms,
                  detect_ms_min, r.solve_ms);
    s += b;
    const auto &g = r.regions;
    std::snprintf(b, sizeof b,
                  "\"mode\": \"%s\", \"search_reason\": \"%s\", \"nregions\": %d, \"region_px\": %ld, "
                  "\"from_regions\": %d, \"from_search\": %d, \"refined\": %d, \"refine_kept\": %d, "
                  "\"refine_iterations_max\": %d, \"refine_cpu_ms\": %.3f, \"missed\": ",
                  g.mode.c_str(), g.search_reason.c_str(), g.nregions, g.region_px, g.from_regions, g.from_search,
                  g.refined, g.refine_kept, g.refine_iterations_max, g.refine_cpu_ms);
    s += b;
    std::vector<double> missed(g.missed.begin(), g.missed.end());
    json_v(s, missed.data(), (int)missed.size());
    s += ", \"detections\": [";
    for (size_t i = 0; i < r.detections.size(); i++) {
        const auto &d = r.detections[i];
        std::snprintf(b, sizeof b, "%s{\"id\": %d, \"hamming\": %d, \"margin\": %.3f, \"corners_px\": [", i ? ", " : "",
                      d.id, d.hamming, d.decision_margin);
        s += b;
        for (int k = 0; k < 4; k++) {
            std::snprintf(b, sizeof b, "%s[%.4f, %.4f]", k ? ", " : "", d.corners_px[k][0], d.corners_px[k][1]);
            s += b;
        }
        s += "]";
        const auto &p = r.tag_poses[i];
        if (p.ok) {
            s += ", \"p_tag_in_cam_m\": ";
            json_v(s, p.p_tag_in_cam_m.data(), 3);
            s += ", \"q_cam_from_tag\": ";
            json_q(s, p.q_cam_from_tag);
        }
        s += "}";
    }
    s += "], \"fix\": ";
    if (r.fix.ok) {
        const auto &f = r.fix;
        s += "{\"p_body_m\": ";
        json_v(s, f.p_body_in_site_m.data(), 3);
        s += ", \"q_site_from_body\": ";
        json_q(s, f.q_site_from_body);
        s += ", \"p_cam_m\": ";
        json_v(s, f.p_cam_in_site_m.data(), 3);
        s += ", \"q_site_from_cam\": ";
        json_q(s, f.q_site_from_cam);
        Eigen::Matrix3d cp = f.cov_p_body_m2.transpose();  // row-major out
        Eigen::Matrix3d ca = f.cov_att_rad2.transpose();
        s += ", \"cov_p_m2\": ";
        json_v(s, cp.data(), 9);
        s += ", \"cov_att_rad2\": ";
        json_v(s, ca.data(), 9);
        std::snprintf(b, sizeof b,
                      ", \"reproj_rms_px\": %.4f, \"npoints\": %d, \"ambiguous\": %s, \"resolved_by_prior\": %s, "
                      "\"tag_ids\": ",
                      f.reproj_rms_px, f.npoints, f.ambiguous ? "true" : "false", f.resolved_by_prior ? "true" : "false");
        s += b;
        std::vector<double> ids(f.tag_ids.begin(), f.tag_ids.end());
        json_v(s, ids.data(), (int)ids.size());
        s += "}";
    } else {
        s += "null, \"why\": \"" + json_escape(r.fix.why) + "\"";
    }
    s += "}";
    return s;
}

// an image file as 8-bit gray; empty (the error printed) when it cannot be read
cv::Mat read_gray(const std::string &f)
{
    cv::Mat m = cv::imread(f, cv::IMREAD_GRAYSCALE);
    if (m.empty())
        std::fprintf(stderr, "rigsync-tags: %s: cannot read the image\n", f.c_str());
    return m;
}

int run_offline(TagsPipeline &pipe, const Args &a)
{
    int bad = 0;
    for (const auto &f : a.images) {
        cv::Mat m = read_gray(f);
        if (m.empty()) {
            bad++;
            continue;
        }
        TagsFrameResult r;
        double best = 1e300;
        for (int k = 0; k < a.repeat; k++) {
            r = pipe.process(m.data, m.cols, m.rows, (int)m.step);
            best = std::min(best, r.detect_ms);
        }
        std::printf("%s\n", result_json(f, r, best).c_str());
        if (r.wrong_size) {
            std::fprintf(stderr, "rigsync-tags: %s: %s\n", f.c_str(), r.fix.why.c_str());
            bad++;
        }
        std::fflush(stdout);
    }
    return bad ? 1 : 0;
}

double median(std::vector<double> v)
{
    if (v.empty())
        return NAN;
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double quat_angle_deg(const Eigen::Quaterniond &a, const Eigen::Quaterniond &b)
{
    return a.angularDistance(b) * 180.0 / M_PI;
}

// --bench: the frames as one camera's sequence, each detected whole at full resolution (the baseline) and by
// regions, in the same run; per-frame lines, then a summary (text and one JSON line starting with {"bench")
int run_bench(const Args &a, const std::optional<Rig> &rig)
{
    TagsDetectorOptions det = a.det;
    det.quad_decimate = 1.0f;
    TagsRegionOptions ro = a.regions;
    ro.enabled = true;
    if (a.decimate_set)
        ro.search_decimate = a.det.quad_decimate;
    TagsPipeline full(det, rig, a.fix), reg(det, rig, a.fix, ro);
    double load0[3] = {NAN, NAN, NAN}, load1[3] = {NAN, NAN, NAN};
    getloadavg(load0, 3);
    std::vector<double> t_full, t_reg, t_reg_only, t_search;
    double corner_max = 0, dpos_max = 0, datt_max = 0;
    int frames = 0, missing = 0, extra = 0, fix_mismatch = 0, fixes_compared = 0, bad = 0;
    long px_sum = 0;
    std::printf("%5s %-28s %9s %9s %-8s %4s %9s %5s %5s %10s %9s %9s\n", "frame", "file", "full ms", "region ms",
                "mode", "crop", "crop kpx", "tags", "tags", "corner px", "fix mm", "fix deg");
    for (const auto &f : a.bench) {
        cv::Mat m = read_gray(f);
        if (m.empty()) {
            bad++;
            continue;
        }
        for (int k = 0; k < a.repeat; k++) {
            TagsFrameResult rf = full.process(m.data, m.cols, m.rows, (int)m.step);
            TagsFrameResult rr = reg.process(m.data, m.cols, m.rows, (int)m.step);
            if (rf.wrong_size) {
                std::fprintf(stderr, "rigsync-tags: %s: %s\n", f.c_str(), rf.fix.why.c_str());
                bad++;
                break;
            }
            double cmax = 0;
            for (const auto &d : rf.detections) {
                const TagsDetection *best = nullptr;
                for (const auto &e : rr.detections)
                    if (e.id == d.id &&
                        std::hypot(e.center_px[0] - d.center_px[0], e.center_px[1] - d.center_px[1]) < 3)
                        best = &e;
                if (!best) {
                    missing++;
                    continue;
                }
                for (int c = 0; c < 4; c++)
                    cmax = std::max(cmax, std::hypot(best->corners_px[c][0] - d.corners_px[c][0],
                                                     best->corners_px[c][1] - d.corners_px[c][1]));
            }
            if (rr.detections.size() + missing > rf.detections.size())
                extra += (int)(rr.detections.size() + missing - rf.detections.size());
            corner_max = std::max(corner_max, cmax);
            char fixs[64] = "-", atts[64] = "-";
            if (rf.fix.ok != rr.fix.ok) {
                fix_mismatch++;
                std::snprintf(fixs, sizeof fixs, "%s", rf.fix.ok ? "lost" : "extra");
            } else if (rf.fix.ok) {
                const double dp = 1000 * (rf.fix.p_body_in_site_m - rr.fix.p_body_in_site_m).norm();
                const double da = quat_angle_deg(rf.fix.q_site_from_body, rr.fix.q_site_from_body);
                dpos_max = std::max(dpos_max, dp), datt_max = std::max(datt_max, da);
                fixes_compared++;
                std::snprintf(fixs, sizeof fixs, "%.2g", dp);
                std::snprintf(atts, sizeof atts, "%.2g", da);
            }
            t_full.push_back(rf.detect_ms);
            t_reg.push_back(rr.detect_ms);
            (rr.regions.mode == "regions" ? t_reg_only : t_search).push_back(rr.detect_ms);
            px_sum += rr.regions.region_px;
            std::string name = f.size() > 28 ? "..." + f.substr(f.size() - 25) : f;
            std::printf("%5d %-28s %9.1f %9.1f %-8s %4d %9.0f %5zu %5zu %10.2g %9s %9s\n", frames, name.c_str(),
                        rf.detect_ms, rr.detect_ms, rr.regions.mode.c_str(), rr.regions.nregions,
                        rr.regions.region_px / 1e3, rf.detections.size(), rr.detections.size(), cmax, fixs, atts);
            frames++;
        }
    }
    getloadavg(load1, 3);
    const double mf = median(t_full), mr = median(t_reg);
    std::printf("\n%d frames, %d threads (%d CPUs usable), search decimate %g every %d frames; load average %.2f at "
                "the start, %.2f at the end\n",
                frames, det.nthreads, tags_auto_threads(), reg.regions().search_decimate(), ro.search_every, load0[0],
                load1[0]);
    std::printf("full frame (full resolution): median %.1f ms, max %.1f ms\n", mf,
                t_full.empty() ? NAN : *std::max_element(t_full.begin(), t_full.end()));
    std::printf("regions: median %.1f ms (%.1fx faster), max %.1f ms; %zu frames by regions only (median %.1f ms), "
                "%zu with a search (median %.1f ms)\n",
                mr, mf / mr, t_reg.empty() ? NAN : *std::max_element(t_reg.begin(), t_reg.end()), t_reg_only.size(),
                median(t_reg_only), t_search.size(), median(t_search));
    std::printf("same frame, regions vs full: corners max %.3g px, %d tags missing, %d extra; fixes %d compared, "
                "position max %.3g mm, attitude max %.3g deg, %d with a fix one way only\n",
                corner_max, missing, extra, fixes_compared, dpos_max, datt_max, fix_mismatch);
    std::printf("{\"bench\": {\"frames\": %d, \"threads\": %d, \"search_decimate\": %g, \"load_start\": %.2f, "
                "\"load_end\": %.2f, \"full_ms_median\": %.3f, \"regions_ms_median\": %.3f, "
                "\"regions_only_ms_median\": %.3f, \"search_frames\": %zu, \"search_ms_median\": %.3f, "
                "\"corner_max_px\": %.6g, \"missing\": %d, \"extra\": %d, \"fixes_compared\": %d, "
                "\"pos_max_mm\": %.6g, \"att_max_deg\": %.6g, \"fix_mismatch\": %d, \"crop_px_mean\": %.0f}}\n",
                frames, det.nthreads, reg.regions().search_decimate(), load0[0], load1[0], mf, mr, median(t_reg_only),
                t_search.size(), median(t_search), corner_max, missing, extra, fixes_compared, dpos_max, datt_max,
                fix_mismatch, frames ? (double)px_sum / frames : 0.0);
    return bad ? 1 : 0;
}

void copy_header(header_t &dst, const header_t &src, int64_t seq)
{
    dst = src;
    dst.seq = seq;
}

// The live service: a one-slot mailbox between the LCM thread and the detection worker, so a frame that
// arrives while detection is busy replaces the waiting one (counted as skipped) instead of queueing.
class TagsService {
public:
    TagsService(lcm::LCM &lcm, TagsPipeline &pipe, const Args &a, service::Service &svc)
        : lcm_(lcm), pipe_(pipe), a_(a), svc_(svc)
    {
    }

    // CAMERA: any bytes; a message that is not exactly one well-formed image_t is counted as malformed
    void on_frame(const lcm::ReceiveBuffer *rbuf, const std::string &)
    {
        image_t decoded;
        if (!codec::decode_guarded(decoded, rbuf->data, (int)rbuf->data_size)) {
            svc_.count_malformed();
            return;
        }
        const image_t *msg = &decoded;
        std::lock_guard<std::mutex> lk(mu_);
        received_++;
        // frames that never reached us (the camera's seq jumped): lost on the bus, not skipped here
        if (last_image_seq_ >= 0 && msg->header.seq > last_image_seq_ + 1)
            dropped_ += msg->header.seq - last_image_seq_ - 1;
        last_image_seq_ = msg->header.seq;
        last_sync_ = msg->header.sync;
        if (pending_) skipped_++;
        pending_ = std::move(decoded);
        cv_.notify_one();
    }

    // POSE: the newest fused attitudes, for the frame's instant
    void on_pose(const lcm::ReceiveBuffer *rbuf, const std::string &)
    {
        Pose q;
        const int r = tags_fused_pose_from_lcm(rbuf->data, (int)rbuf->data_size, q);
        if (r == TAGS_POSE_MALFORMED)
            svc_.count_malformed();
        if (r != TAGS_POSE_OK)
            return;
        std::lock_guard<std::mutex> lk(mu_);
        poses_.push_back(q);
        while (poses_.size() > 4096) poses_.pop_front();
    }

    // the fused attitude nearest the frame's instant, when one is within prior_max_age_s; and its pose for the
    // regions (position carried to the frame's instant by its velocity), when it has a position
    bool prior_at(int64_t t_ns, TagsAttitudePrior &out, TagsPosePrediction *pose = nullptr, bool *have_pose = nullptr)
    {
        std::lock_guard<std::mutex> lk(mu_);
        const Pose *best = nullptr;
        for (const auto &p : poses_)
            if (!best || std::llabs(p.t_ns - t_ns) < std::llabs(best->t_ns - t_ns)) best = &p;
        if (!best || std::llabs(best->t_ns - t_ns) > (int64_t)(a_.prior_max_age_s * 1e9)) return false;
        out.q_site_from_body = best->q;
        out.sigma_rad = best->sigma_rad;
        if (pose && have_pose && best->sigma_p_m >= 0) {
            const double dt = (double)(t_ns - best->t_ns) * 1e-9;
            pose->p_body_in_site_m = best->p + best->v * dt;
            pose->q_site_from_body = best->q;
            pose->sigma_p_m = best->sigma_p_m;
            pose->sigma_att_rad = best->sigma_rad;
            *have_pose = true;
        }
        return true;
    }

    void worker()
    {
        int64_t tags_seq = 0, fix_seq = 0;
        while (true) {
            image_t img;
            {
                std::unique_lock<std::mutex> lk(mu_);
                cv_.wait(lk, [&] { return pending_.has_value() || stop_; });
                if (stop_) return;
                img = std::move(*pending_);
                pending_.reset();
            }
            cv::Mat gray;
            std::string why;
            if (!tags_image_to_gray(img, gray, why)) {
                std::lock_guard<std::mutex> lk(mu_);
                errors_++;
                last_error_ = why;
                continue;
            }
            TagsAttitudePrior prior;
            TagsPosePrediction pose;
            bool have_pose = false;
            const bool have_prior = prior_at(img.header.t_ns, prior, &pose, &have_pose);
            TagsFrameResult r = pipe_.process(gray.data, gray.cols, gray.rows, (int)gray.step,
                                              have_prior ? &prior : nullptr, img.header.t_ns,
                                              have_pose ? &pose : nullptr);
            if (r.wrong_size) {  // the rig's intrinsics do not hold for it: no detections, no fix
                std::lock_guard<std::mutex> lk(mu_);
                errors_++;
                wrong_size_++;
                last_error_ = r.fix.why;
                continue;
            }
            tag_detections_t td;
            copy_header(td.header, img.header, tags_seq++);
            td.image_seq = img.header.seq;
            td.family = pipe_.detector_options().family;
            td.detect_ms = (float)r.detect_ms;
            {
                std::lock_guard<std::mutex> lk(mu_);
                td.skipped_frames = skipped_;
            }
            td.ndetections = (int32_t)r.detections.size();
            for (size_t i = 0; i < r.detections.size(); i++) {
                const auto &d = r.detections[i];
                tag_detection_t o{};
                o.id = d.id;
                for (int k = 0; k < 4; k++) {
                    o.corners_px[k][0] = d.corners_px[k][0];
                    o.corners_px[k][1] = d.corners_px[k][1];
                }
                o.center_px[0] = d.center_px[0];
                o.center_px[1] = d.center_px[1];
                o.decision_margin = d.decision_margin;
                o.hamming = d.hamming;
                const auto &p = r.tag_poses[i];
                o.has_pose = p.ok;
                for (int k = 0; k < 3; k++) o.p_tag_in_cam_m[k] = p.ok ? p.p_tag_in_cam_m[k] : 0.0;
                o.q_cam_from_tag[0] = p.ok ? p.q_cam_from_tag.w() : 1.0;
                o.q_cam_from_tag[1] = p.ok ? p.q_cam_from_tag.x() : 0.0;
                o.q_cam_from_tag[2] = p.ok ? p.q_cam_from_tag.y() : 0.0;
                o.q_cam_from_tag[3] = p.ok ? p.q_cam_from_tag.z() : 0.0;
                td.detections.push_back(o);
            }
            {
                std::lock_guard<std::mutex> lk(pub_mu_);
                lcm_.publish(a_.tags_channel, &td);
            }
            if (r.fix.ok) {
                camera_fix_t f{};
                copy_header(f.header, img.header, fix_seq++);  // t_ns stays the frame's instant
                const auto &x = r.fix;
                for (int k = 0; k < 3; k++) f.p_body_m[k] = x.p_body_in_site_m[k];
                for (int i = 0; i < 3; i++)
                    for (int j = 0; j < 3; j++) {
                        f.cov_p_m2[3 * i + j] = x.cov_p_body_m2(i, j);
                        f.cov_att_rad2[3 * i + j] = x.cov_att_rad2(i, j);
                    }
                f.has_attitude = 1;
                f.q_site_from_body[0] = x.q_site_from_body.w();
                f.q_site_from_body[1] = x.q_site_from_body.x();
                f.q_site_from_body[2] = x.q_site_from_body.y();
                f.q_site_from_body[3] = x.q_site_from_body.z();
                f.reproj_rms_px = x.reproj_rms_px;
                f.ntags = (int32_t)x.tag_ids.size();
                f.tag_ids = x.tag_ids;
                std::lock_guard<std::mutex> lk(pub_mu_);
                lcm_.publish(a_.fix_channel, &f);
            }
            std::lock_guard<std::mutex> lk(mu_);
            processed_++;
            if (r.fix.ok) fixes_++;
            if (r.fix.ok && r.fix.ambiguous) ambiguous_++;
            if (r.fix.ok && r.fix.resolved_by_prior) resolved_++;
            if (!r.fix.ok && !r.detections.empty())
                no_fix_++;  // tags seen, no fix (was: every unresolved fix)
            detect_ms_sum_ += r.detect_ms;
            detect_ms_max_ = std::max(detect_ms_max_, r.detect_ms);
            if (r.regions.mode == "regions")
                frames_regions_++;
            else if (r.regions.mode == "search")
                frames_search_++;
            else
                frames_full_++;
            if (r.regions.search_reason.rfind("missed", 0) == 0)
                searches_missed_++;
            if (r.regions.search_started)
                searches_background_++;
            if (r.regions.pose_predicted > 0)
                frames_pose_predicted_++;
            detect_cpu_ms_sum_ += r.detect_cpu_ms;
            tags_regions_ += r.regions.from_regions;
            tags_search_ += r.regions.from_search;
        }
    }

    void stop()
    {
        {
            std::lock_guard<std::mutex> lk(mu_);
            stop_ = true;
        }
        cv_.notify_all();
    }

    std::mutex &publish_mutex() { return pub_mu_; }

    // HEALTH's fields (the helper stamps, numbers and publishes it under publish_mutex())
    void fill_health(health_t &h)
    {
        std::lock_guard<std::mutex> lk(mu_);
        h.header.sync = header_t::SYNC_FREE;
        h.channel = a_.tags_channel;
        h.device = a_.in_channel;
        h.connected = received_ > 0;
        h.samples = processed_;
        h.errors = errors_;
        h.skipped = skipped_;
        h.dropped = dropped_;
        h.sync = last_sync_;  // no time base of its own: the state of the frames' stamps it passes on
        char st[256];
        std::snprintf(st, sizeof st,
                      "frames %lld (regions %lld, searched %lld, whole %lld), fixes %lld, skipped %lld, lost %lld, "
                      "detect mean %.1f ms max %.1f ms%s%s",
                      (long long)processed_, (long long)frames_regions_, (long long)frames_search_,
                      (long long)frames_full_, (long long)fixes_, (long long)skipped_, (long long)dropped_,
                      processed_ ? detect_ms_sum_ / processed_ : 0.0, detect_ms_max_,
                      last_error_.empty() ? "" : ", last error: ", last_error_.c_str());
        h.status = st;
        // frames_regions: detected in their tags' regions only; frames_searched: with a whole-frame search
        // (searches_missed of them because a predicted tag was not in its region); frames_whole: regions off;
        // tags_from_regions / tags_from_search: detections each way; searches_background: periodic searches
        // started in the background; frames_pose_predicted: frames whose regions the fused pose predicted too;
        // detect_cpu_us_mean: the detecting threads' CPU time (the worker's and the second crop thread's; the
        // search's pool threads not counted)
        const char *names[] = {"received",
                               "fixes",
                               "frames_without_fix",
                               "detect_ms_mean",
                               "detect_ms_max",
                               "wrong_size",
                               "fixes_ambiguous",
                               "fixes_resolved_by_pose",
                               "frames_regions",
                               "frames_searched",
                               "searches_missed",
                               "frames_whole",
                               "tags_from_regions",
                               "tags_from_search",
                               "searches_background",
                               "frames_pose_predicted",
                               "detect_cpu_us_mean"};
        int64_t vals[] = {received_,
                          fixes_,
                          no_fix_,
                          (int64_t)(processed_ ? detect_ms_sum_ / processed_ : 0),
                          (int64_t)detect_ms_max_,
                          wrong_size_,
                          ambiguous_,
                          resolved_,
                          frames_regions_,
                          frames_search_,
                          searches_missed_,
                          frames_full_,
                          tags_regions_,
                          tags_search_,
                          searches_background_,
                          frames_pose_predicted_,
                          (int64_t)(processed_ ? 1000 * detect_cpu_ms_sum_ / processed_ : 0)};
        for (size_t i = 0; i < sizeof vals / sizeof vals[0]; i++) {
            h.extra_names.push_back(names[i]);
            h.extra_values.push_back(vals[i]);
        }
    }

private:
    lcm::LCM &lcm_;
    TagsPipeline &pipe_;
    const Args &a_;
    service::Service &svc_;
    bool stop_ = false;
    std::mutex mu_, pub_mu_;
    std::condition_variable cv_;
    std::optional<image_t> pending_;
    int64_t received_ = 0, processed_ = 0, skipped_ = 0, errors_ = 0, fixes_ = 0, no_fix_ = 0, dropped_ = 0;
    int64_t last_image_seq_ = -1;
    int64_t wrong_size_ = 0, ambiguous_ = 0, resolved_ = 0;
    int64_t frames_regions_ = 0, frames_search_ = 0, frames_full_ = 0, searches_missed_ = 0, tags_regions_ = 0,
            tags_search_ = 0, searches_background_ = 0, frames_pose_predicted_ = 0;
    double detect_cpu_ms_sum_ = 0;
    using Pose = TagsFusedPose;
    std::deque<Pose> poses_;
    int8_t last_sync_ = header_t::SYNC_FREE;
    double detect_ms_sum_ = 0, detect_ms_max_ = 0;
    std::string last_error_;
};

}  // namespace

int main(int argc, char **argv)
{
    Args a;
    a.det.nthreads = tags_auto_threads();
    const int pr = parse_args(argc, argv, a);
    if (pr >= 100) return pr - 100;
    std::optional<Rig> rig;
    if (!a.rig_path.empty()) {
        try {
            rig = rig_load(a.rig_path);
        } catch (const std::exception &e) {
            std::fprintf(stderr, "rigsync-tags: %s\n", e.what());
            return 2;
        }
        if (pr == 0) a.det.family = rig->tags.family;
    }
    const bool offline = !a.images.empty() || !a.bench.empty();
    a.regions.enabled = a.regions_set < 0 ? !offline : a.regions_set == 1;
    a.regions.async_search = a.background_set < 0 ? !offline : a.background_set == 1;
    if (a.regions.enabled && a.decimate_set)
        a.regions.search_decimate = a.det.quad_decimate;
    if (a.regions.enabled)
        a.det.quad_decimate = 1.0f;
    std::optional<TagsPipeline> pipe;
    try {
        pipe.emplace(a.det, rig, a.fix, a.regions);
    } catch (const std::exception &e) {
        std::fprintf(stderr, "rigsync-tags: %s\n", e.what());
        return 2;
    }
    if (a.check)
        return service::check_config_done("rigsync-tags", a.lcm_url);
    if (!a.bench.empty())
        return run_bench(a, rig);
    if (!a.images.empty()) return run_offline(*pipe, a);

    service::Service svc("rigsync-tags");
    lcm::LCM lcm(a.lcm_url);
    if (!lcm.good()) {
        std::fprintf(stderr, "rigsync-tags: cannot open LCM '%s' (is multicast routed? see systemd/README.md)\n",
                     a.lcm_url.c_str());
        return 1;
    }
    TagsService tags(lcm, *pipe, a, svc);
    // frames are large and the mailbox keeps only the newest: LCM's default queue (30 frames) is kept
    lcm.subscribe(a.in_channel, &TagsService::on_frame, &tags);
    lcm.subscribe(a.pose_channel, &TagsService::on_pose, &tags);
    std::thread worker([&] {
        pthread_setname_np(pthread_self(), "tags-detect");  // detection's CPU apart from LCM's (its pool inherits it)
        tags.worker();
    });
    char mode[160], dec[32] = "auto (frame size)";
    if (rig || a.decimate_set)
        std::snprintf(dec, sizeof dec, "%g", pipe->regions().search_decimate());
    if (a.regions.enabled)
        std::snprintf(mode, sizeof mode,
                      "regions at full resolution, a whole-frame search at decimate %s every %d frames%s", dec,
                      a.regions.search_every, a.regions.async_search ? " in the background" : "");
    else
        std::snprintf(mode, sizeof mode, "whole frames at decimate %g", a.det.quad_decimate);
    std::fprintf(stderr, "rigsync-tags: %s -> %s, %s on %s (%s, %d threads, %s)%s\n", a.in_channel.c_str(),
                 a.tags_channel.c_str(), a.fix_channel.c_str(), a.lcm_url.c_str(), a.det.family.c_str(), a.det.nthreads,
                 mode, rig ? "" : ", no rig: detections only");
    const int rc = svc.run(lcm, [&](health_t &h) { tags.fill_health(h); }, &tags.publish_mutex());
    tags.stop();
    worker.join();
    return rc;
}
