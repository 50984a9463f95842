// rs_cxx_service: the C++ services' CLI, signals, sd_notify and watchdog, loop and 1 Hz HEALTH (see the header).
#include "rs_cxx_service.hpp"

#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <cstring>

#ifndef RIGSYNC_VERSION
#define RIGSYNC_VERSION "0.0.0"
#endif

namespace rigsync::service {

int64_t monotonic_ns()
{
    timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

// ---- CLI ----

Cli::Cli(std::string name, std::string synopsis, std::string summary)
    : name_(std::move(name)), synopsis_(std::move(synopsis)), summary_(std::move(summary))
{
    flag("check-config",
         "check the options and files (rig, tuning) and the LCM URL, then exit: 0 and\n"
         "'configuration ok', or 2 and what is wrong (rigsync config check)",
         &check_config);
}

int check_config_done(const std::string &name, const std::string &lcm_url)
{
    lcm::LCM probe(lcm_url);
    if (!probe.good()) {
        fprintf(stderr, "%s: --lcm: cannot start LCM on '%s'\n", name.c_str(), lcm_url.c_str());
        return 2;
    }
    printf("%s: configuration ok\n", name.c_str());
    return 0;
}

void Cli::value(const char *name, const char *arg, const char *help, std::function<bool(const std::string &)> set)
{
    opts_.push_back(Opt{name, arg, help, Opt::value, std::move(set), {}, nullptr, false});
}

void Cli::string(const char *name, const char *arg, const char *help, std::string *dst)
{
    value(name, arg, help, [dst](const std::string &v) {
        *dst = v;
        return true;
    });
}

void Cli::flag(const char *name, const char *help, std::function<void()> set)
{
    opts_.push_back(Opt{name, "", help, Opt::flag, {}, std::move(set), nullptr, false});
}

void Cli::flag(const char *name, const char *help, bool *dst)
{
    flag(name, help, [dst] { *dst = true; });
}

void Cli::channel(const char *name, std::string *dst, const char *what)
{
    const std::string help = std::string(what) + " channel (default " + *dst + ")";
    const std::string opt = std::string(name) + "-channel";
    const std::string me = name_;
    opts_.push_back(Opt{opt, "NAME", help, Opt::value,
                        [dst, me, opt](const std::string &v) {
                            if (v.empty()) {
                                fprintf(stderr, "%s: --%s: empty channel name\n", me.c_str(), opt.c_str());
                                return false;
                            }
                            *dst = v;
                            return true;
                        },
                        {}, nullptr, false});
}

void Cli::list(const char *name, const char *arg, const char *help, std::vector<std::string> *dst)
{
    opts_.push_back(Opt{name, arg, help, Opt::list, {}, {}, dst, false});
}

void Cli::alias(const char *alias, const char *name)
{
    const Opt *o = find(name);
    if (!o)
        return;
    Opt a = *o;
    a.name = alias;
    a.hidden = true;
    opts_.push_back(a);
}

std::function<bool(const std::string &)> Cli::number(const char *name, double lo, double hi,
                                                     std::function<void(double)> set) const
{
    const std::string me = name_, opt = name;
    return [me, opt, lo, hi, set](const std::string &s) {
        char *end = nullptr;
        const double v = std::strtod(s.c_str(), &end);
        if (s.empty() || *end || !(v >= lo && v <= hi)) {
            fprintf(stderr, "%s: --%s: '%s' is not a number in [%g, %g]\n", me.c_str(), opt.c_str(), s.c_str(), lo,
                    hi);
            return false;
        }
        set(v);
        return true;
    };
}

const Cli::Opt *Cli::find(const std::string &name) const
{
    for (const Opt &o : opts_)
        if (o.name == name)
            return &o;
    return nullptr;
}

void Cli::usage(FILE *f) const
{
    fprintf(f, "%s\n%s\n\n", synopsis_.c_str(), summary_.c_str());
    auto line = [f](const std::string &left, const std::string &help) {
        if (left.size() <= 26)
            fprintf(f, "  %-26s %s\n", left.c_str(), help.c_str());
        else
            fprintf(f, "  %s\n  %-26s %s\n", left.c_str(), "", help.c_str());
    };
    line("--lcm URL", std::string("LCM provider (default ") + kDefaultLcmUrl + ")");
    for (const Opt &o : opts_) {
        if (o.hidden)
            continue;
        std::string left = "--" + o.name;
        if (o.kind != Opt::flag)
            left += " " + o.arg;
        if (o.kind == Opt::list)
            left += "...";
        line(left, o.help);
    }
    line("--help", "this text");
    line("--version", "print the version");
    fprintf(f, "Health goes on HEALTH at 1 Hz; SIGINT, SIGTERM and SIGHUP stop the service after a last HEALTH.\n");
}

Cli::Result Cli::parse(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        std::string a = argv[i];
        if (a == "-h" || a == "--help") {
            usage(stdout);
            return exit_ok;
        }
        if (a == "--version") {
            printf("%s %s\n", name_.c_str(), RIGSYNC_VERSION);
            return exit_ok;
        }
        if (a.size() < 3 || a.compare(0, 2, "--") != 0) {
            fprintf(stderr, "%s: unexpected argument '%s' (see --help)\n", name_.c_str(), a.c_str());
            return exit_usage;
        }
        std::string key = a.substr(2), inline_value;
        const size_t eq = key.find('=');
        const bool has_inline = eq != std::string::npos;
        if (has_inline) {
            inline_value = key.substr(eq + 1);
            key.resize(eq);
        }
        auto take = [&](std::string &dst) {
            if (has_inline) {
                dst = inline_value;
                return true;
            }
            if (i + 1 >= argc) {
                fprintf(stderr, "%s: --%s needs a value (see --help)\n", name_.c_str(), key.c_str());
                return false;
            }
            dst = argv[++i];
            return true;
        };
        if (key == "lcm") {
            if (!take(lcm_url))
                return exit_usage;
            continue;
        }
        const Opt *o = find(key);
        if (!o) {
            fprintf(stderr, "%s: unknown option '%s' (see --help)\n", name_.c_str(), a.c_str());
            return exit_usage;
        }
        if (o->kind == Opt::flag) {
            if (has_inline) {
                fprintf(stderr, "%s: --%s takes no value\n", name_.c_str(), key.c_str());
                return exit_usage;
            }
            o->on();
        } else if (o->kind == Opt::list) {
            size_t n0 = o->many->size();
            if (has_inline)
                o->many->push_back(inline_value);
            while (i + 1 < argc && std::strncmp(argv[i + 1], "--", 2) != 0)
                o->many->push_back(argv[++i]);
            if (o->many->size() == n0) {
                fprintf(stderr, "%s: --%s needs %s...\n", name_.c_str(), key.c_str(), o->arg.c_str());
                return exit_usage;
            }
        } else {
            std::string v;
            if (!take(v) || !o->set(v))
                return exit_usage;
        }
    }
    if (lcm_url.empty()) {
        fprintf(stderr, "%s: --lcm: empty URL\n", name_.c_str());
        return exit_usage;
    }
    return run;
}

// ---- sd_notify ----

void notify(const char *state)
{
    const char *path = getenv("NOTIFY_SOCKET");
    if (!path || !path[0])
        return;
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    const size_t n = strlen(path);
    if (n >= sizeof(addr.sun_path) || (path[0] != '/' && path[0] != '@'))
        return;
    memcpy(addr.sun_path, path, n);
    socklen_t alen = (socklen_t)(offsetof(sockaddr_un, sun_path) + n);
    if (path[0] == '@')
        addr.sun_path[0] = '\0';  // abstract namespace: no terminating NUL counted
    else
        alen += 1;
    const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return;
    (void)sendto(fd, state, strlen(state), MSG_NOSIGNAL, (const sockaddr *)&addr, alen);
    close(fd);
}

// ---- the service ----

namespace {
volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

int64_t watchdog_from_env()
{
    const char *us = getenv("WATCHDOG_USEC");
    if (!us || !us[0])
        return 0;
    const char *pid = getenv("WATCHDOG_PID");
    if (pid && pid[0] && std::strtoll(pid, nullptr, 10) != (long long)getpid())
        return 0;  // meant for another process
    char *end = nullptr;
    const long long v = std::strtoll(us, &end, 10);
    if (*end || v <= 0)
        return 0;
    return std::min<int64_t>(1000000000LL, v * 1000LL / 2);
}
}  // namespace

Service::Service(std::string name) : name_(std::move(name))
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    sigaction(SIGHUP, &sa, nullptr);
    signal(SIGPIPE, SIG_IGN);
    watchdog_ns_ = watchdog_from_env();
}

