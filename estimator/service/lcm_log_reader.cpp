// LCM log reading with a large buffer: sync word, event number, timestamp, channel and data, all big-endian.
#include "lcm_log_reader.hpp"

#include <cstring>

namespace rigsync {

static const uint32_t kLogSync = 0xEDA1DA01u;
static const int32_t kMaxChannel = 256;
static const int32_t kMaxData = 256 * 1024 * 1024;

static uint32_t be32(const uint8_t *p) { return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]; }
static uint64_t be64(const uint8_t *p) { return (uint64_t)be32(p) << 32 | be32(p + 4); }

LcmLogReader::LcmLogReader(const std::string &path) : buf_(1 << 20)
{
    f_ = std::fopen(path.c_str(), "rb");
}

LcmLogReader::~LcmLogReader()
{
    if (f_)
        std::fclose(f_);
}

bool LcmLogReader::fill(size_t need)
{
    if (end_ - pos_ >= need)
        return true;
    // move the unread tail to the front, grow when one record is larger than the buffer
    std::memmove(buf_.data(), buf_.data() + pos_, end_ - pos_);
    end_ -= pos_;
    pos_ = 0;
    if (buf_.size() < need)
        buf_.resize(need);
    while (end_ < need) {
        const size_t n = std::fread(buf_.data() + end_, 1, buf_.size() - end_, f_);
        if (n == 0)
            return false;
        end_ += n;
    }
    return true;
}

bool LcmLogReader::next(LogRecord &r)
{
    const size_t head = 4 + 8 + 8 + 4 + 4;
    for (;;) {
        if (!fill(head))
            return false;
        const uint8_t *p = buf_.data() + pos_;
        if (be32(p) != kLogSync) {
            pos_++;  // not at a record: search for the next sync word
            skipped_++;
            continue;
        }
        const int32_t clen = (int32_t)be32(p + 20), dlen = (int32_t)be32(p + 24);
        if (clen <= 0 || clen > kMaxChannel || dlen < 0 || dlen > kMaxData) {
            pos_++;
            skipped_++;
            continue;
        }
        if (!fill(head + (size_t)clen + (size_t)dlen))
            return false;  // a truncated last record
        p = buf_.data() + pos_;
        r.eventnum = (int64_t)be64(p + 4);
        r.timestamp_us = (int64_t)be64(p + 12);
        r.channel.assign((const char *)p + head, (size_t)clen);
        r.data = p + head + clen;
        r.datalen = dlen;
        pos_ += head + (size_t)clen + (size_t)dlen;
        return true;
    }
}

}  // namespace rigsync
