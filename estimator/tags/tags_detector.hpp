// AprilTag detector wrapper (libapriltag 3.3): options in, plain detections out, no apriltag types leak.
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace rigsync {

struct TagsDetectorOptions {
    std::string family = "tag36h11";
    float quad_decimate = 1.0f;     // 1 = full resolution quad search
    float quad_sigma = 0.0f;        // Gaussian blur before the quad search, px
    int nthreads = 2;               // detector worker threads
    bool refine_edges = true;       // snap quad edges to strong gradients
    double decode_sharpening = 0.25;
    int max_hamming = 2;            // bits corrected while decoding (<= 3)
    float min_decision_margin = 0.0f;  // drop weaker detections
    // after libapriltag, every detection's corners from its four edges fitted to the full-resolution frame
    // (tags_refine.hpp): the same corners from a region crop as from the whole frame
    bool corner_refine = true;
};

// Where libapriltag puts the centre of pixel (0, 0): its corners are shifted by this to OpenCV's convention.
constexpr double kTagsApriltagPixelCentre = 0.5;

struct TagsDetection {
    int id = 0;
    int hamming = 0;
    float decision_margin = 0.0f;
    // corner pixels (x right, y down, OpenCV convention: pixel centres at integers) in the family's order:
    // [0] (-s/2,-s/2), [1] (+s/2,-s/2), [2] (+s/2,+s/2), [3] (-s/2,+s/2) in the tag frame (x right, y up, z out)
    std::array<std::array<double, 2>, 4> corners_px{};
    std::array<double, 2> center_px{};
};

class TagsDetectorError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// Owns one apriltag detector and family. Not thread-safe: one detect() at a time (it uses its own threads).
class TagsDetector {
public:
    explicit TagsDetector(const TagsDetectorOptions &opt);
    ~TagsDetector();
    TagsDetector(const TagsDetector &) = delete;
    TagsDetector &operator=(const TagsDetector &) = delete;

    // gray: 8-bit luminance rows of `stride_bytes`. Detections sorted by id, then by centre x.
    std::vector<TagsDetection> detect(const uint8_t *gray, int width, int height, int stride_bytes);
    const TagsDetectorOptions &options() const { return opt_; }
    void set_quad_decimate(float d);  // in [1, 8]

private:
    TagsDetectorOptions opt_;
    void *family_ = nullptr;    // apriltag_family_t
    void *detector_ = nullptr;  // apriltag_detector_t
    void (*destroy_family_)(void *) = nullptr;
};

}  // namespace rigsync
