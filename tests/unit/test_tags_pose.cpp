// Unit tests of the tags fix: exact recovery from projected corners, extrinsics, covariance consistency, decoding.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "rs_test.h"
#include "tags_image.hpp"
#include "tags_pose.hpp"
#include "tags_refine.hpp"
#include "tags_regions.hpp"

using namespace rigsync;

static RigTags wall_tags(int n)
{
    RigTags t;
    for (int i = 0; i < n; i++) {
        RigTag g;
        g.id = 10 + i;
        g.size_m = 0.16;
        g.p_tag_in_site_m = Eigen::Vector3d((i % 2) * 0.5 - 0.25, 6.0, 1.25 + (i / 2) * 0.5);
        // face toward -y (south): tag x = east, y = up, z = south
        Eigen::Matrix3d R;
        R.col(0) = Eigen::Vector3d(1, 0, 0);
        R.col(1) = Eigen::Vector3d(0, 0, 1);
        R.col(2) = Eigen::Vector3d(0, -1, 0);
        g.q_site_from_tag = Eigen::Quaterniond(R);
        t.map.push_back(g);
    }
    return t;
}

// camera at p looking north with a little yaw/pitch: R_site_from_cam (x right, y down, z forward)
static Eigen::Matrix3d cam_attitude(double yaw, double pitch)
{
    Eigen::Matrix3d R0;
    R0.col(0) = Eigen::Vector3d(1, 0, 0);
    R0.col(1) = Eigen::Vector3d(0, 0, -1);
    R0.col(2) = Eigen::Vector3d(0, 1, 0);
    return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()) * R0;
}

static std::vector<TagsDetection> project_tags(const TagsCamera &cam, const RigTags &tags, const Eigen::Matrix3d &R_sc,
                                               const Eigen::Vector3d &p_c, std::mt19937 *rng, double sigma)
{
    std::normal_distribution<double> n(0.0, 1.0);
    std::vector<TagsDetection> out;
    for (const auto &t : tags.map) {
        TagsDetection d;
        d.id = t.id;
        for (int k = 0; k < 4; k++) {
            Eigen::Vector3d X = t.p_tag_in_site_m + t.q_site_from_tag * tags_corner_in_tag(k, t.size_m);
            Eigen::Vector2d u = cam.project(R_sc.transpose() * (X - p_c));
            if (rng) u += sigma * Eigen::Vector2d(n(*rng), n(*rng));
            d.corners_px[k] = {u.x(), u.y()};
        }
        out.push_back(d);
    }
    return out;
}

static RigCamera manta()
{
    RigCamera c;
    c.pixel_noise_px = 0.5;
    c.q_body_from_cam = Eigen::Quaterniond(0.5, -0.5, 0.5, -0.5);
    c.p_cam_in_body_m = Eigen::Vector3d(0.10, 0.0, 0.05);
    return c;
}

static void tags_fix_recovers_exact_pose_and_body_through_extrinsics()
{
    RigCamera rc = manta();
    TagsCamera cam(rc);
    RigTags tags = wall_tags(4);
    Eigen::Matrix3d R_sc = cam_attitude(0.2, 0.05);
    Eigen::Vector3d p_c(0.8, 2.0, 1.4);
    auto dets = project_tags(cam, tags, R_sc, p_c, nullptr, 0);
    TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK_MSG(f.ok, "%s", f.why.c_str());
    RS_CHECK((f.p_cam_in_site_m - p_c).norm() < 1e-6);
    Eigen::Matrix3d R_sb = R_sc * rc.q_body_from_cam.toRotationMatrix().transpose();
    Eigen::Vector3d p_b = p_c - R_sb * rc.p_cam_in_body_m;
    RS_CHECK((f.p_body_in_site_m - p_b).norm() < 1e-6);
    RS_CHECK(Eigen::AngleAxisd(f.q_site_from_body.toRotationMatrix().transpose() * R_sb).angle() < 1e-7);
    RS_CHECK(f.reproj_rms_px < 1e-4);
    RS_CHECK(f.npoints == 16 && f.tag_ids.size() == 4);
    RS_CHECK(f.q_site_from_body.w() >= 0);
}