bool Service::stopping() { return g_stop != 0; }
void Service::request_stop() { g_stop = 1; }

void Service::publish_health(lcm::LCM &lcm, const std::function<void(health_t &)> &fill, std::mutex *mu)
{
    health_t h{};
    h.header = header_t{};
    fill(h);
    const int64_t now = monotonic_ns();
    h.header.t_ns = now;
    h.header.t_host_ns = now;
    h.header.seq = health_seq_++;
    h.service = name_;
    const int64_t bad = malformed();
    h.errors += bad;
    h.extra_names.push_back("malformed");
    h.extra_values.push_back(bad);
    h.extra_values.resize(h.extra_names.size(), 0);
    h.nextra = (int32_t)h.extra_names.size();
    if (mu) {
        std::lock_guard<std::mutex> lk(*mu);
        lcm.publish("HEALTH", &h);
    } else {
        lcm.publish("HEALTH", &h);
    }
}

int Service::run(lcm::LCM &lcm, const std::function<void(health_t &)> &fill, std::mutex *publish_mutex)
{
    notify("READY=1");
    const int fd = lcm.getFileno();
    int64_t now = monotonic_ns();
    int64_t next_health = now;  // the first HEALTH right away: it says the service is up
    int64_t next_watchdog = watchdog_ns_ ? now : INT64_MAX;
    int rc = 0;
    while (!stopping()) {
        now = monotonic_ns();
        if (now >= next_watchdog) {
            notify("WATCHDOG=1");
            next_watchdog = std::max(next_watchdog + watchdog_ns_, now + watchdog_ns_ / 2);
        }
        if (now >= next_health) {
            publish_health(lcm, fill, publish_mutex);
            next_health += 1000000000LL;
            if (next_health < now)
                next_health = now + 1000000000LL;  // after a stall: one HEALTH, not a burst of them
        }
        const int64_t due = std::min(next_health, next_watchdog);
        const int timeout_ms = (int)std::max<int64_t>(0, std::min<int64_t>(100, (due - now + 999999) / 1000000));
        pollfd p{fd, POLLIN, 0};
        const int r = poll(&p, 1, timeout_ms);
        if (r < 0 && errno != EINTR) {
            fprintf(stderr, "%s: poll: %s\n", name_.c_str(), strerror(errno));
            rc = 1;
            break;
        }
        if (r > 0 && (p.revents & POLLIN) && lcm.handle() < 0) {
            fprintf(stderr, "%s: LCM receive failed\n", name_.c_str());
            rc = 1;
            break;
        }
    }
    notify("STOPPING=1");
    publish_health(lcm, fill, publish_mutex);
    return rc;
}

}  // namespace rigsync::service
