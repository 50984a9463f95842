// rs_cxx_service: how a C++ service (rigsync-estimator, rigsync-tags) is a service: CLI, signals, sd_notify, watchdog, HEALTH.
//
// The same conventions as the C services' core (logger/core/rs_service.c, rs_app.c):
// - CLI: long options only (`--name VALUE` or `--name=VALUE`), `--lcm URL` defaulting to kDefaultLcmUrl,
//   one `--X-channel NAME` per channel, `--help` (exit 0), `--version` (exit 0); a bad option is exit 2 with
//   a message naming it.
// - SIGINT, SIGTERM and SIGHUP stop the service cleanly: the loop ends, a final HEALTH goes out, exit 0.
//   SIGPIPE is ignored.
// - sd_notify (the NOTIFY_SOCKET datagram protocol, no libsystemd needed): READY=1 once the service listens,
//   WATCHDOG=1 at least every second and at least twice per WATCHDOG_USEC, STOPPING=1 at the end.
// - HEALTH (health_t on channel HEALTH) at 1 Hz, the first right at start-up. The service fills its counters;
//   the helper stamps the header (CLOCK_MONOTONIC), numbers it, and adds what it counts itself: messages
//   rejected as malformed (extra "malformed", also counted in errors).
#pragma once

#include <lcm/lcm-cpp.hpp>
#include <rigsync/health_t.hpp>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <mutex>
#include <string>
#include <vector>

namespace rigsync::service {

constexpr const char *kDefaultLcmUrl = "udpm://239.255.76.67:7667?ttl=0";

// Input queues: LCM keeps 30 messages per subscription by default and drops the rest silently while the
// service's thread is busy or descheduled (issue 13: 28 of 1078 poses lost on a loaded machine). The inputs
// queue this many instead: 10 s of a 1 kHz IMU, longer than a watchdog period (5 s) lets the service stall,
// so no burst that a stall releases overflows them. Full, such a queue holds about 3 MB of short messages.
constexpr int kInputQueueMessages = 10000;

int64_t monotonic_ns();

// The command line: common options plus the service's own, and the usage text built from them.
class Cli {
public:
    enum Result { run, exit_ok, exit_usage };

    // name: rigsync-<x>; synopsis: the usage lines; summary: what the service does (for --help)
    Cli(std::string name, std::string synopsis, std::string summary);

    // --name ARG: set() gets the value and returns false after printing why it is bad
    void value(const char *name, const char *arg, const char *help, std::function<bool(const std::string &)> set);
    void string(const char *name, const char *arg, const char *help, std::string *dst);
    void flag(const char *name, const char *help, std::function<void()> set);
    void flag(const char *name, const char *help, bool *dst);
    // --name-channel NAME, defaulting to *dst as it is now
    void channel(const char *name, std::string *dst, const char *what);
    // --name ARG...: every following argument up to the next one starting with "--"
    void list(const char *name, const char *arg, const char *help, std::vector<std::string> *dst);
    // another spelling of an option declared before (kept for old command lines; not in --help)
    void alias(const char *alias, const char *name);
    // a number in [lo, hi] or the error "<service>: --name: 'x' is not a number in [lo, hi]"
    std::function<bool(const std::string &)> number(const char *name, double lo, double hi,
                                                    std::function<void(double)> set) const;

    Result parse(int argc, char **argv);
    void usage(FILE *f) const;
    const std::string &name() const { return name_; }

    std::string lcm_url = kDefaultLcmUrl;
    // --check-config: the service checks its options and files (rig, tuning) and the LCM URL, then exits
    bool check_config = false;

private:
    struct Opt {
        std::string name, arg, help;
        enum Kind { value, flag, list } kind;
        std::function<bool(const std::string &)> set;
        std::function<void()> on;
        std::vector<std::string> *many = nullptr;
        bool hidden = false;
    };
    const Opt *find(const std::string &name) const;
    std::string name_, synopsis_, summary_;
    std::vector<Opt> opts_;
};

// --check-config's end: the LCM URL starts a provider; prints "<name>: configuration ok" and returns 0, else the
// reason and 2
int check_config_done(const std::string &name, const std::string &lcm_url);

// sd_notify over NOTIFY_SOCKET; nothing when the variable is unset (not under systemd)
void notify(const char *state);

// The running service: signals, the loop, the watchdog and HEALTH.
class Service {
public:
    // Installs the signal handlers. name: rigsync-<x> (HEALTH's service field)
    explicit Service(std::string name);

    static bool stopping();
    static void request_stop();

    // One message its guarded decoder rejected (any thread).
    void count_malformed() { malformed_.fetch_add(1, std::memory_order_relaxed); }
    int64_t malformed() const { return malformed_.load(std::memory_order_relaxed); }

    // Subscribes a raw handler to channel with the input queue above.
    template <class H>
    lcm::Subscription *subscribe(lcm::LCM &lcm, const std::string &channel,
                                 void (H::*fn)(const lcm::ReceiveBuffer *, const std::string &), H *h)
    {
        lcm::Subscription *s = lcm.subscribe(channel, fn, h);
        if (s)
            s->setQueueCapacity(kInputQueueMessages);
        return s;
    }

    // Runs until SIGINT/SIGTERM/SIGHUP (or request_stop): READY=1, LCM messages handled as they come, HEALTH at
    // 1 Hz filled by fill(), watchdog pings; then STOPPING=1 and a final HEALTH. publish_mutex (optional) is held
    // around each HEALTH publish when other threads publish on the same lcm. Returns the exit code.
    int run(lcm::LCM &lcm, const std::function<void(health_t &)> &fill, std::mutex *publish_mutex = nullptr);

    // The watchdog ping interval, ns: min(1 s, WATCHDOG_USEC / 2); 0 without a watchdog.
    int64_t watchdog_interval_ns() const { return watchdog_ns_; }

private:
    void publish_health(lcm::LCM &lcm, const std::function<void(health_t &)> &fill, std::mutex *mu);
    std::string name_;
    std::atomic<int64_t> malformed_{0};
    int64_t health_seq_ = 0;
    int64_t watchdog_ns_ = 0;
};

}  // namespace rigsync::service
