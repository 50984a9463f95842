// rigsync-estimator: the EKF service, live on LCM or offline on a log (--replay), deterministic.
#include <lcm/lcm-cpp.hpp>
#include <rigsync/health_t.hpp>

#include <poll.h>
#include <signal.h>
#include <time.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>

#include "estimator_lcm.hpp"
#include "lcm_log_reader.hpp"

using namespace rigsync;

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

struct Options {
    std::string rig, config, lcm_url, replay, out;
    std::string imu_ch = "IMU", fix_ch = "FIX", ins_ch = "INS", pose_ch = "POSE", innov_ch = "INNOVATION";
    bool quiet = false;
};

void usage(FILE *f)
{
    fprintf(f,
            "usage: rigsync-estimator --rig RIG.yaml [--config TUNING.yaml] [--lcm URL]\n"
            "       rigsync-estimator --rig RIG.yaml [--config TUNING.yaml] --replay LOG [--out OUT.lcm]\n"
            "options: --imu-channel IMU --fix-channel FIX --ins-channel INS --pose-channel POSE\n"
            "         --innovation-channel INNOVATION --quiet\n"
            "Live: subscribes to IMU, FIX, INS; publishes POSE (one per IMU sample after the start), INNOVATION\n"
            "and HEALTH. Replay: runs a log as fast as possible; the same log gives the same OUT bit for bit.\n");
}

bool parse_args(int argc, char **argv, Options &o)
{
    for (int i = 1; i < argc; i++) {
        const std::string a = argv[i];
        auto val = [&](std::string &dst) {
            if (i + 1 >= argc) {
                fprintf(stderr, "rigsync-estimator: %s needs a value\n", a.c_str());
                return false;
            }
            dst = argv[++i];
            return true;
        };
        bool ok = true;
        if (a == "--rig") ok = val(o.rig);
        else if (a == "--config") ok = val(o.config);
        else if (a == "--lcm") ok = val(o.lcm_url);
        else if (a == "--replay") ok = val(o.replay);
        else if (a == "--out") ok = val(o.out);
        else if (a == "--imu-channel") ok = val(o.imu_ch);
        else if (a == "--fix-channel") ok = val(o.fix_ch);
        else if (a == "--ins-channel") ok = val(o.ins_ch);
        else if (a == "--pose-channel") ok = val(o.pose_ch);
        else if (a == "--innovation-channel") ok = val(o.innov_ch);
        else if (a == "--quiet") o.quiet = true;
        else if (a == "-h" || a == "--help") {
            usage(stdout);
            exit(0);
        } else {
            fprintf(stderr, "rigsync-estimator: unknown option '%s'\n", a.c_str());
            usage(stderr);
            return false;
        }
        if (!ok)
            return false;
    }
    if (o.rig.empty()) {
        fprintf(stderr, "rigsync-estimator: --rig RIG.yaml is required\n");
        usage(stderr);
        return false;
    }
    if (!o.out.empty() && o.replay.empty()) {
        fprintf(stderr, "rigsync-estimator: --out needs --replay\n");
        return false;
    }
    return true;
}

