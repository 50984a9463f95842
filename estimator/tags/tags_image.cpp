// Frame decoding for the tags service: checked raw layouts and PNG, always to an 8-bit cv::Mat (Mono8: a view).
#include "tags_image.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstring>

namespace rigsync {

namespace {
bool fail(std::string &why, const std::string &w)
{
    why = w;
    return false;
}
}  // namespace

bool tags_image_to_gray(const image_t &img, cv::Mat &gray, std::string &why)
{
    const size_t n = img.data.size();
    if (img.size < 0 || (size_t)img.size != n) return fail(why, "image: size field disagrees with data length");
    if (img.encoding == image_t::ENCODING_PNG) {
        if (n == 0) return fail(why, "image: empty PNG");
        // cv::imdecode would take any format it knows (BMP, JPEG 2000, WebP, TIFF...): the camera sends PNG only
        static const uint8_t kPngMagic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
        if (n < sizeof kPngMagic || std::memcmp(img.data.data(), kPngMagic, sizeof kPngMagic) != 0)
            return fail(why, "image: encoding PNG but the data is not PNG (no PNG signature)");
        cv::Mat buf(1, (int)n, CV_8U, const_cast<uint8_t *>(img.data.data()));
        cv::Mat m;
        try {
            m = cv::imdecode(buf, cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
        } catch (const cv::Exception &) {
            m.release();
        }
        if (m.empty()) return fail(why, "image: PNG does not decode");
        if (m.depth() == CV_16U) m.convertTo(m, CV_8U, 1.0 / 256.0);
        gray = m;
        return true;
    }
    if (img.encoding != image_t::ENCODING_RAW) return fail(why, "image: unknown encoding " + std::to_string(img.encoding));
    const int w = img.width, h = img.height, stride = img.stride;
    if (w <= 0 || h <= 0 || w > 65536 || h > 65536) return fail(why, "image: bad width/height");
    const std::string &pf = img.pixel_format;
    int min_stride;
    if (pf == "Mono8")
        min_stride = w;
    else if (pf == "Mono10" || pf == "Mono12" || pf == "Mono14" || pf == "Mono16")
        min_stride = 2 * w;
    else if (pf == "Mono12Packed")
        min_stride = (w * 3 + 1) / 2;
    else
        return fail(why, "image: unsupported pixel format '" + pf + "'");
    if (stride < min_stride) return fail(why, "image: stride " + std::to_string(stride) + " below row size for " + pf);
    if ((size_t)stride * (size_t)(h - 1) + (size_t)min_stride > n) return fail(why, "image: data shorter than height x stride");
    const uint8_t *d = img.data.data();
    if (pf == "Mono8") {  // the frame's own pixels, rows `stride` apart: no copy of 5 MB a frame
        gray = cv::Mat(h, w, CV_8U, const_cast<uint8_t *>(d), (size_t)stride);
        return true;
    }
    gray = cv::Mat(h, w, CV_8U);
    if (pf == "Mono12Packed") {  // GigE Vision: 2 pixels in 3 bytes, byte 0 and byte 2 hold the high 8 bits
        for (int y = 0; y < h; y++) {
            const uint8_t *r = d + (size_t)y * stride;
            uint8_t *o = gray.ptr<uint8_t>(y);
            for (int x = 0; x < w; x++) o[x] = r[(x / 2) * 3 + (x & 1) * 2];
        }
        return true;
    }
    const int shift = pf == "Mono10" ? 2 : pf == "Mono12" ? 4 : pf == "Mono14" ? 6 : 8;
    for (int y = 0; y < h; y++) {
        const uint8_t *r = d + (size_t)y * stride;
        uint8_t *o = gray.ptr<uint8_t>(y);
        for (int x = 0; x < w; x++) {
            unsigned v = (unsigned)r[2 * x] | ((unsigned)r[2 * x + 1] << 8);
            v >>= shift;
            o[x] = (uint8_t)(v > 255 ? 255 : v);
        }
    }
    return true;
}

}  // namespace rigsync
