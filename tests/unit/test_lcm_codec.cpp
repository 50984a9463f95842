// Unit tests of estimator/service/lcm_codec: the fixed-offset codecs give lcm-gen's bytes, the guarded decoders take every valid message and reject any bad length without throwing.
#include <cmath>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "lcm_codec.hpp"
#include "rs_test.h"

using namespace rigsync;

static std::mt19937_64 rng(20261217);

static double rnd_double()
{
    // any bit pattern but NaN (NaN != NaN would make field comparisons meaningless; bytes are compared anyway)
    for (;;) {
        uint64_t u = rng();
        double d;
        std::memcpy(&d, &u, 8);
        if (!std::isnan(d))
            return d;
    }
}
static float rnd_float()
{
    for (;;) {
        uint32_t u = (uint32_t)rng();
        float f;
        std::memcpy(&f, &u, 4);
        if (!std::isnan(f))
            return f;
    }
}
static int64_t rnd_i64() { return (int64_t)rng(); }
static std::string rnd_string(int max_len)
{
    std::string s((size_t)(rng() % (max_len + 1)), ' ');
    for (char &c : s)
        c = (char)(1 + rng() % 255);  // no NUL inside: LCM strings end at their first NUL
    return s;
}

static void rnd_header(header_t &h)
{
    h.t_ns = rnd_i64();
    h.t_host_ns = rnd_i64();
    h.t_dev = rnd_i64();
    h.seq = rnd_i64();
    h.sync = (int8_t)rng();
    h.t_sigma_ns = rnd_float();
}

template <class T>
static std::vector<uint8_t> encode(const T &m)
{
    std::vector<uint8_t> b((size_t)m.getEncodedSize());
    RS_CHECK(m.encode(b.data(), 0, (int)b.size()) == (int)b.size());
    return b;
}

static imu_t rnd_imu()
{
    imu_t m{};
    rnd_header(m.header);
    for (int i = 0; i < 3; i++) {
        m.gyro_rad_s[i] = rnd_double();
        m.accel_m_s2[i] = rnd_double();
        m.dtheta_rad[i] = rnd_double();
        m.dvel_m_s[i] = rnd_double();
    }
    m.temperature_c = rnd_float();
    m.aux_voltage_v = rnd_float();
    m.counter = (int32_t)rng();
    m.startup_flags = (int32_t)rng();
    m.operation_flags = (int32_t)rng();
    m.bit_flags = (int32_t)rng();
    return m;
}

static pose_t rnd_pose()
{
    pose_t m{};
    rnd_header(m.header);
    auto fill = [](double *v, int n) {
        for (int i = 0; i < n; i++)
            v[i] = rnd_double();
    };
    fill(m.p_m, 3);
    fill(m.v_m_s, 3);
    fill(m.q_site_from_body, 4);
    fill(m.cov_p_m2, 9);
    fill(m.cov_v_m2_s2, 9);
    fill(m.cov_att_rad2, 9);
    fill(m.accel_bias_m_s2, 3);
    fill(m.gyro_bias_rad_s, 3);
    m.aiding = (int8_t)rng();
    m.reliable = (int8_t)(rng() & 1);
    m.since_fix_s = rnd_double();
    m.horiz_err_2sigma_m = rnd_double();
    return m;
}

static camera_fix_t rnd_fix()
{
    camera_fix_t m{};
    rnd_header(m.header);
    for (int i = 0; i < 3; i++)
        m.p_body_m[i] = rnd_double();
    for (int i = 0; i < 9; i++) {
        m.cov_p_m2[i] = rnd_double();
        m.cov_att_rad2[i] = rnd_double();
    }
    m.has_attitude = (int8_t)rng();
    for (int i = 0; i < 4; i++)
        m.q_site_from_body[i] = rnd_double();
    m.reproj_rms_px = rnd_double();
    m.ntags = (int32_t)(rng() % 40);
    m.tag_ids.resize(m.ntags);
    for (auto &t : m.tag_ids)
        t = (int32_t)rng();
    return m;
}

static ins_t rnd_ins()
{
    ins_t m{};
    rnd_header(m.header);
    // fixed fields spread over the layout (before and after the blocks), the blocks' strings empty ones too
    m.heading_deg = rnd_double();
    m.lat_deg = rnd_double();
    m.v_enu_m_s[2] = rnd_double();
    m.utc_date = (int32_t)rng();
    m.t_ins_minus_pps_ns = rnd_i64();
    m.validity_100us = rnd_i64();
    m.gnss_quality = (int8_t)rng();
    m.temperatures_c[1] = rnd_double();
    m.nblocks = (int32_t)(rng() % 8);
    for (int i = 0; i < m.nblocks; i++)
        m.blocks.push_back(rnd_string(20));  // empty strings too
    return m;
}

