// libFuzzer target: rigsync-tags' POSE subscriber on any bytes (tags_fused_pose_from_lcm): never a crash, and a
// pose it accepts has a unit quaternion and finite sigmas.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "rigsync/pose_t.hpp"
#include "tags_pose_msg.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    std::vector<uint8_t> msg;
    if (data[0] & 1) {  // the fingerprint in front, so most inputs reach the fields
        const uint64_t h = __builtin_bswap64((uint64_t)rigsync::pose_t::getHash());
        msg.resize(8);
        std::memcpy(msg.data(), &h, 8);
    }
    msg.insert(msg.end(), data + 1, data + size);
    rigsync::TagsFusedPose p;
    if (rigsync::tags_fused_pose_from_lcm(msg.data(), (int)msg.size(), p) != rigsync::TAGS_POSE_OK)
        return 0;
    if (!(std::fabs(p.q.norm() - 1.0) < 1e-6) || !std::isfinite(p.sigma_rad) || !(p.sigma_rad >= 0))
        __builtin_trap();
    if (p.sigma_p_m >= 0 && !(p.p.allFinite() && p.v.allFinite() && std::isfinite(p.sigma_p_m)))
        __builtin_trap();
    return 0;
}