int64_t monotonic_ns()
{
    timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

// imu_t at fixed offsets (its encoding has no variable-length field): the replay's hot path. Falls back to the
// generated decoder (returns false) for anything but a well-formed message with the right fingerprint.
namespace fast {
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
constexpr int kHeaderBytes = 4 * 8 + 1 + 4;
constexpr int kImuBytes = 8 + kHeaderBytes + 4 * 3 * 8 + 2 * 4 + 4 * 4;

bool decode_imu(imu_t &m, const void *data, int len)
{
    const uint8_t *p = (const uint8_t *)data;
    if (len < kImuBytes || (int64_t)be64(p) != imu_t::getHash())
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
constexpr int kPoseBytes = 8 + kHeaderBytes + 43 * 8 + 2 + 2 * 8;

// pose_t at fixed offsets (no variable-length field), in the generated encoder's order: the same bytes
void encode_pose(const pose_t &m, uint8_t *p)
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
}  // namespace fast

// Feeds decoded messages to the estimator and hands out the outputs as LCM messages (none when emit is false:
// a replay without --out runs the same filter and only counts them).
class Runner {
public:
    int8_t last_sync() const { return last_sync_; }
    Runner(const EstimatorConfig &cfg, const Rig &rig, const Options &o, bool emit = true)
        : cfg_(cfg), est_(cfg, rig), o_(o), emit_(emit)
    {
    }

    // Returns false when the channel is not an input or the message does not decode.
    template <class Sink>
    bool feed(std::string_view channel, const void *data, int len, Sink &&sink)
    {
        poses_.clear();
        innov_.clear();
        const header_t *src = &no_header_;
        if (channel == o_.imu_ch) {
            imu_t &m = imu_msg_;
            if (!fast::decode_imu(m, data, len) && m.decode(data, 0, len) < 0)
                return bad();
            src = &m.header;
            last_sync_ = m.header.sync;
            est_.on_imu(imu_from_lcm(m, cfg_.imu_rate_hz), poses_, innov_);
        } else if (channel == o_.fix_ch) {
            camera_fix_t m;
            if (m.decode(data, 0, len) < 0)
                return bad();
            est_.on_fix(fix_from_lcm(m), innov_);
        } else if (channel == o_.ins_ch) {
            ins_t m;
            if (m.decode(data, 0, len) < 0)
                return bad();
            est_.on_ins(ins_from_lcm(m), innov_);
        } else {
            return false;
        }
        if (!emit_) {
            innov_seq_ += (int64_t)innov_.size();
            pose_seq_ += (int64_t)poses_.size();
            return true;
        }
        for (const auto &r : innov_) {
            innovation_to_lcm(r, innov_seq_++, last_sync_, innov_msg_);
            sink(o_.innov_ch, innov_msg_);
        }
        for (const auto &p : poses_) {
            pose_t m = pose_to_lcm(p, *src, pose_seq_++);
            sink(o_.pose_ch, m);
        }
        return true;
    }
    const Estimator &estimator() const { return est_; }
    int64_t decode_errors = 0, poses_out() const { return pose_seq_; }

private:
    bool bad()
    {
        decode_errors++;
        return false;
    }
    EstimatorConfig cfg_;
    Estimator est_;
    const Options &o_;
    bool emit_;
    std::vector<PoseRecord> poses_;
    std::vector<InnovationRecord> innov_;
    innovation_t innov_msg_;  // reused: its strings and arrays keep their storage
    imu_t imu_msg_{};
    const header_t no_header_{};
    int64_t pose_seq_ = 0, innov_seq_ = 0;
    int8_t last_sync_ = 0;
};

int run_replay(const EstimatorConfig &cfg, const Rig &rig, const Options &o)
{
    LcmLogReader in(o.replay);
    if (!in.good()) {
        fprintf(stderr, "rigsync-estimator: %s: cannot open the log for reading\n", o.replay.c_str());
        return 1;
    }
    std::unique_ptr<LcmLogWriter> out;
    if (!o.out.empty()) {
        out = std::make_unique<LcmLogWriter>(o.out);
        if (!out->good()) {
            fprintf(stderr, "rigsync-estimator: %s: cannot open the output log for writing\n", o.out.c_str());
            return 1;
        }
    }
    Runner runner(cfg, rig, o, out != nullptr);
    int64_t events = 0, imu = 0;
    int64_t t_first_us = -1, t_last_us = 0;
    const auto t0 = std::chrono::steady_clock::now();
    LogRecord rec;
    while (in.next(rec)) {
        const LogRecord *ev = &rec;
        events++;
        if (t_first_us < 0)
            t_first_us = ev->timestamp_us;
        t_last_us = ev->timestamp_us;
        const int64_t stamp = ev->timestamp_us;
        const bool is_imu = ev->channel == o.imu_ch;
        // the input event's stamp: the output depends on the log only
        auto sink = [&](const std::string &ch, const auto &m) {
            if constexpr (std::is_same_v<std::decay_t<decltype(m)>, pose_t>) {
                if (m.getEncodedSize() == fast::kPoseBytes) {  // one per IMU sample: the fixed-offset encoder
                    if (uint8_t *dst = out->reserve(ch, stamp, fast::kPoseBytes))
                        fast::encode_pose(m, dst);
                    return;
                }
            }
            out->write(ch, stamp, m);
        };
        if (runner.feed(ev->channel, ev->data, ev->datalen, sink) && is_imu)
            imu++;
    }
    if (out && !out->close()) {
        fprintf(stderr, "rigsync-estimator: %s: writing the output log failed\n", o.out.c_str());
        return 1;
    }
    const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const EstimatorCounters &n = runner.estimator().counters();
    const double log_s = t_first_us < 0 ? 0.0 : (t_last_us - t_first_us) * 1e-6;
    if (!o.quiet)
        fprintf(stderr,
                "rigsync-estimator: replay %s: %lld events, %lld IMU, %lld poses, fixes %lld (accepted %lld, "
                "rejected %lld, late %lld, stale %lld), resets %lld, decode errors %lld, skipped bytes %lld; %.3f s for %.1f s of log "
                "(%.0f IMU samples/s, %.0fx real time; covariance kernel %s)\n",
                o.replay.c_str(), (long long)events, (long long)imu, (long long)runner.poses_out(),
                (long long)n.fixes, (long long)n.fixes_accepted, (long long)n.fixes_rejected,
                (long long)n.fixes_late, (long long)n.fixes_stale, (long long)n.resets,
                (long long)runner.decode_errors, (long long)in.skipped_bytes(), wall_s, log_s, imu / std::max(wall_s, 1e-9),
                log_s / std::max(wall_s, 1e-9), ekf_isa_name(ekf_isa_best()));
    return 0;
}

int run_live(const EstimatorConfig &cfg, const Rig &rig, const Options &o)
{
    lcm::LCM lcm(o.lcm_url);
    if (!lcm.good()) {
        fprintf(stderr, "rigsync-estimator: cannot open LCM '%s'\n", o.lcm_url.c_str());
        return 1;
    }
    Runner runner(cfg, rig, o);
    struct Handler {
        Runner *runner;
        lcm::LCM *lcm;
        void on(const lcm::ReceiveBuffer *rbuf, const std::string &channel)
        {
            runner->feed(channel, rbuf->data, (int)rbuf->data_size,
                         [&](const std::string &ch, const auto &m) { lcm->publish(ch, &m); });
        }
    } h{&runner, &lcm};
    lcm.subscribe(o.imu_ch, &Handler::on, &h);
    lcm.subscribe(o.fix_ch, &Handler::on, &h);
    lcm.subscribe(o.ins_ch, &Handler::on, &h);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    if (!o.quiet)
        fprintf(stderr, "rigsync-estimator: live on %s (%s, %s, %s -> %s, %s)\n",
                o.lcm_url.empty() ? "default LCM" : o.lcm_url.c_str(), o.imu_ch.c_str(), o.fix_ch.c_str(),
                o.ins_ch.c_str(), o.pose_ch.c_str(), o.innov_ch.c_str());
    int64_t next_health_ns = monotonic_ns();
    int64_t hseq = 0;
    const int fd = lcm.getFileno();
    while (!g_stop) {
        pollfd p{fd, POLLIN, 0};
        const int r = poll(&p, 1, 100);
        if (r > 0 && (p.revents & POLLIN))
            lcm.handle();
        const int64_t now = monotonic_ns();
        if (now >= next_health_ns) {
            next_health_ns = now + 1000000000LL;
            const EstimatorCounters &n = runner.estimator().counters();
            health_t hm;
            hm.header = header_t{};
            hm.header.t_ns = now;
            hm.header.t_host_ns = now;
            hm.header.seq = hseq++;
            hm.service = "rigsync-estimator";
            hm.channel = o.pose_ch;
            hm.device = o.imu_ch + "+" + o.fix_ch;
            hm.connected = n.imu_samples > 0;
            hm.samples = runner.poses_out();
            hm.bytes = 0;
            hm.checksum_errors = 0;
            hm.resyncs = 0;
            hm.dropped = n.imu_gaps;
            hm.reconnects = 0;
            hm.errors = runner.decode_errors + n.imu_rejected;
            hm.skipped = n.fixes_stale;
            hm.sync = runner.last_sync();  // no time base of its own: the state of the IMU stamps it fuses
            hm.clock_skew_ppm = 0;
            hm.clock_residual_ns = 0;
            hm.status = runner.estimator().started() ? "running" : "waiting for the first fix";
            hm.extra_names = {"fixes", "fixes_accepted", "fixes_rejected", "fixes_late", "resets"};
            hm.extra_values = {n.fixes, n.fixes_accepted, n.fixes_rejected, n.fixes_late, n.resets};
            hm.nextra = (int32_t)hm.extra_names.size();
            lcm.publish("HEALTH", &hm);
        }
    }
    return 0;
}

}  // namespace

int main(int argc, char **argv)
{
    Options o;
    if (!parse_args(argc, argv, o))
        return 2;
    try {
        const Rig rig = rig_load(o.rig);
        const EstimatorConfig cfg = o.config.empty() ? EstimatorConfig() : config_load(o.config);
        return o.replay.empty() ? run_live(cfg, rig, o) : run_replay(cfg, rig, o);
    } catch (const RigError &e) {
        fprintf(stderr, "rigsync-estimator: %s\n", e.what());
        return 2;
    }
}
