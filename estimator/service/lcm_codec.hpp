// The LCM wire formats the C++ services read and write: guarded decoders for every input type and the fixed-offset imu_t / pose_t codecs.
//
// Guarded decoding. lcm-gen's C++ decoders trust the lengths in the message: `ntags = -1` makes
// `tag_ids.resize(-1)` throw std::length_error, `ntags = 0x7fffffff` allocates 8 GB before it finds the bytes
// missing, and a string length of 0 or below throws from std::string::assign. A subscriber must survive any
// bytes, so every message first goes through a walk of its wire layout that allocates nothing: the hash, then
// each array and string length against the bytes that remain. Only a message whose walk ends exactly at its
// last byte reaches the generated decoder. A false return means "malformed": count it and go on.
//
// Fixed offsets. imu_t and pose_t have no variable-length field, so their encodings are fixed-offset records
// (the replay's hot path reads and writes them directly). tests/unit/test_lcm_codec.cpp checks that both give the
// bytes lcm-gen's code gives, and that the walks agree with getEncodedSize() on random messages.
#pragma once

#include <rigsync/camera_fix_t.hpp>
#include <rigsync/image_t.hpp>
#include <rigsync/imu_t.hpp>
#include <rigsync/ins_t.hpp>
#include <rigsync/pose_t.hpp>

#include <cstdint>

namespace rigsync::codec {

// Encoded size (hash included) the layout in data declares, or -1 when the hash is wrong, a length is negative
// or the bytes end before the layout does. Nothing is allocated.
int wire_size(const camera_fix_t *, const void *data, int len);
int wire_size(const ins_t *, const void *data, int len);
int wire_size(const image_t *, const void *data, int len);
int wire_size(const imu_t *, const void *data, int len);

// Decodes data into m when it is exactly one well-formed T; false (m unspecified) otherwise. Never throws for
// bad bytes, never allocates more than the message holds.
template <class T>
bool decode_guarded(T &m, const void *data, int len)
{
    if (!data || len <= 0 || wire_size(static_cast<const T *>(nullptr), data, len) != len)
        return false;
    return m.decode(data, 0, len) == len;
}

// imu_t at fixed offsets, the same fields as the generated decoder; false when len or the hash is not imu_t's.
constexpr int kHeaderBytes = 4 * 8 + 1 + 4;
constexpr int kImuBytes = 8 + kHeaderBytes + 4 * 3 * 8 + 2 * 4 + 4 * 4;
bool imu_decode_fixed(imu_t &m, const void *data, int len);
// imu_t: the fixed-offset decoder, else the guarded generated one (a foreign fingerprint fails both)
inline bool imu_decode(imu_t &m, const void *data, int len)
{
    return imu_decode_fixed(m, data, len) || decode_guarded(m, data, len);
}

// pose_t at fixed offsets into kPoseBytes bytes at p, in the generated encoder's order: the same bytes.
constexpr int kPoseBytes = 8 + kHeaderBytes + 43 * 8 + 2 + 2 * 8;
void pose_encode_fixed(const pose_t &m, uint8_t *p);

}  // namespace rigsync::codec