static void tags_fix_single_tag_uses_ippe_and_picks_the_right_solution()
{
    RigCamera rc = manta();
    TagsCamera cam(rc);
    RigTags tags = wall_tags(1);
    Eigen::Matrix3d R_sc = cam_attitude(-0.3, 0.1);
    Eigen::Vector3d p_c(1.2, 3.5, 1.6);
    auto dets = project_tags(cam, tags, R_sc, p_c, nullptr, 0);
    TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK_MSG(f.ok, "%s", f.why.c_str());
    RS_CHECK((f.p_cam_in_site_m - p_c).norm() < 1e-6);
    TagsTagPose tp = tags_tag_pose(cam, dets[0], 0.16);
    RS_CHECK(tp.ok);
    Eigen::Vector3d p_t_cam = R_sc.transpose() * (tags.map[0].p_tag_in_site_m - p_c);
    RS_CHECK((tp.p_tag_in_cam_m - p_t_cam).norm() < 1e-6);
}

static void tags_fix_ignores_unmapped_and_duplicated_ids()
{
    RigCamera rc = manta();
    TagsCamera cam(rc);
    RigTags tags = wall_tags(2);
    auto dets = project_tags(cam, tags, cam_attitude(0, 0), Eigen::Vector3d(0, 3, 1.5), nullptr, 0);
    TagsDetection stranger = dets[0];
    stranger.id = 99;
    dets.push_back(stranger);
    TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK(f.ok && f.tag_ids.size() == 2);
    dets.push_back(dets[1]);  // id 11 twice: ambiguous, dropped
    f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK(f.ok && f.tag_ids.size() == 1 && f.tag_ids[0] == 10);
    std::vector<TagsDetection> none{stranger};
    f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, none);
    RS_CHECK(!f.ok && f.why == "no mapped tag seen");
}

// NEES over Monte Carlo with the noise the covariance assumes: mean within the chi-square 99 % band
static double mean_nees(const RigCamera &rc, const RigTags &tags, const Eigen::Matrix3d &R_sc, const Eigen::Vector3d &p_c,
                        int trials, unsigned seed)
{
    TagsCamera cam(rc);
    std::mt19937 rng(seed);
    Eigen::Matrix3d R_sb = R_sc * rc.q_body_from_cam.toRotationMatrix().transpose();
    Eigen::Vector3d p_b = p_c - R_sb * rc.p_cam_in_body_m;
    double s = 0;
    int n = 0;
    TagsFixOptions opt;
    opt.single_tag_noise_scale = 1.0;  // independent corner noise here: no correlation to allow for
    for (int i = 0; i < trials; i++) {
        auto dets = project_tags(cam, tags, R_sc, p_c, &rng, rc.pixel_noise_px);
        TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets, opt);
        if (!f.ok) continue;
        Eigen::Vector3d e = f.p_body_in_site_m - p_b;
        s += e.dot(f.cov_p_body_m2.ldlt().solve(e));
        n++;
    }
    return n ? s / n : 1e9;
}

static void tags_fix_covariance_is_consistent_with_corner_noise()
{
    RigCamera rc = manta();
    const int N = 300;
    // 3 dof x 300: mean NEES 99 % band about [2.66, 3.37]
    double m4 = mean_nees(rc, wall_tags(4), cam_attitude(0.3, 0.05), Eigen::Vector3d(1.5, 1.0, 1.6), N, 1);
    RS_CHECK_MSG(m4 > 2.66 && m4 < 3.37, "4 tags at 5 m: mean NEES %.3f", m4);
    double m1 = mean_nees(rc, wall_tags(1), cam_attitude(-0.2, 0.0), Eigen::Vector3d(-0.5, 4.0, 1.3), N, 2);
    RS_CHECK_MSG(m1 > 2.66 && m1 < 3.37, "1 tag at 2 m: mean NEES %.3f", m1);
    rc.model = RigCameraModel::equidistant;
    rc.distortion = {-0.02, 0.003, 0.0, 0.0};
    double me = mean_nees(rc, wall_tags(4), cam_attitude(0.1, -0.05), Eigen::Vector3d(0.3, 2.0, 1.5), N, 3);
    RS_CHECK_MSG(me > 2.66 && me < 3.37, "equidistant lens: mean NEES %.3f", me);
}

