// Tag poses (IPPE square) and the multi-tag site fix (candidates from every tag, Levenberg-Marquardt refine).
#include "tags_pose.hpp"

#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

namespace rigsync {

namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d &v)
{
    Eigen::Matrix3d m;
    m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return m;
}

cv::Mat k_cv(const TagsCamera &cam)
{
    cv::Mat k;
    cv::eigen2cv(cam.K(), k);
    return k;
}

// cam_from_world as rvec/tvec -> Eigen rotation and translation
void rt_from_cv(const cv::Mat &rvec, const cv::Mat &tvec, Eigen::Matrix3d &R, Eigen::Vector3d &t)
{
    cv::Mat Rm;
    cv::Rodrigues(rvec, Rm);
    cv::cv2eigen(Rm, R);
    t = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
}

void rt_to_cv(const Eigen::Matrix3d &R, const Eigen::Vector3d &t, cv::Mat &rvec, cv::Mat &tvec)
{
    cv::Mat Rm;
    cv::eigen2cv(R, Rm);
    cv::Rodrigues(Rm, rvec);
    tvec = (cv::Mat_<double>(3, 1) << t.x(), t.y(), t.z());
}

// RMS distance (ideal pixels) of world points projected with cam_from_world (R, t); inf if any point is behind
double rms_ideal(const Eigen::Matrix3d &K, const Eigen::Matrix3d &R, const Eigen::Vector3d &t,
                 const std::vector<Eigen::Vector3d> &X, const std::vector<Eigen::Vector2d> &u)
{
    double s = 0;
    for (size_t i = 0; i < X.size(); i++) {
        Eigen::Vector3d p = R * X[i] + t;
        if (p.z() <= 1e-6) return std::numeric_limits<double>::infinity();
        Eigen::Vector3d q = K * (p / p.z());
        s += (q.head<2>() - u[i]).squaredNorm();
    }
    return std::sqrt(s / X.size());
}

}  // namespace

Eigen::Vector3d tags_corner_in_tag(int k, double size_m)
{
    const double h = size_m / 2;
    static const int sx[4] = {-1, 1, 1, -1}, sy[4] = {-1, -1, 1, 1};
    return {sx[k & 3] * h, sy[k & 3] * h, 0.0};
}

TagsTagPose tags_tag_pose(const TagsCamera &cam, const TagsDetection &det, double size_m)
{
    TagsTagPose out;
    if (!(size_m > 0)) return out;
    // OpenCV's IPPE_SQUARE wants (-h,+h), (+h,+h), (+h,-h), (-h,-h): our corners 3, 2, 1, 0
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    std::vector<Eigen::Vector3d> X;
    std::vector<Eigen::Vector2d> u;
    for (int k = 3; k >= 0; k--) {
        Eigen::Vector3d c = tags_corner_in_tag(k, size_m);
        Eigen::Vector2d px = cam.undistort({det.corners_px[k][0], det.corners_px[k][1]});
        obj.emplace_back(c.x(), c.y(), c.z());
        img.emplace_back(px.x(), px.y());
        X.push_back(c);
        u.push_back(px);
    }
    std::vector<cv::Mat> rvecs, tvecs;
    const cv::Mat Kcv = k_cv(cam);
    try {
        cv::solvePnPGeneric(obj, img, Kcv, cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE_SQUARE);
    } catch (const cv::Exception &) {
        return out;
    }
    const Eigen::Matrix3d K = cam.K();
    double best = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < rvecs.size() && i < tvecs.size(); i++) {
        Eigen::Matrix3d R;
        Eigen::Vector3d t;
        rt_from_cv(rvecs[i], tvecs[i], R, t);
        double e = rms_ideal(K, R, t, X, u);
        // IPPE minimises the homography's error, not the corners' reprojection: refine each solution on them
        cv::Mat rv = rvecs[i].clone(), tv = tvecs[i].clone();
        try {
            cv::solvePnPRefineLM(obj, img, Kcv, cv::noArray(), rv, tv,
                                 cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-12));
            Eigen::Matrix3d R2;
            Eigen::Vector3d t2;
            rt_from_cv(rv, tv, R2, t2);
            const double e2 = rms_ideal(K, R2, t2, X, u);
            if (e2 <= e) {
                R = R2;
                t = t2;
                e = e2;
            }
        } catch (const cv::Exception &) {
        }
        if (e < best) {
            best = e;
            out.ok = true;
            out.q_cam_from_tag = Eigen::Quaterniond(R).normalized();
            out.p_tag_in_cam_m = t;
            out.reproj_rms_px = e;
        }
    }
    return out;
}

