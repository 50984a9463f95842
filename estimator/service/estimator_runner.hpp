// The estimator service's message path: guarded decoding of IMU, FIX and INS, the estimator, POSE and INNOVATION out (live and replay).
#pragma once

#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

#include "estimator_lcm.hpp"
#include "lcm_codec.hpp"

namespace rigsync {

struct EstimatorChannels {
    std::string imu = "IMU", fix = "FIX", ins = "INS", pose = "POSE", innovation = "INNOVATION";
};

// Feeds decoded messages to the estimator and hands out the outputs as LCM messages (none when emit is false:
// a replay without --out runs the same filter and only counts them). A message on an input channel that is not
// exactly one well-formed message of its type is counted as malformed and changes nothing.
class EstimatorRunner {
public:
    // say: a line on stderr when the filter restarts (a gap, a time step)
    EstimatorRunner(const EstimatorConfig &cfg, const Rig &rig, const EstimatorChannels &ch, bool emit = true,
                    bool say = true)
        : cfg_(cfg), est_(cfg, rig), ch_(ch), emit_(emit), say_(say)
    {
    }

    // Returns false when the channel is not an input or the message is malformed.
    template <class Sink>
    bool feed(std::string_view channel, const void *data, int len, Sink &&sink)
    {
        poses_.clear();
        innov_.clear();
        const header_t *src = &no_header_;
        if (channel == ch_.imu) {
            imu_t &m = imu_msg_;
            if (!codec::imu_decode(m, data, len))
                return bad();
            src = &m.header;
            last_sync_ = m.header.sync;
            // what the bus or a queue lost before us: the publisher numbers every message
            if (have_imu_seq_ && m.header.seq > last_imu_seq_ + 1)
                imu_lost_ += m.header.seq - last_imu_seq_ - 1;
            last_imu_seq_ = m.header.seq;
            have_imu_seq_ = true;
            est_.on_imu(imu_from_lcm(m, cfg_.imu_rate_hz), poses_, innov_);
            for (const auto &r : innov_)
                if (r.source == "imu" && r.reason != "gap" && say_)
                    fprintf(stderr,
                            "rigsync-estimator: IMU %s: the stamps moved by %.3f s at t_ns %lld; the filter restarted "
                            "and waits for the next fix\n",
                            r.reason == "time_step" ? "time base stepped" : "gap beyond imu.max_gap_s", r.innovation[0],
                            (long long)r.t_ns);
        } else if (channel == ch_.fix) {
            camera_fix_t m;
            if (!codec::decode_guarded(m, data, len))
                return bad();
            est_.on_fix(fix_from_lcm(m), innov_);
        } else if (channel == ch_.ins) {
            ins_t m;
            if (!codec::decode_guarded(m, data, len))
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
            sink(ch_.innovation, innov_msg_);
        }
        for (const auto &p : poses_) {
            pose_t m = pose_to_lcm(p, *src, pose_seq_++);
            sink(ch_.pose, m);
        }
        return true;
    }
    const EstimatorBank &estimator() const { return est_; }
    int64_t malformed() const { return malformed_; }
    int64_t poses_out() const { return pose_seq_; }
    int64_t imu_lost() const { return imu_lost_; }
    int8_t last_sync() const { return last_sync_; }

private:
    bool bad()
    {
        malformed_++;
        return false;
    }
    EstimatorConfig cfg_;
    EstimatorBank est_;
    EstimatorChannels ch_;
    bool emit_;
    bool say_;
    std::vector<PoseRecord> poses_;
    std::vector<InnovationRecord> innov_;
    innovation_t innov_msg_;  // reused: its strings and arrays keep their storage
    imu_t imu_msg_{};
    const header_t no_header_{};
    int64_t pose_seq_ = 0, innov_seq_ = 0, malformed_ = 0, imu_lost_ = 0, last_imu_seq_ = 0;
    bool have_imu_seq_ = false;
    int8_t last_sync_ = 0;
};

}  // namespace rigsync