static image_t rnd_image()
{
    image_t m{};
    rnd_header(m.header);
    m.width = (int32_t)rng();
    m.height = (int32_t)rng();
    m.stride = (int32_t)rng();
    m.pixel_format = rnd_string(16);
    m.encoding = (int8_t)rng();
    m.frame_id = rnd_i64();
    m.exposure_us = rnd_float();
    m.gain_db = rnd_float();
    m.trigger_seq = rnd_i64();
    m.size = (int32_t)(rng() % 600);
    m.data.resize(m.size);
    for (auto &b : m.data)
        b = (uint8_t)rng();
    m.time_source = (int8_t)rng();
    return m;
}

static void put_be32(std::vector<uint8_t> &b, size_t off, int32_t v)
{
    const uint32_t u = __builtin_bswap32((uint32_t)v);
    std::memcpy(&b[off], &u, 4);
}

// Every valid message: the walk's size is the generated encoder's, the guarded decoder reproduces its bytes;
// every truncation and one trailing byte are rejected.
template <class T, class Gen>
static void check_roundtrips(Gen gen, int n)
{
    for (int k = 0; k < n; k++) {
        const T m = gen();
        const std::vector<uint8_t> b = encode(m);
        RS_CHECK(codec::wire_size(static_cast<const T *>(nullptr), b.data(), (int)b.size()) == (int)b.size());
        T d;
        const bool ok = codec::decode_guarded(d, b.data(), (int)b.size());
        RS_CHECK(ok);
        if (ok)
            RS_CHECK(encode(d) == b);
        if (k % 10 == 0) {
            for (size_t cut = 0; cut < b.size(); cut++) {
                T t;
                RS_CHECK_MSG(!codec::decode_guarded(t, b.data(), (int)cut), "a %zu-byte prefix of %zu decoded", cut,
                             b.size());
            }
            std::vector<uint8_t> longer = b;
            longer.push_back(0);
            T t;
            RS_CHECK(!codec::decode_guarded(t, longer.data(), (int)longer.size()));
        }
    }
}

static void imu_fixed_decoder_gives_the_generated_decoders_fields()
{
    for (int k = 0; k < 2000; k++) {
        const imu_t m = rnd_imu();
        const std::vector<uint8_t> b = encode(m);
        RS_CHECK(b.size() == (size_t)codec::kImuBytes);
        imu_t fixed{}, generated{};
        RS_CHECK(codec::imu_decode_fixed(fixed, b.data(), (int)b.size()));
        RS_CHECK(generated.decode(b.data(), 0, (int)b.size()) == (int)b.size());
        RS_CHECK(encode(fixed) == encode(generated));
        RS_CHECK(encode(fixed) == b);
    }
    imu_t m = rnd_imu(), d;
    std::vector<uint8_t> b = encode(m);
    b[3] ^= 1;  // another type's fingerprint
    RS_CHECK(!codec::imu_decode_fixed(d, b.data(), (int)b.size()) && !codec::imu_decode(d, b.data(), (int)b.size()));
    RS_CHECK(!codec::imu_decode(d, b.data(), codec::kImuBytes - 1));
}

static void pose_fixed_encoder_gives_the_generated_encoders_bytes()
{
    for (int k = 0; k < 2000; k++) {
        const pose_t m = rnd_pose();
        const std::vector<uint8_t> want = encode(m);
        RS_CHECK(want.size() == (size_t)codec::kPoseBytes);
        std::vector<uint8_t> got(codec::kPoseBytes, 0xa5);
        codec::pose_encode_fixed(m, got.data());
        RS_CHECK(got == want);
        pose_t back;
        RS_CHECK(back.decode(got.data(), 0, (int)got.size()) == (int)got.size());
        RS_CHECK(encode(back) == want);
    }
}

static void guarded_decoders_take_every_valid_message()
{
    check_roundtrips<imu_t>(rnd_imu, 200);
    check_roundtrips<camera_fix_t>(rnd_fix, 300);
    check_roundtrips<ins_t>(rnd_ins, 300);
    check_roundtrips<image_t>(rnd_image, 300);
}

