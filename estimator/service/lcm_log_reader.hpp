// A buffered reader of LCM log files for the replay (same format as lcm-logger; resyncs on a corrupt record).
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace rigsync {

struct LogRecord {
    int64_t eventnum = 0;
    int64_t timestamp_us = 0;
    std::string channel;
    const uint8_t *data = nullptr;
    int32_t datalen = 0;
};

class LcmLogReader {
public:
    explicit LcmLogReader(const std::string &path);
    ~LcmLogReader();
    bool good() const { return f_ != nullptr; }
    // The next record; false at the end of the file. `data` stays valid until the next call.
    bool next(LogRecord &r);
    int64_t skipped_bytes() const { return skipped_; }

private:
    bool fill(size_t need);  // at least `need` bytes buffered from pos_, false at EOF
    FILE *f_ = nullptr;
    std::vector<uint8_t> buf_;
    size_t pos_ = 0, end_ = 0;
    int64_t skipped_ = 0;
};

}  // namespace rigsync
