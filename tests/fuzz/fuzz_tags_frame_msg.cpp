// libFuzzer target: rigsync-tags' CAMERA path on any bytes: the guarded image_t decoder, then the frame conversion the worker does.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "lcm_codec.hpp"
#include "tags_image.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    std::vector<uint8_t> msg;
    if (data[0] & 1) {  // the fingerprint in front, so most inputs reach the layout walk
        const uint64_t h = __builtin_bswap64((uint64_t)rigsync::image_t::getHash());
        msg.resize(8);
        std::memcpy(msg.data(), &h, 8);
    }
    msg.insert(msg.end(), data + 1, data + size);
    rigsync::image_t im;
    if (!rigsync::codec::decode_guarded(im, msg.data(), (int)msg.size()))
        return 0;
    if ((int64_t)im.data.size() != im.size)
        __builtin_trap();  // the guard let through a message whose array does not match its count
    cv::Mat gray;
    std::string why;
    rigsync::tags_image_to_gray(im, gray, why);
    return 0;
}
