// libFuzzer target: rigsync-tags' frame decoding (tags_image_to_gray) on arbitrary image_t fields and bytes.
#include <cstddef>
#include <cstdint>
#include <string>

#include "tags_image.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 8) return 0;
    static const char *formats[] = {"Mono8", "Mono10", "Mono12", "Mono14", "Mono16", "Mono12Packed", "BayerRG8", ""};
    rigsync::image_t im{};
    im.width = (int32_t)data[0] - 16;            // negative and zero sizes too
    im.height = (int32_t)data[1] - 16;
    im.stride = (int32_t)data[2] * 2 - 16;
    im.pixel_format = formats[data[3] & 7];
    im.encoding = (int8_t)(data[4] % 3);         // RAW, PNG, unknown
    im.data.assign(data + 8, data + size);
    im.size = (data[5] & 1) ? (int32_t)im.data.size() : (int32_t)(data[6] | (data[7] << 8)) - 100;
    cv::Mat gray;
    std::string why;
    if (rigsync::tags_image_to_gray(im, gray, why)) {
        volatile uint8_t sink = 0;
        for (int y = 0; y < gray.rows; y++) sink ^= gray.ptr<uint8_t>(y)[gray.cols - 1];
        (void)sink;
    }
    return 0;
}
