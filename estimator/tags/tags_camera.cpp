// Camera model for the tags service: OpenCV's plumb-bob and fisheye (equidistant) undistortion and projection.
#include "tags_camera.hpp"

#include <opencv2/calib3d.hpp>

namespace rigsync {

namespace {
cv::Mat k_mat(const RigCamera &c)
{
    return (cv::Mat_<double>(3, 3) << c.fx_px, 0, c.cx_px, 0, c.fy_px, c.cy_px, 0, 0, 1);
}
cv::Mat d_mat(const RigCamera &c)
{
    cv::Mat d(1, (int)c.distortion.size(), CV_64F);
    for (size_t i = 0; i < c.distortion.size(); i++) d.at<double>(0, (int)i) = c.distortion[i];
    return d;
}
bool all_zero(const std::vector<double> &v)
{
    for (double x : v)
        if (x != 0.0) return false;
    return true;
}
}  // namespace

TagsCamera::TagsCamera(const RigCamera &cam) : cam_(cam) {}

Eigen::Matrix3d TagsCamera::K() const
{
    Eigen::Matrix3d k;
    k << cam_.fx_px, 0, cam_.cx_px, 0, cam_.fy_px, cam_.cy_px, 0, 0, 1;
    return k;
}

Eigen::Vector2d TagsCamera::undistort(const Eigen::Vector2d &px) const
{
    if (cam_.model == RigCameraModel::pinhole && all_zero(cam_.distortion)) return px;
    std::vector<cv::Point2d> src{{px.x(), px.y()}}, dst;
    cv::Mat K = k_mat(cam_), D = d_mat(cam_);
    if (cam_.model == RigCameraModel::equidistant)
        cv::fisheye::undistortPoints(src, dst, K, D, cv::noArray(), K);
    else
        cv::undistortPoints(src, dst, K, D, cv::noArray(), K,
                            cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-10));
    return {dst[0].x, dst[0].y};
}

Eigen::Matrix2d TagsCamera::undistort_jacobian(const Eigen::Vector2d &px) const
{
    if (cam_.model == RigCameraModel::pinhole && all_zero(cam_.distortion)) return Eigen::Matrix2d::Identity();
    const double h = 0.5;
    Eigen::Matrix2d J;
    for (int i = 0; i < 2; i++) {
        Eigen::Vector2d d = Eigen::Vector2d::Zero();
        d[i] = h;
        J.col(i) = (undistort(px + d) - undistort(px - d)) / (2 * h);
    }
    return J;
}

Eigen::Vector2d TagsCamera::project(const Eigen::Vector3d &p) const
{
    std::vector<cv::Point3d> obj{{p.x(), p.y(), p.z()}};
    std::vector<cv::Point2d> img;
    cv::Mat r = cv::Mat::zeros(3, 1, CV_64F), t = cv::Mat::zeros(3, 1, CV_64F);
    if (cam_.model == RigCameraModel::equidistant)
        cv::fisheye::projectPoints(obj, img, r, t, k_mat(cam_), d_mat(cam_));
    else
        cv::projectPoints(obj, r, t, k_mat(cam_), d_mat(cam_), img);
    return {img[0].x, img[0].y};
}

}  // namespace rigsync