static void tags_fix_covariance_grows_with_distance_and_shrinks_with_tags()
{
    RigCamera rc = manta();
    TagsCamera cam(rc);
    auto sigma = [&](const RigTags &t, double dist) {
        Eigen::Vector3d p_c(0.3, 6.0 - dist, 1.5);
        auto dets = project_tags(cam, t, cam_attitude(0, 0), p_c, nullptr, 0);
        TagsFix f = tags_solve_fix(cam, t, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
        return f.ok ? std::sqrt(f.cov_p_body_m2.trace()) : -1.0;
    };
    double s2 = sigma(wall_tags(4), 2), s6 = sigma(wall_tags(4), 6), s2one = sigma(wall_tags(1), 2);
    RS_CHECK_MSG(s2 > 0 && s6 > 3 * s2, "sigma 2 m %.4f, 6 m %.4f", s2, s6);
    RS_CHECK_MSG(s2one > 2 * s2, "1 tag %.4f vs 4 tags %.4f at 2 m", s2one, s2);
}

static void tags_fix_pinhole_distortion_round_trips()
{
    RigCamera rc = manta();
    rc.distortion = {-0.12, 0.05, 0.0005, -0.0003, 0.0};
    TagsCamera cam(rc);
    RigTags tags = wall_tags(4);
    Eigen::Matrix3d R_sc = cam_attitude(0.25, 0.1);
    Eigen::Vector3d p_c(1.0, 2.5, 1.2);
    auto dets = project_tags(cam, tags, R_sc, p_c, nullptr, 0);
    TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK_MSG(f.ok, "%s", f.why.c_str());
    RS_CHECK_MSG((f.p_cam_in_site_m - p_c).norm() < 1e-5, "error %.3g m", (f.p_cam_in_site_m - p_c).norm());
}

static void tags_fix_rejects_inconsistent_corners()
{
    RigCamera rc = manta();
    TagsCamera cam(rc);
    RigTags tags = wall_tags(4);
    auto dets = project_tags(cam, tags, cam_attitude(0, 0), Eigen::Vector3d(0, 3, 1.5), nullptr, 0);
    dets[2].corners_px[1][0] += 40;  // a wrongly decoded or mapped tag
    TagsFix f = tags_solve_fix(cam, tags, rc.q_body_from_cam, rc.p_cam_in_body_m, dets);
    RS_CHECK(!f.ok && f.why.find("reprojection") != std::string::npos);
}

static image_t raw_image(const std::string &fmt, int w, int h, int stride)
{
    image_t im{};
    im.width = w;
    im.height = h;
    im.stride = stride;
    im.pixel_format = fmt;
    im.encoding = image_t::ENCODING_RAW;
    im.data.assign((size_t)stride * h, 0);
    im.size = (int32_t)im.data.size();
    return im;
}

static void tags_image_decodes_raw_layouts_and_rejects_bad_sizes()
{
    cv::Mat g;
    std::string why;
    image_t a = raw_image("Mono8", 5, 3, 8);
    a.data[8 + 4] = 200;
    RS_CHECK(tags_image_to_gray(a, g, why) && g.cols == 5 && g.rows == 3 && g.at<uint8_t>(1, 4) == 200);
    // Mono8 is the frame's own pixels (no 5 MB copy a frame): a view with the frame's stride
    RS_CHECK(g.data == a.data.data() && g.step == 8);
    image_t p = raw_image("Mono12Packed", 4, 1, 6);
    p.data = {0xAB, 0x21, 0xCD, 0x12, 0x00, 0x34};  // pixels 0xAB1, 0xCD2, 0x120, 0x340
    p.size = 6;
    RS_CHECK(tags_image_to_gray(p, g, why) && g.at<uint8_t>(0, 0) == 0xAB && g.at<uint8_t>(0, 1) == 0xCD &&
             g.at<uint8_t>(0, 2) == 0x12 && g.at<uint8_t>(0, 3) == 0x34);
    image_t m = raw_image("Mono12", 2, 1, 4);
    m.data = {0xFF, 0x0F, 0x00, 0x08};  // 4095 -> 255, 2048 -> 128
    RS_CHECK(tags_image_to_gray(m, g, why) && g.at<uint8_t>(0, 0) == 255 && g.at<uint8_t>(0, 1) == 128);
    image_t s = raw_image("Mono8", 5, 3, 8);
    s.data.resize(20);
    s.size = 20;
    RS_CHECK(!tags_image_to_gray(s, g, why));
    image_t bs = raw_image("Mono8", 5, 3, 4);
    RS_CHECK(!tags_image_to_gray(bs, g, why));
    image_t bad = raw_image("BayerRG8", 4, 4, 4);
    RS_CHECK(!tags_image_to_gray(bad, g, why) && why.find("BayerRG8") != std::string::npos);
    image_t png = raw_image("Mono8", 4, 4, 4);
    png.encoding = image_t::ENCODING_PNG;
    RS_CHECK(!tags_image_to_gray(png, g, why));
    image_t lie = raw_image("Mono8", 4, 4, 4);
    lie.size = 99;
    RS_CHECK(!tags_image_to_gray(lie, g, why));
}

// issue 14: "PNG" frames went to cv::imdecode whatever they held, reaching its BMP, JPEG 2000, WebP... decoders
static void tags_image_decodes_png_only()
{
    cv::Mat src(6, 7, CV_8U, cv::Scalar(77)), g;
    std::string why;
    for (const char *ext : {".png", ".bmp", ".pgm", ".tiff"}) {
        std::vector<uint8_t> bytes;
        if (!cv::imencode(ext, src, bytes))
            continue;  // a codec this OpenCV lacks
        image_t im = raw_image("Mono8", 7, 6, 7);
        im.encoding = image_t::ENCODING_PNG;
        im.data = bytes;
        im.size = (int32_t)bytes.size();
        const bool ok = tags_image_to_gray(im, g, why);
        if (std::string(ext) == ".png")
            RS_CHECK_MSG(ok && g.cols == 7 && g.at<uint8_t>(2, 3) == 77, "png: %s", why.c_str());
        else
            RS_CHECK_MSG(!ok && why.find("not PNG") != std::string::npos, "%s decoded as PNG (%s)", ext, why.c_str());
    }
}

// The regions a fused pose predicts hold each mapped tag's projected corners with their margin, start on the
// threshold tile grid, and a pose too uncertain predicts nothing; the search decimation follows README's rule.
static void tags_regions_pose_prediction_and_search_decimation()
{
    RS_CHECK(tags_auto_search_decimate(2452, 2056, 2) == 2.0f);
    RS_CHECK(tags_auto_search_decimate(2452, 2056, 1) == 3.0f);
    RS_CHECK(tags_auto_search_decimate(1226, 1028, 2) == 1.0f);
    RS_CHECK(tags_auto_search_decimate(2452, 2056, 8) == 1.0f);
    RS_CHECK(tags_auto_threads() >= 1 && tags_auto_threads() <= 8);
    Rig rig;
    rig.camera = manta();
    rig.tags = wall_tags(4);
    TagsCamera cam(rig.camera);
    const Eigen::Matrix3d R_sc = cam_attitude(0.05, -0.02);
    const Eigen::Vector3d p_c(0.3, 2.0, 1.5);
    const Eigen::Matrix3d R_sb = R_sc * rig.camera.q_body_from_cam.toRotationMatrix().transpose();
    TagsPosePrediction pose;
    pose.q_site_from_body = Eigen::Quaterniond(R_sb);
    pose.p_body_in_site_m = p_c - R_sb * rig.camera.p_cam_in_body_m;
    pose.sigma_p_m = 0.02;
    pose.sigma_att_rad = 0.005;
    TagsRegionOptions opt;
    TagsDetectorOptions dopt;
    dopt.nthreads = 1;
    TagsRegionDetector det(dopt, opt, &rig, &cam);
    const auto pred = det.predict(2452, 2056, 0, &pose);
    const auto truth = project_tags(cam, rig.tags, R_sc, p_c, nullptr, 0);
    RS_CHECK(pred.size() == 4);
    for (const auto &d : truth) {
        auto it = pred.find(d.id);
        RS_CHECK(it != pred.end());
        if (it == pred.end())
            continue;
        const TagsRegion &g = it->second;
        RS_CHECK(g.x0 % 8 == 0 && g.y0 % 8 == 0);
        for (const auto &c : d.corners_px)  // inside, with at least the fixed margin to spare
            RS_CHECK(c[0] >= g.x0 + opt.margin_px && c[0] <= g.x1 - opt.margin_px && c[1] >= g.y0 + opt.margin_px &&
                     c[1] <= g.y1 - opt.margin_px);
    }
    pose.sigma_att_rad = 0.2;  // 11 deg: 3 sigma is ~1400 px, no use for a region
    RS_CHECK(det.predict(2452, 2056, 0, &pose).empty());
    pose.sigma_att_rad = 0.005;
    pose.q_site_from_body = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()) * R_sb);
    RS_CHECK(det.predict(2452, 2056, 0, &pose).empty());  // looking away from the wall: nothing in view
}

