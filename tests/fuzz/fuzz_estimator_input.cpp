// libFuzzer target: one rigsync-estimator input channel (RS_FUZZ_CHANNEL: IMU, FIX or INS) on any bytes: the guarded decoder and the conversion the service applies.
//
// The filter itself is not linked: estimator/ekf builds with GCC vector builtins that clang (libFuzzer's compiler)
// does not have. What a malformed message can break is the decoding, and that is all here.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "estimator_lcm.hpp"
#include "lcm_codec.hpp"

using namespace rigsync;

namespace {

template <class T>
void check_reencodes(const T &m, const std::vector<uint8_t> &msg)
{
    // what the guard let through is exactly one message: it encodes back to as many bytes, and what it writes is
    // a fixed point of decoding and encoding again (the bytes themselves may differ where LCM reads leniently: any
    // non-zero boolean byte is true and is written as 1, a string's terminating byte is not read and is written 0)
    std::vector<uint8_t> b((size_t)m.getEncodedSize());
    if (b.size() != msg.size() || m.encode(b.data(), 0, (int)b.size()) != (int)b.size())
        __builtin_trap();
    T again;
    std::vector<uint8_t> b2(b.size());
    if (again.decode(b.data(), 0, (int)b.size()) != (int)b.size() ||
        again.encode(b2.data(), 0, (int)b2.size()) != (int)b2.size() || b2 != b)
        __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const std::string channel = RS_FUZZ_CHANNEL;
    if (size < 1)
        return 0;
    const int64_t hash = channel == "IMU" ? imu_t::getHash() : channel == "FIX" ? camera_fix_t::getHash()
                                                                                : ins_t::getHash();
    // the first byte's low bit: put the channel type's fingerprint in front (so most inputs get past it)
    std::vector<uint8_t> msg;
    if (data[0] & 1) {
        const uint64_t h = __builtin_bswap64((uint64_t)hash);
        msg.resize(8);
        std::memcpy(msg.data(), &h, 8);
    }
    msg.insert(msg.end(), data + 1, data + size);
    const int len = (int)msg.size();
    if (channel == "IMU") {
        imu_t m;
        if (codec::imu_decode(m, msg.data(), len)) {
            imu_t g;
            if (g.decode(msg.data(), 0, len) != len)
                __builtin_trap();  // the fixed-offset decoder took what the generated one rejects
            check_reencodes(m, msg);
            volatile double sink = imu_from_lcm(m, 200.0).dtheta_rad.sum();
            (void)sink;
        }
    } else if (channel == "FIX") {
        camera_fix_t m;
        if (codec::decode_guarded(m, msg.data(), len)) {
            if ((int64_t)m.tag_ids.size() != m.ntags)
                __builtin_trap();
            check_reencodes(m, msg);
            const FixInput f = fix_from_lcm(m);
            if (f.has_attitude && !(std::fabs(f.q_site_from_body.norm() - 1.0) < 1e-9))
                __builtin_trap();  // an attitude is passed on only as a unit quaternion
        }
    } else {
        ins_t m;
        if (codec::decode_guarded(m, msg.data(), len)) {
            if ((int64_t)m.blocks.size() != m.nblocks)
                __builtin_trap();
            check_reencodes(m, msg);
            const InsInput i = ins_from_lcm(m);
            if (i.valid && !std::isfinite(i.heading_deg))
                __builtin_trap();
        }
    }
    return 0;
}
