// The final corner refinement of every detection: the tag's four outer edges fitted to the image gradients of the
// full-resolution frame and intersected. It depends only on the pixels near the edges (not on the crop, the
// decimation or libapriltag's quad fit), so a tag's corners from a region crop equal the whole frame's.
#pragma once

#include <cstdint>

#include "tags_detector.hpp"

namespace rigsync
{

struct TagsRefineOptions {
    bool enabled = true;
    int samples = 96;              // profiles across each edge at most (1 px apart, wider on longer edges)
    int max_iterations = 100;      // to the fixed point
    double tolerance_px = 1e-6;    // largest line move of the last iteration
    double max_shift_frac = 0.08;  // a corner moved more than this fraction of the shortest edge (or 1.5 px,
                                   // whichever is larger) from libapriltag's: not refined, libapriltag's kept
};

struct TagsRefineStats {
    bool refined = false;  // false: libapriltag's corners kept (why says)
    int iterations = 0;
    double shift_px = 0.0;  // largest corner move from libapriltag's corners
    const char *why = "";
};

// gray: the whole frame (8-bit rows of stride bytes), the detection's corners in its pixels (OpenCV convention).
// Replaces the corners (and the centre: the diagonals' intersection) when the refinement converges.
TagsRefineStats tags_refine_corners(const uint8_t *gray, int width, int height, int stride, TagsDetection &d,
                                    const TagsRefineOptions &opt = {});

}  // namespace rigsync
