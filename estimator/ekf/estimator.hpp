// The estimator: start-up, IMU-driven propagation, aiding at each measurement's own instant, late-fix history.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <memory>
#include <vector>

#include "aid_camera.hpp"
#include "aid_ins.hpp"
#include "aid_zupt.hpp"
#include "ekf_config.hpp"
#include "rig.hpp"

namespace rigsync {

struct ImuInput {
    int64_t t_ns = 0;                 // sample instant (end of its interval)
    Vec3 dtheta_rad = Vec3::Zero();   // delta-angle over the sample interval, body
    Vec3 dvel_m_s = Vec3::Zero();     // delta-velocity over the sample interval, body
};

enum class Aiding : int { inertial = 0, camera = 1, zupt = 2 };

struct PoseRecord {
    int64_t t_ns = 0;
    NominalState x;
    Mat3 cov_p_m2, cov_v_m2_s2, cov_att_rad2;
    Aiding aiding = Aiding::inertial;
    bool reliable = false;
    double since_fix_s = 0.0;
    double horiz_err_2sigma_m = 0.0;  // 2 * sqrt(P_ee + P_nn) (2DRMS)
};

struct EstimatorCounters {
    int64_t imu_samples = 0, imu_rejected = 0, imu_gaps = 0;
    int64_t fixes = 0, fixes_accepted = 0, fixes_rejected = 0, fixes_late = 0, fixes_stale = 0;
    int64_t repropagated_steps = 0, resets = 0;
    int64_t imu_time_rejected = 0;  // IMU stamps not after the previous one or beyond imu.max_jump_s (in imu_rejected)
    int64_t restarts = 0;           // clean restarts: a gap beyond imu.max_gap_s, a time base that stepped
    int64_t zupt_vetoes = 0;        // still spells the fixes contradicted (zupt_full.veto_*)
    EstimatorCounters &operator+=(const EstimatorCounters &o)
    {
        imu_samples += o.imu_samples, imu_rejected += o.imu_rejected, imu_gaps += o.imu_gaps;
        fixes += o.fixes, fixes_accepted += o.fixes_accepted, fixes_rejected += o.fixes_rejected;
        fixes_late += o.fixes_late, fixes_stale += o.fixes_stale;
        repropagated_steps += o.repropagated_steps, resets += o.resets;
        imu_time_rejected += o.imu_time_rejected, restarts += o.restarts, zupt_vetoes += o.zupt_vetoes;
        return *this;
    }
};

class Estimator {
public:
    Estimator(const EstimatorConfig &cfg, const Rig &rig);
    // One IMU sample: propagate (applying queued aiding at its instant), ZUPTs, then one pose.
    void on_imu(const ImuInput &imu, std::vector<PoseRecord> &poses, std::vector<InnovationRecord> &innov);
    // A camera fix; applied at fix.t_ns: now, when the IMU reaches it, or by re-propagation when late.
    void on_fix(const FixInput &fix, std::vector<InnovationRecord> &innov);
    void on_ins(const InsInput &ins, std::vector<InnovationRecord> &innov);
    bool started() const { return ekf_ != nullptr; }
    const EstimatorCounters &counters() const { return n_; }
    const Ekf *ekf() const { return ekf_.get(); }

