// rigsync-estimator: the EKF service, live on LCM or offline on a log (--replay), deterministic.
#include <lcm/lcm-cpp.hpp>
#include <rigsync/health_t.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <type_traits>

#include "estimator_runner.hpp"
#include "lcm_log_reader.hpp"
#include "rs_cxx_service.hpp"

using namespace rigsync;

namespace {

struct Options {
    std::string rig, config, replay, out, lcm_url;
    EstimatorChannels ch;
    bool quiet = false, check = false;
};

// 0: run; otherwise the exit code (0 after --help / --version, 2 for a bad command line)
int parse_args(int argc, char **argv, Options &o)
{
    service::Cli cli("rigsync-estimator",
                     "usage: rigsync-estimator --rig RIG.yaml [--config TUNING.yaml] [--lcm URL] [options]\n"
                     "       rigsync-estimator --rig RIG.yaml [--config TUNING.yaml] --replay LOG [--out OUT.lcm]",
                     "Live: subscribes to IMU, FIX, INS; publishes POSE (one per IMU sample after the start), "
                     "INNOVATION\nand HEALTH. Replay: runs a log as fast as possible; the same log gives the same OUT "
                     "bit for bit.");
    cli.string("rig", "RIG.yaml", "rig description: site, extrinsics, tag map (required)", &o.rig);
    cli.string("config", "TUNING.yaml", "filter tuning (default: the built-in values)", &o.config);
    cli.string("replay", "LOG", "run on this LCM log as fast as possible instead of live", &o.replay);
    cli.string("out", "OUT.lcm", "with --replay: write POSE and INNOVATION here", &o.out);
    cli.channel("imu", &o.ch.imu, "IMU input (imu_t)");
    cli.channel("fix", &o.ch.fix, "camera fix input (camera_fix_t)");
    cli.channel("ins", &o.ch.ins, "INS input (ins_t)");
    cli.channel("pose", &o.ch.pose, "pose output (pose_t)");
    cli.channel("innovation", &o.ch.innovation, "innovation output (innovation_t)");
    cli.flag("quiet", "no summary lines on stderr", &o.quiet);
    const service::Cli::Result r = cli.parse(argc, argv);
    if (r == service::Cli::exit_ok)
        return 0;
    if (r == service::Cli::exit_usage)
        return 2;
    o.lcm_url = cli.lcm_url;
    o.check = cli.check_config;
    if (o.rig.empty()) {
        fprintf(stderr, "rigsync-estimator: --rig RIG.yaml is required (see --help)\n");
        return 2;
    }
    if (!o.out.empty() && o.replay.empty()) {
        fprintf(stderr, "rigsync-estimator: --out needs --replay\n");
        return 2;
    }
    return -1;
}

// Why `path` cannot be a log to replay (empty when it may be one): missing, unreadable, a directory, empty.
std::string replay_input_problem(const std::string &path)
{
    struct stat st;
    if (::stat(path.c_str(), &st) != 0)
        return std::string("cannot open the log: ") + std::strerror(errno);
    if (S_ISDIR(st.st_mode))
        return "is a directory, not an LCM log";
    if (::access(path.c_str(), R_OK) != 0)
        return std::string("cannot read the log: ") + std::strerror(errno);
    if (S_ISREG(st.st_mode) && st.st_size == 0)
        return "is empty (0 bytes): not an LCM log";
    return "";
}

int run_replay(const EstimatorConfig &cfg, const Rig &rig, const Options &o)
{
    const std::string problem = replay_input_problem(o.replay);
    if (!problem.empty()) {
        fprintf(stderr, "rigsync-estimator: %s: %s\n", o.replay.c_str(), problem.c_str());
        return 1;
    }
    LcmLogReader in(o.replay);
    if (!in.good()) {
        fprintf(stderr, "rigsync-estimator: %s: cannot open the log for reading: %s\n", o.replay.c_str(),
                std::strerror(errno));
        return 1;
    }
    // the output is written under a temporary name and renamed when complete: a failed run leaves nothing
    std::unique_ptr<LcmLogWriter> out;
    const std::string out_tmp = o.out + ".tmp-" + std::to_string((long)getpid());
    auto fail_out = [&]() {
        if (out) {
            out->close();
            std::remove(out_tmp.c_str());
        }
        return 1;
    };
    if (!o.out.empty()) {
        out = std::make_unique<LcmLogWriter>(out_tmp);
        if (!out->good()) {
            fprintf(stderr, "rigsync-estimator: %s: cannot open the output log for writing: %s\n", o.out.c_str(),
                    std::strerror(errno));
            out.reset();
            return 1;
        }
    }
    EstimatorRunner runner(cfg, rig, o.ch, out != nullptr, !o.quiet);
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
        const bool is_imu = ev->channel == o.ch.imu;
        // the input event's stamp: the output depends on the log only
        auto sink = [&](const std::string &ch, const auto &m) {
            if constexpr (std::is_same_v<std::decay_t<decltype(m)>, pose_t>) {
                if (m.getEncodedSize() == codec::kPoseBytes) {  // one per IMU sample: the fixed-offset encoder
                    if (uint8_t *dst = out->reserve(ch, stamp, codec::kPoseBytes))
                        codec::pose_encode_fixed(m, dst);
                    return;
                }
            }
            out->write(ch, stamp, m);
        };
        if (runner.feed(ev->channel, ev->data, ev->datalen, sink) && is_imu)
            imu++;
    }
    if (events == 0) {
        fprintf(stderr, "rigsync-estimator: %s: no LCM event in it (%lld bytes skipped): not an LCM log\n",
                o.replay.c_str(), (long long)in.skipped_bytes());
        return fail_out();
    }
    if (out && !out->close()) {
        fprintf(stderr, "rigsync-estimator: %s: writing the output log failed: %s\n", o.out.c_str(),
                std::strerror(errno));
        std::remove(out_tmp.c_str());
        return 1;
    }
    if (out && std::rename(out_tmp.c_str(), o.out.c_str()) != 0) {
        fprintf(stderr, "rigsync-estimator: %s: cannot rename %s to it: %s\n", o.out.c_str(), out_tmp.c_str(),
                std::strerror(errno));
        std::remove(out_tmp.c_str());
        return 1;
    }
    const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const EstimatorCounters &n = runner.estimator().counters();
    const double log_s = t_first_us < 0 ? 0.0 : (t_last_us - t_first_us) * 1e-6;
    if (!o.quiet)
        fprintf(stderr,
                "rigsync-estimator: replay %s: %lld events, %lld IMU, %lld poses, fixes %lld (accepted %lld, "
                "rejected %lld, late %lld, stale %lld), resets %lld, IMU gaps %lld, IMU stamps rejected %lld, restarts "
                "%lld, ZUPT vetoes %lld, decode errors %lld, skipped bytes %lld; %.3f s for %.1f s of log "
                "(%.0f IMU samples/s, %.0fx real time; covariance kernel %s)\n",
                o.replay.c_str(), (long long)events, (long long)imu, (long long)runner.poses_out(), (long long)n.fixes,
                (long long)n.fixes_accepted, (long long)n.fixes_rejected, (long long)n.fixes_late,
                (long long)n.fixes_stale, (long long)n.resets, (long long)n.imu_gaps, (long long)n.imu_time_rejected,
                (long long)n.restarts, (long long)n.zupt_vetoes, (long long)runner.malformed(),
                (long long)in.skipped_bytes(), wall_s, log_s, imu / std::max(wall_s, 1e-9),
                log_s / std::max(wall_s, 1e-9), ekf_isa_name(ekf_isa_best()));
    return 0;
}

