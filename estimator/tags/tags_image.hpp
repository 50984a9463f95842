// Turns a camera frame (image_t: raw Mono8/Mono12/Mono12Packed/Mono16 or PNG) into an 8-bit gray image.
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "rigsync/image_t.hpp"

namespace rigsync {

// false (with why) on any inconsistent size, stride or unknown pixel format; never reads past data. A Mono8 frame
// is not copied: gray is a view of img.data (its rows `stride` apart), valid while img is and is not changed.
bool tags_image_to_gray(const image_t &img, cv::Mat &gray, std::string &why);

}  // namespace rigsync