    // Heading hypothesis k of n (EstimatorBank): a start without a usable heading takes the start's yaw plus
    // k 2 pi / n, with a 1-sigma of half the spacing. n = 1: one filter, the documented fallback sigma.
    void set_heading_hypothesis(int k, int n)
    {
        hyp_k_ = k;
        hyp_n_ = n;
    }
    // the next start waits for a full levelling window (what a restart does; EstimatorBank's rebuilt members)
    void wait_for_levelling()
    {
        min_start_samples_ = std::max<size_t>(2, (size_t)std::lround(cfg_.still_window_s * cfg_.imu_rate_hz));
    }
    bool bank_start() const { return bank_start_; }  // started as one hypothesis of a heading bank
    // The IMU's biases as the filter knew them when it last restarted: a restart (a long gap, a time step) loses
    // the motion, not the sensor, so the next start begins from them (the variance grown by the bias model over
    // the time between) instead of the turn-on priors. EstimatorBank hands them to the members it rebuilds.
    struct SensorPrior {
        bool valid = false;
        int64_t t_ns = 0;
        Vec3 gyro_bias_rad_s = Vec3::Zero(), accel_bias_m_s2 = Vec3::Zero();
        Mat3 cov_gyro_bias = Mat3::Zero(), cov_accel_bias = Mat3::Zero();
    };
    const SensorPrior &sensor_prior() const { return carry_; }
    void set_sensor_prior(const SensorPrior &p) { carry_ = p; }
    // the camera fixes' log-likelihood under this filter since its start (each fix's NIS capped)
    double log_likelihood() const { return ll_; }
    double yaw_sigma_rad() const;

private:
    struct Event {
        bool is_fix = true;
        FixInput fix;
        InsInput ins;
        int64_t t_ns = 0;
        bool published = false;   // records already reported (re-propagation does not report again)
        bool did_reset = false;
    };
    static constexpr size_t kMaxRateAids = 8;
    struct Step {
        ImuInterval imu;
        int64_t index = 0;
        int64_t t0_ns = 0;        // start of the interval (t_ns - dt)
        int64_t gap_ns = 0;       // (t0, t0 + gap] lost samples: unknown motion; imu covers the rest
        uint32_t due = 0;         // bit k: rate-driven source k (rate_aids_) runs at this step
        std::array<AidNote, kMaxRateAids> notes;  // what each rate-driven source noted of the IMU up to the step
        EkfSnapshot before;       // the filter at the start of the interval
        std::vector<Event> events;
    };

    void start(const FixInput &fix, std::vector<InnovationRecord> &innov);
    void catch_up(int64_t t_from_ns, std::vector<InnovationRecord> &innov);
    void propagate_unknown(const ImuInterval &next, double du);
    void restart(int64_t t_ns, const char *why, double jump_s, std::vector<InnovationRecord> &innov);
    static constexpr int kTimeStepPersist = 5;  // samples on a stepped time base before it is believed
    size_t min_start_samples_ = 1;  // IMU samples (levelling) before a fix can start the filter (a restart: the window)
    void note_fix(const InnovationRecord &rec, bool used);
    void check_still_against_fix(const InnovationRecord &rec, bool first, std::vector<InnovationRecord> &innov);
    bool consistent() const;
    void run_step(Step &s, std::vector<InnovationRecord> &innov);
    void apply_event(Event &e, std::vector<InnovationRecord> &innov);
    void queue_event(Event e, std::vector<InnovationRecord> &innov);
    void pose_now(int64_t t_ns, PoseRecord &p) const;

