// libFuzzer target: the replay's LCM log reader on any file, both ways it reads one: memory-mapped (a regular
// file) and buffered (a pipe). Each byte is either in an event or counted as skipped, and both ways agree.
#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "lcm_log_reader.hpp"

namespace
{

struct Ev {
    int64_t num, ts;
    std::string ch;
    std::vector<uint8_t> data;
    bool operator==(const Ev &o) const { return num == o.num && ts == o.ts && ch == o.ch && data == o.data; }
};

int64_t read_all(const std::string &path, std::vector<Ev> &out, int64_t &skipped)
{
    rigsync::LcmLogReader rd(path);
    if (!rd.good())
        __builtin_trap();
    rigsync::LogRecord r;
    int64_t bytes = 0;
    while (rd.next(r)) {
        if (r.channel.empty() || r.channel.size() > 256 || r.datalen < 0)
            __builtin_trap();
        out.push_back({r.eventnum, r.timestamp_us, std::string(r.channel), {r.data, r.data + r.datalen}});
        bytes += 28 + (int64_t)r.channel.size() + r.datalen;
    }
    skipped = rd.skipped_bytes();
    return bytes;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > 60000)
        return 0;  // the pipe holds it whole (64 kB), no writer thread needed
    const int mfd = memfd_create("fuzz_log", MFD_CLOEXEC);
    if (mfd < 0)
        return 0;
    if (size && write(mfd, data, size) != (ssize_t)size) {
        close(mfd);
        return 0;
    }
    int p[2];
    if (pipe(p) != 0) {
        close(mfd);
        return 0;
    }
    if (size && write(p[1], data, size) != (ssize_t)size)
        __builtin_trap();
    close(p[1]);
    std::vector<Ev> a, b;
    int64_t skip_a = 0, skip_b = 0;
    const int64_t in_a = read_all("/proc/self/fd/" + std::to_string(mfd), a, skip_a);
    const int64_t in_b = read_all("/proc/self/fd/" + std::to_string(p[0]), b, skip_b);
    close(mfd);
    close(p[0]);
    if (in_a + skip_a != (int64_t)size || in_b + skip_b != (int64_t)size)
        __builtin_trap();  // a byte neither in an event nor skipped (or counted twice)
    if (!(a == b))
        __builtin_trap();  // the mapped and the buffered reads disagree
    return 0;
}