// The issue-14 message: ntags -1 makes the generated decoder throw; 0x7fffffff makes it allocate 8 GB first.
static void camera_fix_with_impossible_ntags_is_malformed_not_a_crash()
{
    camera_fix_t m = rnd_fix();
    m.ntags = 0;
    m.tag_ids.clear();
    const std::vector<uint8_t> good = encode(m);
    const size_t off = good.size() - 4;  // ntags is the last fixed field; tag_ids follow it
    bool threw = false;
    {
        std::vector<uint8_t> b = good;
        put_be32(b, off, -1);
        camera_fix_t raw;
        try {
            raw.decode(b.data(), 0, (int)b.size());
        } catch (const std::length_error &) {
            threw = true;
        }
    }
    RS_CHECK_MSG(threw, "lcm-gen's decoder no longer throws on ntags = -1 (the guard is still needed for 0x7fffffff)");
    for (int32_t bad : {-1, INT32_MIN, 0x7fffffff, 1, 1000}) {
        std::vector<uint8_t> b = good;
        put_be32(b, off, bad);
        camera_fix_t d;
        RS_CHECK_MSG(!codec::decode_guarded(d, b.data(), (int)b.size()), "ntags %d", bad);
        b.resize(b.size() + 4 * 3, 0);  // three tags' worth of bytes: only ntags = 3 fits them
        RS_CHECK(!codec::decode_guarded(d, b.data(), (int)b.size()));
    }
}

static void image_and_ins_with_bad_lengths_are_malformed()
{
    image_t im = rnd_image();
    im.pixel_format = "Mono8";
    im.size = 16;
    im.data.assign(16, 7);
    const std::vector<uint8_t> good = encode(im);
    const size_t fmt_off = 8 + codec::kHeaderBytes + 12;
    const size_t size_off = fmt_off + 4 + 6 + 1 + 8 + 4 + 4 + 8;
    for (int32_t bad : {0, -1, INT32_MIN, 0x7fffffff, 7, 1000}) {  // 0: lcm-gen's assign(len - 1) throws
        std::vector<uint8_t> b = good;
        put_be32(b, fmt_off, bad);
        image_t d;
        RS_CHECK_MSG(!codec::decode_guarded(d, b.data(), (int)b.size()), "pixel_format length %d", bad);
    }
    for (int32_t bad : {-1, INT32_MIN, 0x7fffffff, 17, 15}) {
        std::vector<uint8_t> b = good;
        put_be32(b, size_off, bad);
        image_t d;
        RS_CHECK_MSG(!codec::decode_guarded(d, b.data(), (int)b.size()), "size %d", bad);
    }
    ins_t ins = rnd_ins();
    ins.nblocks = 1;
    ins.blocks = {"ATITUD"};
    const std::vector<uint8_t> g2 = encode(ins);
    const size_t nb_off = g2.size() - 80 - (4 + 7) - 4;   // 80: the fields after blocks (kInsAfterBlocks)
    {
        std::vector<uint8_t> b = g2;
        ins_t d;
        RS_CHECK(codec::decode_guarded(d, b.data(), (int)b.size()) && d.blocks.size() == 1 && d.blocks[0] == "ATITUD");
    }
    for (int32_t bad : {-1, INT32_MIN, 0x7fffffff, 2, 1000000}) {
        std::vector<uint8_t> b = g2;
        put_be32(b, nb_off, bad);
        ins_t d;
        RS_CHECK_MSG(!codec::decode_guarded(d, b.data(), (int)b.size()), "nblocks %d", bad);
    }
    for (int32_t bad : {0, -1, 0x7fffffff, 100}) {
        std::vector<uint8_t> b = g2;
        put_be32(b, nb_off + 4, bad);
        ins_t d;
        RS_CHECK_MSG(!codec::decode_guarded(d, b.data(), (int)b.size()), "block string length %d", bad);
    }
}

static void random_bytes_never_throw()
{
    std::vector<uint8_t> b;
    for (int k = 0; k < 20000; k++) {
        b.resize(rng() % 700);
        for (auto &x : b)
            x = (uint8_t)rng();
        // a right fingerprint in front half of the time, so the walks are exercised past the hash
        if (b.size() >= 8 && (k & 1)) {
            const int64_t hashes[] = {camera_fix_t::getHash(), ins_t::getHash(), image_t::getHash(), imu_t::getHash()};
            const uint64_t h = __builtin_bswap64((uint64_t)hashes[(k >> 1) & 3]);
            std::memcpy(b.data(), &h, 8);
        }
        camera_fix_t f;
        ins_t i;
        image_t im;
        imu_t u;
        codec::decode_guarded(f, b.data(), (int)b.size());
        codec::decode_guarded(i, b.data(), (int)b.size());
        codec::decode_guarded(im, b.data(), (int)b.size());
        codec::imu_decode(u, b.data(), (int)b.size());
    }
    camera_fix_t none;
    RS_CHECK(!codec::decode_guarded(none, nullptr, 0));
}

int main()
{
    RS_RUN(imu_fixed_decoder_gives_the_generated_decoders_fields);
    RS_RUN(pose_fixed_encoder_gives_the_generated_encoders_bytes);
    RS_RUN(guarded_decoders_take_every_valid_message);
    RS_RUN(camera_fix_with_impossible_ntags_is_malformed_not_a_crash);
    RS_RUN(image_and_ins_with_bad_lengths_are_malformed);
    RS_RUN(random_bytes_never_throw);
    RS_DONE();
}