TagsTagPose tags_tag_pose_from_fix(const TagsCamera &cam, const TagsFix &fix, const RigTag &tag,
                                   const TagsDetection &det)
{
    TagsTagPose out;
    if (!fix.ok) return out;
    const Eigen::Matrix3d R_cs = fix.q_site_from_cam.toRotationMatrix().transpose();
    const Eigen::Matrix3d R_st = tag.q_site_from_tag.toRotationMatrix();
    const Eigen::Matrix3d R_ct = R_cs * R_st;
    const Eigen::Vector3d t_ct = R_cs * (tag.p_tag_in_site_m - fix.p_cam_in_site_m);
    std::vector<Eigen::Vector3d> X;
    std::vector<Eigen::Vector2d> u;
    for (int k = 0; k < 4; k++) {
        X.push_back(tags_corner_in_tag(k, tag.size_m));
        u.push_back(cam.undistort({det.corners_px[k][0], det.corners_px[k][1]}));
    }
    out.ok = true;
    out.q_cam_from_tag = Eigen::Quaterniond(R_ct).normalized();
    out.p_tag_in_cam_m = t_ct;
    out.reproj_rms_px = rms_ideal(cam.K(), R_ct, t_ct, X, u);
    return out;
}

TagsFix tags_solve_fix(const TagsCamera &cam, const RigTags &tags, const Eigen::Quaterniond &q_body_from_cam,
                       const Eigen::Vector3d &p_cam_in_body_m, const std::vector<TagsDetection> &dets,
                       const TagsFixOptions &opt, const TagsAttitudePrior *prior)
{
    TagsFix fix;
    double sigma_px = opt.pixel_noise_px > 0 ? opt.pixel_noise_px : cam.rig().pixel_noise_px;
    std::vector<Eigen::Vector3d> X;      // corners in the site frame
    std::vector<Eigen::Vector2d> u;      // ideal pixels
    std::vector<Eigen::Vector2d> raw;    // distorted pixels as detected
    std::vector<const RigTag *> used;
    std::vector<const TagsDetection *> used_det;
    for (const auto &d : dets) {
        const RigTag *t = tags.find(d.id);
        if (!t) continue;
        bool dup = false;  // the same id twice in one image: ambiguous, use neither
        for (const auto &o : dets)
            if (&o != &d && o.id == d.id) dup = true;
        if (dup) continue;
        const Eigen::Matrix3d R_st = t->q_site_from_tag.toRotationMatrix();
        for (int k = 0; k < 4; k++) {
            X.push_back(t->p_tag_in_site_m + R_st * tags_corner_in_tag(k, t->size_m));
            raw.emplace_back(d.corners_px[k][0], d.corners_px[k][1]);
            u.push_back(cam.undistort(raw.back()));
        }
        used.push_back(t);
        used_det.push_back(&d);
        fix.tag_ids.push_back(d.id);
    }
    fix.npoints = (int)X.size();
    if (used.empty()) {
        fix.why = "no mapped tag seen";
        return fix;
    }
    // the four corners of one tag come from four fitted edges: their errors are correlated, and a lone tag's
    // pose (tilt against lateral offset) is far more sensitive to that than a spread of tags
    if (used.size() == 1) sigma_px *= opt.single_tag_noise_scale;
    const Eigen::Matrix3d K = cam.K();
    const cv::Mat Kcv = k_cv(cam);

    // candidates: each tag's IPPE solutions carried to the site frame, and SQPnP on all corners; each one
    // refined on all corners together (Levenberg-Marquardt), the lowest reprojection error wins
    struct Cand {
        Eigen::Matrix3d R;
        Eigen::Vector3d t;
        double rms;
    };
    std::vector<Cand> cands;
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (size_t i = 0; i < X.size(); i++) {
        obj.emplace_back(X[i].x(), X[i].y(), X[i].z());
        img.emplace_back(u[i].x(), u[i].y());
    }
    auto consider = [&](const Eigen::Matrix3d &R0, const Eigen::Vector3d &t0) {
        if (!std::isfinite(rms_ideal(K, R0, t0, X, u))) return;
        Eigen::Matrix3d R = R0;
        Eigen::Vector3d t = t0;
        {
            cv::Mat rv, tv;
            rt_to_cv(R0, t0, rv, tv);
            try {
                cv::solvePnPRefineLM(obj, img, Kcv, cv::noArray(), rv, tv,
                                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-12));
                rt_from_cv(rv, tv, R, t);
            } catch (const cv::Exception &) {
            }
        }
        double e = rms_ideal(K, R, t, X, u);
        double e0 = rms_ideal(K, R0, t0, X, u);
        if (e0 < e) {  // the refinement made it worse: keep the start
            R = R0;
            t = t0;
            e = e0;
        }
        if (!std::isfinite(e)) return;
        for (const auto &c : cands)  // the same minimum reached twice
            if ((c.t - t).norm() < 1e-6 * (1 + t.norm()) && (c.R - R).norm() < 1e-6) return;
        cands.push_back({R, t, e});
    };
    for (size_t i = 0; i < used.size(); i++) {
        std::vector<cv::Point3d> o;
        std::vector<cv::Point2d> im;
        for (int k = 3; k >= 0; k--) {
            Eigen::Vector3d c = tags_corner_in_tag(k, used[i]->size_m);
            o.emplace_back(c.x(), c.y(), c.z());
            im.emplace_back(u[4 * i + k].x(), u[4 * i + k].y());
        }
        std::vector<cv::Mat> rvecs, tvecs;
        try {
            cv::solvePnPGeneric(o, im, Kcv, cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE_SQUARE);
        } catch (const cv::Exception &) {
            continue;
        }
        const Eigen::Matrix3d R_st = used[i]->q_site_from_tag.toRotationMatrix();
        for (size_t j = 0; j < rvecs.size(); j++) {
            Eigen::Matrix3d R_ct;
            Eigen::Vector3d t_ct;
            rt_from_cv(rvecs[j], tvecs[j], R_ct, t_ct);
            // x_c = R_ct (R_st^T (X_s - p_t)) + t_ct
            Eigen::Matrix3d R_cs = R_ct * R_st.transpose();
            consider(R_cs, t_ct - R_cs * used[i]->p_tag_in_site_m);
        }
    }
    if (used.size() >= 2) {
        // tags on one plane: IPPE on all their corners gives both planar solutions (the flip of the set)
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (const auto &x : X) mean += x;
        mean /= (double)X.size();
        Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
        for (const auto &x : X) S += (x - mean) * (x - mean).transpose();
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> ps(S);
        if (ps.eigenvalues()(0) < 1e-8 * ps.eigenvalues()(2)) {
            std::vector<cv::Mat> rvecs, tvecs;
            try {
                cv::solvePnPGeneric(obj, img, Kcv, cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE);
            } catch (const cv::Exception &) {
                rvecs.clear();
            }
            for (size_t j = 0; j < rvecs.size() && j < tvecs.size(); j++) {
                Eigen::Matrix3d R;
                Eigen::Vector3d t;
                rt_from_cv(rvecs[j], tvecs[j], R, t);
                consider(R, t);
            }
        }
        try {
            cv::Mat rv, tv;
            if (cv::solvePnP(obj, img, Kcv, cv::noArray(), rv, tv, false, cv::SOLVEPNP_SQPNP)) {
                Eigen::Matrix3d R;
                Eigen::Vector3d t;
                rt_from_cv(rv, tv, R, t);
                consider(R, t);
            }
        } catch (const cv::Exception &) {
        }
    }
    if (cands.empty()) {
        fix.why = "no pose solution in front of the camera";
        return fix;
    }
    size_t ib = 0;
    for (size_t i = 1; i < cands.size(); i++)
        if (cands[i].rms < cands[ib].rms) ib = i;
    // the poses the corners cannot tell from the best (the planar flip of a lone or distant tag set)
    const Eigen::Matrix3d R_bc_x = q_body_from_cam.toRotationMatrix();
    auto dchi2_of = [&](size_t i) {
        return (cands[i].rms * cands[i].rms - cands[ib].rms * cands[ib].rms) * X.size() / (sigma_px * sigma_px);
    };
    std::vector<size_t> close;
    for (size_t i = 0; i < cands.size(); i++)
        if (i == ib || dchi2_of(i) <= opt.ambiguity_chi2) close.push_back(i);
    bool by_prior = false;
    if (prior && close.size() > 1) {
        // the attitude the filter predicts picks the branch when it is clearly nearer to one than to the rest
        const Eigen::Matrix3d R_sc_pred = prior->q_site_from_body.toRotationMatrix() * R_bc_x;
        std::vector<std::pair<double, size_t>> ang;
        for (size_t i : close)
            ang.push_back({Eigen::AngleAxisd(cands[i].R.transpose() * R_sc_pred.transpose()).angle(), i});
        std::sort(ang.begin(), ang.end());
        if (ang[1].first - ang[0].first > opt.prior_margin_sigma * prior->sigma_rad &&
            ang[0].first < 0.5 * ang[1].first) {
            ib = ang[0].second;
            by_prior = true;
        }
    }
    const Eigen::Matrix3d best_R = cands[ib].R;
    const Eigen::Vector3d best_t = cands[ib].t;
    const Eigen::Matrix3d R_cs = best_R;
    const Eigen::Vector3d t_cs = best_t;
    const Eigen::Matrix3d R_sc = R_cs.transpose();
    const Eigen::Vector3d p_c = -R_sc * t_cs;

    // reprojection in the distorted image, and the information matrix of [dtheta_site, dp_cam]
    Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();
    double ss = 0;
    for (size_t i = 0; i < X.size(); i++) {
        const Eigen::Vector3d d = X[i] - p_c;
        const Eigen::Vector3d pc = R_cs * d;
        ss += (cam.project(pc) - raw[i]).squaredNorm();
        const double z = pc.z();
        Eigen::Matrix<double, 2, 3> Jproj;
        Jproj << K(0, 0) / z, 0, -K(0, 0) * pc.x() / (z * z), 0, K(1, 1) / z, -K(1, 1) * pc.y() / (z * z);
        Eigen::Matrix<double, 3, 6> Jpc;
        Jpc.leftCols<3>() = R_cs * skew(d);
        Jpc.rightCols<3>() = -R_cs;
        const Eigen::Matrix<double, 2, 6> J = Jproj * Jpc;
        const Eigen::Matrix2d Ju = cam.undistort_jacobian(raw[i]);
        const Eigen::Matrix2d Ru = sigma_px * sigma_px * Ju * Ju.transpose();
        info += J.transpose() * Ru.inverse() * J;
    }
    fix.reproj_rms_px = std::sqrt(ss / X.size());
    if (!(fix.reproj_rms_px <= opt.max_reproj_rms_px)) {
        fix.why = "reprojection RMS " + std::to_string(fix.reproj_rms_px) + " px above " +
                  std::to_string(opt.max_reproj_rms_px);
        return fix;
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(info);
    if (es.info() != Eigen::Success || es.eigenvalues().minCoeff() <= 1e-12 * es.eigenvalues().maxCoeff()) {
        fix.why = "degenerate geometry (information matrix singular)";
        return fix;
    }
    fix.cov_cam = es.eigenvectors() * es.eigenvalues().cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
    fix.cov_cam = 0.5 * (fix.cov_cam + fix.cov_cam.transpose()).eval();

    const Eigen::Matrix3d R_bc = q_body_from_cam.toRotationMatrix();
    const Eigen::Matrix3d R_sb = R_sc * R_bc.transpose();
    const Eigen::Vector3d v = R_sb * p_cam_in_body_m;
    fix.p_cam_in_site_m = p_c;
    fix.q_site_from_cam = Eigen::Quaterniond(R_sc).normalized();
    fix.p_body_in_site_m = p_c - v;
    fix.q_site_from_body = Eigen::Quaterniond(R_sb).normalized();
    if (fix.q_site_from_body.w() < 0) fix.q_site_from_body.coeffs() *= -1;
    Eigen::Matrix<double, 3, 6> Jb;
    Jb.leftCols<3>() = skew(v);
    Jb.rightCols<3>() = Eigen::Matrix3d::Identity();
    // another local minimum that the corners do not clearly reject (the planar flip of a lone tag seen
    // obliquely): widen the covariance to cover it rather than claim the first one is certain
    for (size_t i : close) {
        if (by_prior || i == ib) continue;  // chosen by the prior: the chosen pose's own covariance
        const Eigen::Matrix3d R_sc_i = cands[i].R.transpose();
        const Eigen::Vector3d p_c_i = -R_sc_i * cands[i].t;
        Eigen::Matrix<double, 6, 1> d;
        d.head<3>() = Eigen::AngleAxisd(R_sc_i * R_sc.transpose()).angle() *
                      Eigen::AngleAxisd(R_sc_i * R_sc.transpose()).axis();
        d.tail<3>() = p_c_i - p_c;
        fix.cov_cam += d * d.transpose();
        fix.ambiguous = true;
    }
    fix.resolved_by_prior = by_prior;
    fix.cov_p_body_m2 = Jb * fix.cov_cam * Jb.transpose();
    fix.cov_p_body_m2 = 0.5 * (fix.cov_p_body_m2 + fix.cov_p_body_m2.transpose()).eval();
    fix.cov_att_rad2 = fix.cov_cam.topLeftCorner<3, 3>();
    fix.ok = true;
    return fix;
}

}  // namespace rigsync