int run_live(const EstimatorConfig &cfg, const Rig &rig, const Options &o)
{
    service::Service svc("rigsync-estimator");
    lcm::LCM lcm(o.lcm_url);
    if (!lcm.good()) {
        fprintf(stderr, "rigsync-estimator: cannot open LCM '%s' (is multicast routed? see systemd/README.md)\n",
                o.lcm_url.c_str());
        return 1;
    }
    EstimatorRunner runner(cfg, rig, o.ch, true, !o.quiet);
    struct Handler {
        EstimatorRunner *runner;
        service::Service *svc;
        lcm::LCM *lcm;
        // outputs LCM failed to send (no route, no buffer): counted, and a line when sending starts failing
        int64_t unsent_poses = 0, unsent_innovations = 0;
        bool failing = false;
        void on(const lcm::ReceiveBuffer *rbuf, const std::string &channel)
        {
            if (!runner->feed(channel, rbuf->data, (int)rbuf->data_size, [&](const std::string &ch, const auto &m) {
                    errno = 0;
                    const bool sent = lcm->publish(ch, &m) == 0;
                    if (!sent)
                        (std::is_same_v<std::decay_t<decltype(m)>, pose_t> ? unsent_poses : unsent_innovations)++;
                    if (!sent && !failing)
                        fprintf(stderr,
                                "rigsync-estimator: sending %s failed (%s): what is not sent is counted in HEALTH "
                                "(poses_unsent, innovations_unsent)\n",
                                ch.c_str(), errno ? std::strerror(errno) : "LCM error");
                    failing = !sent;
                }))
                svc->count_malformed();
        }
    } h{&runner, &svc, &lcm};
    for (const std::string *ch : {&o.ch.imu, &o.ch.fix, &o.ch.ins})
        svc.subscribe(lcm, *ch, &Handler::on, &h);
    if (!o.quiet)
        fprintf(stderr, "rigsync-estimator: live on %s (%s, %s, %s -> %s, %s)\n", o.lcm_url.c_str(),
                o.ch.imu.c_str(), o.ch.fix.c_str(), o.ch.ins.c_str(), o.ch.pose.c_str(), o.ch.innovation.c_str());
    const int rc = svc.run(lcm, [&](health_t &hm) {
        const EstimatorCounters &n = runner.estimator().counters();
        hm.channel = o.ch.pose;
        hm.device = o.ch.imu + "+" + o.ch.fix;
        hm.connected = n.imu_samples > 0;
        hm.samples = runner.poses_out() - h.unsent_poses;  // poses that went out
        hm.dropped = runner.imu_lost();                    // IMU messages that never reached the filter (seq gaps)
        hm.errors = n.imu_rejected + h.unsent_poses + h.unsent_innovations;  // the helper adds the malformed ones
        hm.skipped = n.fixes_stale;
        hm.sync = runner.last_sync();  // no time base of its own: the state of the IMU stamps it fuses
        hm.status = runner.estimator().started() ? "running" : "waiting for the first fix";
        hm.extra_names = {"fixes",      "fixes_accepted", "fixes_rejected",     "fixes_late",
                          "resets",     "imu_gaps",       "restarts",           "imu_time_rejected",
                          "hypotheses", "poses_unsent",   "innovations_unsent", "zupt_vetoes"};
        hm.extra_values = {n.fixes,
                           n.fixes_accepted,
                           n.fixes_rejected,
                           n.fixes_late,
                           n.resets,
                           n.imu_gaps,
                           n.restarts,
                           n.imu_time_rejected,
                           (int64_t)runner.estimator().hypotheses(),
                           h.unsent_poses,
                           h.unsent_innovations,
                           n.zupt_vetoes};
    });
    if (!o.quiet)
        fprintf(stderr,
                "rigsync-estimator: stopping: %lld poses, %lld malformed messages, %lld IMU messages lost, %lld poses "
                "and %lld innovation records not sent\n",
                (long long)(runner.poses_out() - h.unsent_poses), (long long)svc.malformed(),
                (long long)runner.imu_lost(), (long long)h.unsent_poses, (long long)h.unsent_innovations);
    return rc;
}

}  // namespace

int main(int argc, char **argv)
{
    Options o;
    const int pr = parse_args(argc, argv, o);
    if (pr >= 0)
        return pr;
    try {
        const Rig rig = rig_load(o.rig);
        const EstimatorConfig preset = config_preset(rig.platform);  // the rig's platform, under the tuning file
        const EstimatorConfig cfg = o.config.empty() ? preset : config_load(o.config, preset);
        if (o.check)
            return service::check_config_done("rigsync-estimator", o.lcm_url);
        return o.replay.empty() ? run_live(cfg, rig, o) : run_replay(cfg, rig, o);
    } catch (const RigError &e) {
        fprintf(stderr, "rigsync-estimator: %s\n", e.what());
        return 2;
    }
}
