// Guarded LCM decoding (wire-layout walks that allocate nothing) and the fixed-offset imu_t / pose_t codecs.
#include "lcm_codec.hpp"

#include <cstring>

namespace rigsync::codec {

namespace {

uint64_t be64(const uint8_t *p)
{
    uint64_t v;
    std::memcpy(&v, p, 8);
    return __builtin_bswap64(v);
}
uint32_t be32(const uint8_t *p)
{
    uint32_t v;
    std::memcpy(&v, p, 4);
    return __builtin_bswap32(v);
}
double f64(const uint8_t *p)
{
    const uint64_t u = be64(p);
    double d;
    std::memcpy(&d, &u, 8);
    return d;
}
float f32(const uint8_t *p)
{
    const uint32_t u = be32(p);
    float f;
    std::memcpy(&f, &u, 4);
    return f;
}
void put64(uint8_t *p, uint64_t v)
{
    v = __builtin_bswap64(v);
    std::memcpy(p, &v, 8);
}
void putf64(uint8_t *p, double d)
{
    uint64_t u;
    std::memcpy(&u, &d, 8);
    put64(p, u);
}

// A read position in a message that fails (and stays failed) as soon as the layout needs a byte that is not there.
class Walk {
public:
    Walk(const void *data, int len) : p_(static_cast<const uint8_t *>(data)), left_(len) {}
    bool hash(int64_t h)
    {
        if (left_ < 8 || (int64_t)be64(p_) != h)
            return fail();
        return skip(8);
    }
    bool skip(int64_t n)
    {
        if (!ok_ || n < 0 || n > left_)
            return fail();
        p_ += n;
        left_ -= (int)n;
        return true;
    }
    bool count(int32_t &n)  // an array length: never negative
    {
        if (!ok_ || left_ < 4)
            return fail();
        n = (int32_t)be32(p_);
        if (n < 0)
            return fail();
        return skip(4);
    }
    // int32 length including the terminating NUL, then the bytes: the length is at least 1, the last byte is the
    // NUL and no other byte is one (lcm-gen's decoder would keep the bytes after an inner NUL, its encoder drop them)
    bool string()
    {
        int32_t n = 0;
        if (!count(n) || n < 1 || n > left_ || p_[n - 1] != 0 || std::memchr(p_, 0, (size_t)n - 1) != nullptr)
            return fail();
        return skip(n);
    }
    int end(int len) const { return ok_ ? len - left_ : -1; }

private:
    bool fail()
    {
        ok_ = false;
        return false;
    }
    const uint8_t *p_;
    int left_;
    bool ok_ = true;
};

// Fixed field bytes between the variable-length fields of each type, in .lcm order (lcmtypes/*.lcm).
constexpr int kFixBeforeNtags = kHeaderBytes + 3 * 8 + 9 * 8 + 1 + 4 * 8 + 9 * 8 + 8;
constexpr int kImageBeforeFormat = kHeaderBytes + 3 * 4;
constexpr int kImageBeforeSize = 1 + 8 + 4 + 4 + 8;
constexpr int kImageAfterData = 1;
constexpr int kInsBeforeBlocks = kHeaderBytes + 1 + 1 + 8 + 3 * 8 + 4 * 8 + 3 * 8 + 3 * 3 * 8 + 3 * 8 + 3 * 8 +
                                 3 * 8 + 3 * 8 + 3 * 8 + 1 + 4 + 8 + 2 * 4 + 4 * 4 + 3 * 4 + 4 + 8 * 1 + 8;
constexpr int kInsAfterBlocks = 3 * 4 + 1 + 1 + 3 * 8 + 3 * 8 + 4 + 1 + 1 + 8 + 4;

}  // namespace

int wire_size(const camera_fix_t *, const void *data, int len)
{
    Walk w(data, len);
    int32_t ntags = 0;
    w.hash(camera_fix_t::getHash()) && w.skip(kFixBeforeNtags) && w.count(ntags) && w.skip(4LL * ntags);
    return w.end(len);
}

int wire_size(const image_t *, const void *data, int len)
{
    Walk w(data, len);
    int32_t size = 0;
    w.hash(image_t::getHash()) && w.skip(kImageBeforeFormat) && w.string() && w.skip(kImageBeforeSize) &&
        w.count(size) && w.skip(size) && w.skip(kImageAfterData);
    return w.end(len);
}

int wire_size(const ins_t *, const void *data, int len)
{
    Walk w(data, len);
    int32_t nblocks = 0;
    if (w.hash(ins_t::getHash()) && w.skip(kInsBeforeBlocks) && w.count(nblocks))
        for (int32_t i = 0; i < nblocks && w.string(); i++) {
        }
    w.skip(kInsAfterBlocks);
    return w.end(len);
}

int wire_size(const imu_t *, const void *data, int len)
{
    Walk w(data, len);
    w.hash(imu_t::getHash()) && w.skip(kImuBytes - 8);
    return w.end(len);
}

bool imu_decode_fixed(imu_t &m, const void *data, int len)
{
    const uint8_t *p = (const uint8_t *)data;
    if (!p || len != kImuBytes || (int64_t)be64(p) != imu_t::getHash())
        return false;
    p += 8;
    m.header.t_ns = (int64_t)be64(p);
    m.header.t_host_ns = (int64_t)be64(p + 8);
    m.header.t_dev = (int64_t)be64(p + 16);
    m.header.seq = (int64_t)be64(p + 24);
    m.header.sync = (int8_t)p[32];
    m.header.t_sigma_ns = f32(p + 33);
    p += kHeaderBytes;
    for (int i = 0; i < 3; i++) {
        m.gyro_rad_s[i] = f64(p + 8 * i);
        m.accel_m_s2[i] = f64(p + 24 + 8 * i);
        m.dtheta_rad[i] = f64(p + 48 + 8 * i);
        m.dvel_m_s[i] = f64(p + 72 + 8 * i);
    }
    p += 96;
    m.temperature_c = f32(p);
    m.aux_voltage_v = f32(p + 4);
    m.counter = (int32_t)be32(p + 8);
    m.startup_flags = (int32_t)be32(p + 12);
    m.operation_flags = (int32_t)be32(p + 16);
    m.bit_flags = (int32_t)be32(p + 20);
    return true;
}

void pose_encode_fixed(const pose_t &m, uint8_t *p)
{
    put64(p, (uint64_t)pose_t::getHash());
    p += 8;
    put64(p, (uint64_t)m.header.t_ns);
    put64(p + 8, (uint64_t)m.header.t_host_ns);
    put64(p + 16, (uint64_t)m.header.t_dev);
    put64(p + 24, (uint64_t)m.header.seq);
    p[32] = (uint8_t)m.header.sync;
    uint32_t f;
    std::memcpy(&f, &m.header.t_sigma_ns, 4);
    f = __builtin_bswap32(f);
    std::memcpy(p + 33, &f, 4);
    p += kHeaderBytes;
    auto arr = [&](const double *v, int n) {
        for (int i = 0; i < n; i++)
            putf64(p + 8 * i, v[i]);
        p += 8 * n;
    };
    arr(m.p_m, 3);
    arr(m.v_m_s, 3);
    arr(m.q_site_from_body, 4);
    arr(m.cov_p_m2, 9);
    arr(m.cov_v_m2_s2, 9);
    arr(m.cov_att_rad2, 9);
    arr(m.accel_bias_m_s2, 3);
    arr(m.gyro_bias_rad_s, 3);
    p[0] = (uint8_t)m.aiding;
    p[1] = (uint8_t)m.reliable;
    p += 2;
    arr(&m.since_fix_s, 1);
    arr(&m.horiz_err_2sigma_m, 1);
}

}  // namespace rigsync::codec
