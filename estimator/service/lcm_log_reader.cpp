// LCM log reading (memory-mapped, or buffered) and buffered writing: sync word, event number, timestamp,
// channel and data, all big-endian.
#include "lcm_log_reader.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>

namespace rigsync {

static const uint32_t kLogSync = 0xEDA1DA01u;
static const int32_t kMaxChannel = 256;
static const int32_t kMaxData = 256 * 1024 * 1024;
static const size_t kHead = 4 + 8 + 8 + 4 + 4;

static uint32_t be32(const uint8_t *p) { return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]; }
static uint64_t be64(const uint8_t *p) { return (uint64_t)be32(p) << 32 | be32(p + 4); }
static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}
static void put64(uint8_t *p, uint64_t v)
{
    put32(p, (uint32_t)(v >> 32));
    put32(p + 4, (uint32_t)v);
}

LcmLogReader::LcmLogReader(const std::string &path)
{
    // a regular file is mapped whole (read-only, private); anything else (a pipe, an empty file) is read
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd >= 0) {
        struct stat st;
        if (fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) {
            void *m = mmap(nullptr, (size_t)st.st_size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
            if (m != MAP_FAILED) {
                map_ = (const uint8_t *)m;
                map_len_ = (size_t)st.st_size;
                madvise(m, map_len_, MADV_SEQUENTIAL);
                base_ = map_;
                end_ = map_len_;
            }
        }
        ::close(fd);
    }
    if (!map_) {
        f_ = std::fopen(path.c_str(), "rb");
        buf_.resize(1 << 20);
        base_ = buf_.data();
    }
}

LcmLogReader::~LcmLogReader()
{
    if (map_)
        munmap((void *)map_, map_len_);
    if (f_)
        std::fclose(f_);
}

bool LcmLogReader::fill(size_t need)
{
    if (end_ - pos_ >= need)
        return true;
    if (map_)
        return false;
    // move the unread tail to the front, grow (doubling, as bytes come) when one record is larger than the
    // buffer: a corrupt length of 200 MB near the end of a small piped log costs no 200 MB buffer
    if (pos_ > 0) {
        std::memmove(buf_.data(), buf_.data() + pos_, end_ - pos_);
        end_ -= pos_;
        pos_ = 0;
    }
    while (end_ < need) {
        if (end_ == buf_.size())
            buf_.resize(std::min(need, 2 * buf_.size()));
        base_ = buf_.data();
        const size_t n = std::fread(buf_.data() + end_, 1, buf_.size() - end_, f_);
        if (n == 0)
            return false;
        end_ += n;
    }
    return true;
}

// A record header at p (n bytes readable from p): its whole length, or 0 when the header is not one.
static size_t record_len(const uint8_t *p, size_t n)
{
    if (n < kHead || be32(p) != kLogSync)
        return 0;
    const int32_t clen = (int32_t)be32(p + 20), dlen = (int32_t)be32(p + 24);
    if (clen <= 0 || clen > kMaxChannel || dlen < 0 || dlen > kMaxData)
        return 0;
    return kHead + (size_t)clen + (size_t)dlen;
}

// A record at p whose end is followed by another sync word, or by the end of the readable bytes (then it may
// run past them: not known to be corrupt).
static bool record_chained(const uint8_t *p, size_t n)
{
    const size_t len = record_len(p, n);
    return len > 0 && (len + 4 > n || be32(p + len) == kLogSync);
}

bool LcmLogReader::next(LogRecord &r)
{
    for (;;) {
        if (!fill(kHead)) {
            skipped_ += (int64_t)(end_ - pos_);  // a tail too short to be a record
            pos_ = end_;
            return false;
        }
        const uint8_t *p = base_ + pos_;
        if (be32(p) != kLogSync) {
            // not at a record: search for the next sync word's first byte
            const void *q = std::memchr(p + 1, 0xED, end_ - pos_ - 1);
            const size_t step = q ? (size_t)((const uint8_t *)q - p) : end_ - pos_;
            pos_ += step;
            skipped_ += (int64_t)step;
            continue;
        }
        const size_t len = record_len(p, end_ - pos_);
        if (len == 0) {
            pos_++;
            skipped_++;
            continue;
        }
        // the record stands when the next begins right after it, or the file ends within a sync word of it
        const bool room = fill(len + 4);
        p = base_ + pos_;
        const size_t avail = end_ - pos_;
        bool ok = room ? be32(p + len) == kLogSync : avail >= len;
        if (!ok && avail >= len) {
            // garbage follows: the record is still whole unless a chained record starts inside it (then its
            // length is corrupt and that record is the true next one)
            ok = true;
            for (size_t k = 1; k < len && ok; k++)
                ok = !(p[k] == 0xED && record_chained(p + k, avail - k));
        }
        if (!ok) {
            pos_++;  // a corrupt length, or a truncated last record: resync on the next sync word
            skipped_++;
            continue;
        }
        r.eventnum = (int64_t)be64(p + 4);
        r.timestamp_us = (int64_t)be64(p + 12);
        const int32_t clen = (int32_t)be32(p + 20);
        r.channel = std::string_view((const char *)p + kHead, (size_t)clen);
        r.data = p + kHead + clen;
        r.datalen = (int32_t)(len - kHead - (size_t)clen);
        pos_ += len;
        return true;
    }
}

LcmLogWriter::LcmLogWriter(const std::string &path) : buf_(4 << 20)
{
    f_ = std::fopen(path.c_str(), "wb");
}

LcmLogWriter::~LcmLogWriter() { close(); }

void LcmLogWriter::flush()
{
    if (f_ && n_ > 0 && std::fwrite(buf_.data(), 1, n_, f_) != n_)
        ok_ = false;
    n_ = 0;
}

uint8_t *LcmLogWriter::begin_event(const std::string &channel, int64_t timestamp_us, int len)
{
    if (!f_ || len < 0) {
        ok_ = false;
        return nullptr;
    }
    const size_t need = kHead + channel.size() + (size_t)len;
    if (n_ + need > buf_.size())
        flush();
    if (need > buf_.size())
        buf_.resize(need);
    uint8_t *p = buf_.data() + n_;
    put32(p, kLogSync);
    put64(p + 4, (uint64_t)eventnum_++);
    put64(p + 12, (uint64_t)timestamp_us);
    put32(p + 20, (uint32_t)channel.size());
    put32(p + 24, (uint32_t)len);
    std::memcpy(p + kHead, channel.data(), channel.size());
    n_ += need;
    return p + kHead + channel.size();
}

bool LcmLogWriter::close()
{
    if (!f_)
        return false;
    flush();
    if (std::fclose(f_) != 0)
        ok_ = false;
    f_ = nullptr;
    return ok_;
}

}  // namespace rigsync