// A dark quad (a tag's black border, its inside light) on a light ground, each pixel the area it covers (8 x 8
// samples, OpenCV's convention: pixel (i, j) spans i - 0.5 to i + 0.5), blurred by 1 px: the true corners are known.
static cv::Mat render_quad(int w, int h, const std::array<std::array<double, 2>, 4> &q, bool light_inside)
{
    auto inside = [](const std::array<std::array<double, 2>, 4> &p, double x, double y) {
        int sgn = 0;
        for (int k = 0; k < 4; k++) {
            const auto &a = p[k], &b = p[(k + 1) % 4];
            const double c = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
            const int s = c > 0 ? 1 : -1;
            if (sgn && s != sgn)
                return false;
            sgn = s;
        }
        return true;
    };
    std::array<std::array<double, 2>, 4> in;  // the border's inner edge, 1/8 of the way to the centre
    const double mx = (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4, my = (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4;
    for (int k = 0; k < 4; k++)
        in[k] = {q[k][0] + (mx - q[k][0]) / 4, q[k][1] + (my - q[k][1]) / 4};
    cv::Mat f(h, w, CV_32F);
    const double dark = light_inside ? 200 : 40, light = light_inside ? 40 : 200;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double v = 0;
            for (int j = 0; j < 8; j++)
                for (int i = 0; i < 8; i++) {
                    const double sx = x - 0.5 + (i + 0.5) / 8, sy = y - 0.5 + (j + 0.5) / 8;
                    v += inside(q, sx, sy) && !inside(in, sx, sy) ? dark : light;
                }
            f.at<float>(y, x) = (float)(v / 64);
        }
    cv::GaussianBlur(f, f, cv::Size(0, 0), 1.0);
    cv::Mat g;
    f.convertTo(g, CV_8U);
    return g;
}

static void tags_refine_corners_reach_the_edges_whatever_the_start_and_the_crop()
{
    const std::array<std::array<double, 2>, 4> truth{{{60.3, 150.7}, {151.2, 139.4}, {143.9, 52.1}, {55.6, 61.8}}};
    const cv::Mat img = render_quad(208, 200, truth, false);
    // libapriltag's quad fit moves with the crop by up to 0.1 px: two starts 0.3 px apart
    const double off[2][4][2] = {{{0.3, -0.2}, {-0.25, 0.1}, {0.1, 0.3}, {-0.3, -0.3}},
                                 {{-0.2, 0.25}, {0.3, -0.3}, {-0.3, -0.1}, {0.2, 0.3}}};
    TagsDetection d[2];
    for (int s = 0; s < 2; s++) {
        for (int k = 0; k < 4; k++)
            d[s].corners_px[k] = {truth[k][0] + off[s][k][0], truth[k][1] + off[s][k][1]};
        const TagsRefineStats st = tags_refine_corners(img.data, img.cols, img.rows, (int)img.step, d[s]);
        RS_CHECK_MSG(st.refined, "%s", st.why);
        RS_CHECK(st.iterations < 100);
    }
    double worst_truth = 0, worst_pair = 0;
    for (int k = 0; k < 4; k++) {
        worst_truth = std::max(worst_truth,
                               std::hypot(d[0].corners_px[k][0] - truth[k][0], d[0].corners_px[k][1] - truth[k][1]));
        worst_pair = std::max(worst_pair, std::hypot(d[0].corners_px[k][0] - d[1].corners_px[k][0],
                                                     d[0].corners_px[k][1] - d[1].corners_px[k][1]));
    }
    RS_CHECK_MSG(worst_truth < 0.03, "%.4f px from the true corners", worst_truth);
    RS_CHECK_MSG(worst_pair < 1e-3, "two starts end %.2e px apart", worst_pair);
    // a crop of the frame (origin 40, 24): the same corners, shifted
    TagsDetection c;
    for (int k = 0; k < 4; k++)
        c.corners_px[k] = {truth[k][0] + off[1][k][0] - 40, truth[k][1] + off[1][k][1] - 24};
    const cv::Mat crop = img(cv::Rect(40, 24, 150, 150));
    RS_CHECK(tags_refine_corners(crop.data, crop.cols, crop.rows, (int)crop.step, c).refined);
    for (int k = 0; k < 4; k++) {
        RS_CHECK_NEAR(c.corners_px[k][0] + 40, d[1].corners_px[k][0], 1e-6);
        RS_CHECK_NEAR(c.corners_px[k][1] + 24, d[1].corners_px[k][1], 1e-6);
    }
    // light inside a dark border: the polarity comes from the image
    const cv::Mat inv = render_quad(208, 200, truth, true);
    TagsDetection e;
    for (int k = 0; k < 4; k++)
        e.corners_px[k] = {truth[k][0] + off[0][k][0], truth[k][1] + off[0][k][1]};
    RS_CHECK(tags_refine_corners(inv.data, inv.cols, inv.rows, (int)inv.step, e).refined);
    for (int k = 0; k < 4; k++)
        RS_CHECK(std::hypot(e.corners_px[k][0] - truth[k][0], e.corners_px[k][1] - truth[k][1]) < 0.03);
    // nothing to fit: libapriltag's corners kept, said why
    const cv::Mat flat(200, 208, CV_8U, cv::Scalar(128));
    TagsDetection g = e;
    const TagsRefineStats st = tags_refine_corners(flat.data, flat.cols, flat.rows, (int)flat.step, g);
    RS_CHECK(!st.refined && std::string(st.why).size() > 0);
    for (int k = 0; k < 4; k++)
        RS_CHECK(g.corners_px[k] == e.corners_px[k]);
    TagsRefineOptions off_opt;
    off_opt.enabled = false;
    RS_CHECK(!tags_refine_corners(img.data, img.cols, img.rows, (int)img.step, g, off_opt).refined);
}

int main()
{
    RS_RUN(tags_image_decodes_png_only);
    RS_RUN(tags_fix_recovers_exact_pose_and_body_through_extrinsics);
    RS_RUN(tags_fix_single_tag_uses_ippe_and_picks_the_right_solution);
    RS_RUN(tags_fix_ignores_unmapped_and_duplicated_ids);
    RS_RUN(tags_fix_covariance_is_consistent_with_corner_noise);
    RS_RUN(tags_fix_covariance_grows_with_distance_and_shrinks_with_tags);
    RS_RUN(tags_fix_pinhole_distortion_round_trips);
    RS_RUN(tags_fix_rejects_inconsistent_corners);
    RS_RUN(tags_image_decodes_raw_layouts_and_rejects_bad_sizes);
    RS_RUN(tags_regions_pose_prediction_and_search_decimation);
    RS_RUN(tags_refine_corners_reach_the_edges_whatever_the_start_and_the_crop);
    RS_DONE();
}
