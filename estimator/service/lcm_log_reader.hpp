// Reading and writing LCM log files for the replay (lcm-logger's format; the reader resyncs on a corrupt record).
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

namespace rigsync {

struct LogRecord {
    int64_t eventnum = 0;
    int64_t timestamp_us = 0;
    std::string_view channel;  // valid until the next call, like data
    const uint8_t *data = nullptr;
    int32_t datalen = 0;
};

// Reads a log mapped in memory (no copy), or through a large buffer when the file cannot be mapped.
class LcmLogReader {
public:
    explicit LcmLogReader(const std::string &path);
    ~LcmLogReader();
    LcmLogReader(const LcmLogReader &) = delete;
    LcmLogReader &operator=(const LcmLogReader &) = delete;
    bool good() const { return f_ != nullptr || map_ != nullptr; }
    // The next record; false at the end of the file. `channel` and `data` stay valid until the next call.
    bool next(LogRecord &r);
    int64_t skipped_bytes() const { return skipped_; }

private:
    bool fill(size_t need);  // at least `need` bytes available from pos_, false at EOF
    FILE *f_ = nullptr;
    const uint8_t *map_ = nullptr;
    size_t map_len_ = 0;
    std::vector<uint8_t> buf_;
    const uint8_t *base_ = nullptr;  // map_ or buf_.data()
    size_t pos_ = 0, end_ = 0;
    int64_t skipped_ = 0;
};

// Writes events into a log through a large buffer; event numbers count from 0 like lcm::LogFile's.
class LcmLogWriter {
public:
    explicit LcmLogWriter(const std::string &path);
    ~LcmLogWriter();
    LcmLogWriter(const LcmLogWriter &) = delete;
    LcmLogWriter &operator=(const LcmLogWriter &) = delete;
    bool good() const { return f_ != nullptr && ok_; }
    // An LCM message (anything with getEncodedSize/encode), encoded straight into the buffer.
    template <class T>
    void write(const std::string &channel, int64_t timestamp_us, const T &m)
    {
        const int len = m.getEncodedSize();
        uint8_t *dst = begin_event(channel, timestamp_us, len);
        if (dst && m.encode(dst, 0, len) != len)
            ok_ = false;
    }
    // Room for an event of len bytes, to be filled by the caller before the next call.
    uint8_t *reserve(const std::string &channel, int64_t timestamp_us, int len)
    {
        return begin_event(channel, timestamp_us, len);
    }
    bool close();  // flushes; false when any write failed

private:
    uint8_t *begin_event(const std::string &channel, int64_t timestamp_us, int len);
    void flush();
    FILE *f_ = nullptr;
    std::vector<uint8_t> buf_;
    size_t n_ = 0;
    int64_t eventnum_ = 0;
    bool ok_ = true;
};

}  // namespace rigsync
