// AprilTag detector wrapper: family by name, detector options, conversion of libapriltag detections.
#include "tags_detector.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
#include <apriltag/tagStandard41h12.h>

#include <algorithm>

namespace rigsync {

namespace {
struct FamilyEntry {
    const char *name;
    apriltag_family_t *(*create)();
    void (*destroy)(apriltag_family_t *);
};
const FamilyEntry kFamilies[] = {
    {"tag36h11", tag36h11_create, tag36h11_destroy},
    {"tag25h9", tag25h9_create, tag25h9_destroy},
    {"tag16h5", tag16h5_create, tag16h5_destroy},
    {"tagStandard41h12", tagStandard41h12_create, tagStandard41h12_destroy},
};
}  // namespace

TagsDetector::TagsDetector(const TagsDetectorOptions &opt) : opt_(opt)
{
    const FamilyEntry *fe = nullptr;
    for (const auto &f : kFamilies)
        if (opt.family == f.name) fe = &f;
    if (!fe) throw TagsDetectorError("tags detector: unknown tag family '" + opt.family +
                                     "' (known: tag36h11, tag25h9, tag16h5, tagStandard41h12)");
    if (!(opt.quad_decimate >= 1.0f && opt.quad_decimate <= 8.0f))
        throw TagsDetectorError("tags detector: quad_decimate must be in [1, 8]");
    if (opt.nthreads < 1 || opt.nthreads > 64) throw TagsDetectorError("tags detector: nthreads must be in [1, 64]");
    if (opt.max_hamming < 0 || opt.max_hamming > 3) throw TagsDetectorError("tags detector: max_hamming must be in [0, 3]");
    apriltag_family_t *fam = fe->create();
    apriltag_detector_t *td = apriltag_detector_create();
    if (!fam || !td) throw TagsDetectorError("tags detector: out of memory creating the detector");
    apriltag_detector_add_family_bits(td, fam, opt.max_hamming);
    td->quad_decimate = opt.quad_decimate;
    td->quad_sigma = opt.quad_sigma;
    td->nthreads = opt.nthreads;
    td->refine_edges = opt.refine_edges;
    td->decode_sharpening = opt.decode_sharpening;
    family_ = fam;
    detector_ = td;
    destroy_family_ = reinterpret_cast<void (*)(void *)>(fe->destroy);
}

TagsDetector::~TagsDetector()
{
    if (detector_) apriltag_detector_destroy(static_cast<apriltag_detector_t *>(detector_));
    if (family_ && destroy_family_) destroy_family_(family_);
}

void TagsDetector::set_quad_decimate(float d)
{
    if (!(d >= 1.0f && d <= 8.0f))
        throw TagsDetectorError("tags detector: quad_decimate must be in [1, 8]");
    opt_.quad_decimate = d;
    static_cast<apriltag_detector_t *>(detector_)->quad_decimate = d;
}

std::vector<TagsDetection> TagsDetector::detect(const uint8_t *gray, int width, int height, int stride_bytes)
{
    std::vector<TagsDetection> out;
    if (!gray || width <= 0 || height <= 0 || stride_bytes < width) return out;
    image_u8_t im{width, height, stride_bytes, const_cast<uint8_t *>(gray)};
    zarray_t *dets = apriltag_detector_detect(static_cast<apriltag_detector_t *>(detector_), &im);
    if (!dets) return out;
    for (int i = 0; i < zarray_size(dets); i++) {
        apriltag_detection_t *d = nullptr;
        zarray_get(dets, i, &d);
        if (d->decision_margin < opt_.min_decision_margin) continue;
        TagsDetection t;
        t.id = d->id;
        t.hamming = d->hamming;
        t.decision_margin = d->decision_margin;
        // libapriltag puts pixel centres at +0.5; we use OpenCV's convention (centres at integers)
        for (int k = 0; k < 4; k++) {
            t.corners_px[k][0] = d->p[k][0] - kTagsApriltagPixelCentre;
            t.corners_px[k][1] = d->p[k][1] - kTagsApriltagPixelCentre;
        }
        t.center_px = {d->c[0] - kTagsApriltagPixelCentre, d->c[1] - kTagsApriltagPixelCentre};
        out.push_back(t);
    }
    apriltag_detections_destroy(dets);
    std::sort(out.begin(), out.end(), [](const TagsDetection &a, const TagsDetection &b) {
        return a.id != b.id ? a.id < b.id : a.center_px[0] < b.center_px[0];
    });
    return out;
}

}  // namespace rigsync