    EstimatorConfig cfg_;
    Rig rig_;
    EarthModel earth_;
    std::unique_ptr<Ekf> ekf_;
    const CameraAidConfig &camera_cfg_;
    CameraAid camera_;
    std::vector<std::unique_ptr<InsAid>> ins_aids_;  // the enabled sources on INS events, in registry order
    // the enabled rate-driven sources, in registry order, with their rate divisions and phases
    // (step_index % every, kept as counters: no division per step)
    struct RateSlot {
        std::unique_ptr<RateAid> aid;
        int every = 1, phase = 0;
    };
    std::vector<RateSlot> rate_aids_;
    std::array<AidNote, kMaxRateAids> notes_;  // this sample's notes, before they go into its step
    // the history: a ring of steps reused in place (no allocation per IMU sample)
    std::vector<Step> ring_;
    size_t ring_head_ = 0, ring_count_ = 0;
    Step &hist(size_t i)
    {
        const size_t k = ring_head_ + i;
        return ring_[k < ring_.size() ? k : k - ring_.size()];
    }
    Step &hist_push();
    static void sort_events(std::vector<Event> &ev);
    std::vector<Event> pending_;      // aiding ahead of the newest IMU sample
    std::deque<Vec3> still_accel_, still_gyro_;
    std::deque<int64_t> still_t_ns_;
    int64_t t_last_imu_ns_ = 0;
    bool have_imu_ = false;
    int64_t step_index_ = 0;
    size_t history_max_ = 120;
    bool have_ins_ = false;
    InsInput last_ins_;
    int64_t last_fix_accept_ns_ = 0;
    int64_t last_zupt_full_ns_ = INT64_MIN / 2;
    EstimatorCounters n_;
    std::vector<InnovationRecord> scratch_;
    std::deque<ImuInterval> prestart_;  // the IMU before the start (the filter starts at the fix's own instant)
    int hyp_k_ = 0, hyp_n_ = 1;
    bool bank_start_ = false;
    double ll_ = 0.0;
    std::deque<double> nis_recent_;  // the last camera fixes' NIS (gated ones too)
    int time_cand_n_ = 0;            // samples in a row on a stamp the sanity check rejected
    int64_t time_cand_t_ns_ = 0;
    int gated_in_a_row_ = 0;
    SensorPrior carry_;
    // a restart while moving: the first fix waits for a second one, whose displacement gives the start velocity
    int64_t t_start_ns_ = INT64_MIN;  // the filter's first instant (a fix before it arriving later: not_started)
    bool have_first_fix_ = false;
    FixInput first_fix_;
    // the levelling window's mean specific force and rate, and whether the rig held still over it (spread of both
    // under the tuning's still_accel_std_m_s2 / still_gyro_std_rad_s, 2 samples at least). level_accel: the window's specific force, each sample rotated by the gyros
    // into the body frame at t_ref (the start's instant), averaged; level_sigma_m_s2: the 1-sigma, per axis across
    // it, of that mean as a level reference: a swaying window's mean carries the velocity change over the window
    // divided by its length, bounded from the swing the window's own increments show.
    struct StillWindow {
        Vec3 mean_accel = Vec3::Zero(), mean_gyro = Vec3::Zero();
        Vec3 level_accel = Vec3::Zero();
        double level_sigma_m_s2 = 0.0;
        bool still = false;
    };
    StillWindow still_window(int64_t t_ref_ns) const;
};

// The estimator as the service runs it: one Estimator, or, when the first fix gives no usable heading, a bank of
// Estimators over the full circle of start headings. Every input goes to every member; the camera fixes'
// likelihood prunes the members that do not fit; while more than one is left the poses are the most likely
// member's, never reliable.
class EstimatorBank
{
public:
    EstimatorBank(const EstimatorConfig &cfg, const Rig &rig);
    void on_imu(const ImuInput &imu, std::vector<PoseRecord> &poses, std::vector<InnovationRecord> &innov);
    void on_fix(const FixInput &fix, std::vector<InnovationRecord> &innov);
    void on_ins(const InsInput &ins, std::vector<InnovationRecord> &innov);
    bool started() const { return best().started(); }
    EstimatorCounters counters() const;  // over every restart
    const Ekf *ekf() const { return best().ekf(); }
    const Estimator &best() const { return *m_[best_]; }
    size_t hypotheses() const { return m_.size(); }

private:
    void settle();
    template <class F> void each(F &&f, std::vector<PoseRecord> *poses, std::vector<InnovationRecord> &innov);

    void rebuild(const ImuInput &first);
    void note_motion(const FixInput &fix);

    // whether the fixes have shown the platform move since the bank's first accepted fix: before that no position
    // fix can tell one start heading from another, and the hypotheses' likelihoods differ only by what the model
    // got wrong (a start tilt 16 deg off at a stated 2 deg once pruned the true heading while the rig stood still:
    // the bank settled 88 deg off, reliable). Until then the bank only merges hypotheses, it does not prune.
    bool moved_ = false, have_ref_ = false;
    Vec3 ref_p_m_ = Vec3::Zero();
    Mat3 ref_cov_m2_ = Mat3::Zero();

    EstimatorConfig cfg_;
    Rig rig_;
    EstimatorCounters base_;  // the counters of the members a restart replaced
    std::vector<std::unique_ptr<Estimator>> m_;
    size_t best_ = 0;
    std::vector<std::vector<PoseRecord>> mp_;
    std::vector<std::vector<InnovationRecord>> mi_;
};

}  // namespace rigsync
