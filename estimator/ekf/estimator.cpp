// Estimator orchestration: start rule, split IMU intervals at aiding instants, history and re-propagation.
#include "estimator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rigsync {

Estimator::Estimator(const EstimatorConfig &cfg, const Rig &rig)
    : cfg_(cfg), rig_(rig), earth_(earth_at(rig.origin.lat_deg, rig.origin.alt_m)),
      camera_cfg_(cfg_.aiding.get<CameraAidConfig>()), camera_(camera_cfg_, cfg_.init_vel_sigma_m_s, rig_)
{
    for (const AidingSourceInfo *src : aiding_sources()) {
        if (!src->create)
            continue;  // the camera: driven here (start, median window, resets)
        std::unique_ptr<AidSource> aid = src->create(cfg_, earth_);
        if (!aid->enabled())
            continue;
        const bool rate = src->kind == AidingKind::imu_rate, ins = src->kind == AidingKind::ins_event;
        if ((rate && !dynamic_cast<RateAid *>(aid.get())) || (ins && !dynamic_cast<InsAid *>(aid.get())) ||
            (!rate && !ins))
            throw std::logic_error(std::string("aiding source ") + src->section + ": runtime does not match its kind");
        if (rate) {
            RateSlot slot;
            slot.aid.reset(static_cast<RateAid *>(aid.release()));
            slot.every = std::max(1, (int)std::lround(cfg_.imu_rate_hz / slot.aid->rate_hz()));
            rate_aids_.push_back(std::move(slot));
        } else {
            ins_aids_.emplace_back(static_cast<InsAid *>(aid.release()));
        }
    }
    if (rate_aids_.size() > kMaxRateAids)
        throw std::logic_error("more rate-driven aiding sources than Estimator::kMaxRateAids");
    history_max_ = (size_t)std::ceil(camera_cfg_.max_latency_s * cfg_.imu_rate_hz) + 4;
    ring_.resize(history_max_);
}

// A camera fix's record that carries no measurement: its instant, why (reason), how many dimensions it had.
static InnovationRecord camera_record(int64_t t_ns, const char *reason, int dim = 0, bool accepted = false)
{
    InnovationRecord r;
    r.t_ns = t_ns;
    r.source = "camera";
    r.dim = dim;
    r.accepted = accepted;
    r.reason = reason;
    return r;
}

// Events of one interval by instant, equal instants in arrival order (a stable insertion sort: a step holds a few
// events, and std::stable_sort would allocate its buffer every time)
void Estimator::sort_events(std::vector<Event> &ev)
{
    for (size_t i = 1; i < ev.size(); i++)
        for (size_t j = i; j > 0 && ev[j].t_ns < ev[j - 1].t_ns; j--)
            std::swap(ev[j], ev[j - 1]);
}

Estimator::Step &Estimator::hist_push()
{
    size_t slot;
    if (ring_count_ < ring_.size()) {
        slot = ring_head_ + ring_count_;
        if (slot >= ring_.size())
            slot -= ring_.size();
        ring_count_++;
    } else {
        slot = ring_head_;
        ring_head_ = ring_head_ + 1 == ring_.size() ? 0 : ring_head_ + 1;
    }
    Step &s = ring_[slot];
    s.events.clear();
    return s;
}

constexpr double kImuMaxRate_rad_s = 2000.0 * M_PI / 180.0;
constexpr double kImuMaxAccel_m_s2 = 50.0 * 9.80665;

void Estimator::on_imu(const ImuInput &in, std::vector<PoseRecord> &poses, std::vector<InnovationRecord> &innov)
{
    const double nominal_dt = 1.0 / cfg_.imu_rate_hz;
    double dt = nominal_dt;
    if (!in.dtheta_rad.allFinite() || !in.dvel_m_s.allFinite()) {
        n_.imu_rejected++;
        return;
    }
    if (have_imu_) {
        // time sanity: a stamp not after the previous one, or beyond max_jump_s after it, is rejected and counted;
        // when the following samples keep to it (a time base that stepped), the filter restarts there. A forward
        // step within max_jump_s is samples lost: a gap up to max_gap_s is unknown motion, a longer one a restart.
        const double d_s = (in.t_ns - t_last_imu_ns_) * 1e-9;
        if (d_s <= 0.0 || d_s > cfg_.imu_max_jump_s) {
            n_.imu_rejected++;
            n_.imu_time_rejected++;
            const int64_t tol_ns = (int64_t)(1.5e9 * nominal_dt);
            time_cand_n_ = time_cand_n_ > 0 && in.t_ns > time_cand_t_ns_ && in.t_ns - time_cand_t_ns_ <= tol_ns
                               ? time_cand_n_ + 1
                               : 1;
            time_cand_t_ns_ = in.t_ns;
            if (time_cand_n_ < kTimeStepPersist)
                return;
            restart(in.t_ns, "time_step", d_s, innov);
        } else if (d_s > cfg_.imu_max_gap_s + nominal_dt) {
            restart(in.t_ns, "gap_restart", d_s - nominal_dt, innov);
        } else {
            dt = d_s;
        }
        time_cand_n_ = 0;
    }
    // increments no IMU of this class can produce (a corrupt record that still decoded): 2000 deg/s and 50 g are
    // several times the DMU-11's ranges (datasheet: 490 deg/s, 10 g), so no real motion is cut
    if (in.dtheta_rad.norm() > kImuMaxRate_rad_s * nominal_dt || in.dvel_m_s.norm() > kImuMaxAccel_m_s2 * nominal_dt) {
        n_.imu_rejected++;
        return;
    }
    ImuInterval imu;
    imu.t_ns = in.t_ns;
    imu.dt_s = dt;
    imu.dtheta_rad = in.dtheta_rad;
    imu.dvel_m_s = in.dvel_m_s;
    int64_t gap_ns = 0;
    if (dt > 1.5 * nominal_dt) {
        // samples lost: the increments cover the last nominal interval; before it the motion is unknown
        n_.imu_gaps++;
        gap_ns = in.t_ns - t_last_imu_ns_ - (int64_t)std::llround(nominal_dt * 1e9);
        imu.dt_s = nominal_dt;
        InnovationRecord r;
        r.t_ns = t_last_imu_ns_;
        r.source = "imu";
        r.dim = 1;
        r.innovation[0] = gap_ns * 1e-9;
        r.accepted = true;
        r.reason = "gap";
        innov.push_back(r);
    }
    have_imu_ = true;
    t_last_imu_ns_ = in.t_ns;
    n_.imu_samples++;
    const Vec3 gyro = in.dtheta_rad / nominal_dt, accel = in.dvel_m_s / nominal_dt;
    // every rate-driven source sees the sample; it is due where its phase is 0 once the filter runs
    uint32_t due = 0;
    const size_t nrate = rate_aids_.size();
    for (size_t k = 0; k < nrate; k++) {
        const bool due_k = ekf_ && rate_aids_[k].phase == 0;
        rate_aids_[k].aid->observe(gyro, accel, due_k, notes_[k]);
        due |= (uint32_t)due_k << k;
    }

    if (!ekf_) {
        const size_t nwin = std::max<size_t>(2, (size_t)std::lround(cfg_.still_window_s * cfg_.imu_rate_hz));
        still_accel_.push_back(accel);
        still_gyro_.push_back(gyro);
        still_t_ns_.push_back(in.t_ns);
        while (still_accel_.size() > nwin) {
            still_accel_.pop_front();
            still_gyro_.pop_front();
            still_t_ns_.pop_front();
        }
        // the IMU of the last max_latency_s: the filter starts at its first fix's instant and catches up
        prestart_.push_back(imu);  // (after a gap: its own nominal interval only)
        while (prestart_.size() > 1 && (in.t_ns - prestart_.front().t_ns) * 1e-9 > camera_cfg_.max_latency_s + 0.05)
            prestart_.pop_front();
        // a fix that came before the IMU reached it starts the filter now; the fixes after it follow
        if (!pending_.empty()) {
            std::vector<Event> p;
            p.swap(pending_);
            for (auto &e : p) {
                if (e.is_fix && !ekf_ && e.t_ns <= in.t_ns && still_accel_.size() >= min_start_samples_)
                    start(e.fix, innov);
                else if (!ekf_)
                    pending_.push_back(e);
                else
                    queue_event(e, innov);
            }
        }
        if (!ekf_)
            return;
        poses.emplace_back();
        pose_now(in.t_ns, poses.back());
        return;
    }

    Step &s = hist_push();
    s.imu = imu;
    s.index = step_index_++;
    s.t0_ns = in.t_ns - (int64_t)std::llround(dt * 1e9);
    s.gap_ns = gap_ns;
    // which rate-divided aiding falls on this step: step_index % every == 0
    s.due = due;
    std::copy(notes_.begin(), notes_.begin() + nrate, s.notes.begin());
    for (RateSlot &r : rate_aids_)
        r.phase = r.phase + 1 == r.every ? 0 : r.phase + 1;
    // aiding whose instant falls inside this interval is applied there
    if (!pending_.empty()) {
        size_t keep = 0;
        for (size_t i = 0; i < pending_.size(); i++) {
            if (pending_[i].t_ns <= in.t_ns)
                s.events.push_back(pending_[i]);
            else
                pending_[keep++] = pending_[i];
        }
        pending_.resize(keep);
        sort_events(s.events);
    }
    ekf_->save(s.before);
    run_step(s, innov);
    poses.emplace_back();
    pose_now(in.t_ns, poses.back());
}

void Estimator::run_step(Step &s, std::vector<InnovationRecord> &innov)
{
    const int64_t t1 = s.imu.t_ns;
    int64_t t_cur = s.t0_ns;
    const int64_t t_known = s.t0_ns + s.gap_ns;  // (t0, t_known]: samples lost, unknown motion
    ImuInterval rest = s.imu;                    // (t_known, t1]
    for (size_t k = 0; k < rate_aids_.size(); k++)
        if (s.notes[k].moving)
            ekf_->x.position_held = false;  // motion inside the step: the position follows the velocity again
    for (auto &e : s.events) {
        if (t_cur < t_known && e.t_ns > t_cur) {
            const int64_t u = std::min(e.t_ns, t_known);
            propagate_unknown(s.imu, (u - t_cur) * 1e-9);
            t_cur = u;
        }
        const int64_t span = t1 - t_cur;
        if (t_cur >= t_known && span > 0 && e.t_ns > t_cur) {
            const double a = std::min(1.0, (double)(e.t_ns - t_cur) / (double)span);
            ImuInterval part = rest;
            part.dt_s = rest.dt_s * a;
            part.dtheta_rad = rest.dtheta_rad * a;
            part.dvel_m_s = rest.dvel_m_s * a;
            ekf_->propagate(part);
            rest.dt_s -= part.dt_s;
            rest.dtheta_rad -= part.dtheta_rad;
            rest.dvel_m_s -= part.dvel_m_s;
            t_cur = e.t_ns;
        }
        apply_event(e, e.published ? scratch_ : innov);
        e.published = true;
    }
    if (t_cur < t_known)
        propagate_unknown(s.imu, (t_known - t_cur) * 1e-9);
    ekf_->propagate(rest);
    scratch_.clear();
    const bool replaying = &innov == &scratch_;
    std::vector<InnovationRecord> &zout = replaying ? scratch_ : innov;
    // the rate-driven sources due at the step's end, in registry order (a full ZUPT holds the velocity: the
    // vertical ZUPT after it then stands aside)
    AidStep step;
    step.t_ns = t1;
    for (size_t k = 0; k < rate_aids_.size(); k++) {
        if (!(s.due >> k & 1u))
            continue;
        step.note = s.notes[k];
        rate_aids_[k].aid->apply(*ekf_, step, zout);
    }
    if (step.zero_velocity_accepted)
        last_zupt_full_ns_ = t1;
    scratch_.clear();
}

// Over lost IMU samples: the rates of the next sample and the velocity held, the covariance grown by what the
// platform could have done meanwhile (a white acceleration of imu.gap_accel_m_s2, a rate of imu.gap_rate_deg_s).
void Estimator::propagate_unknown(const ImuInterval &next, double du)
{
    if (!(du > 0.0))
        return;
    ekf_->x.position_held = false;  // lost samples: the platform may have moved
    const NominalState &x = ekf_->x;
    const Mat3 c = x.q_site_from_body.toRotationMatrix();
    ImuInterval h;
    h.dt_s = du;
    h.dtheta_rad = next.dtheta_rad * (du / next.dt_s);
    h.dvel_m_s = c.transpose() * (-earth_.g_site_m_s2 + 2.0 * earth_.omega_ie_site_rad_s.cross(x.v_m_s)) * du +
                 x.accel_bias_m_s2 * du;
    ekf_->propagate(h);
    Eigen::MatrixXd p = ekf_->covariance();
    const int ip = ekf_->layout().at(Block::pos), iv = ekf_->layout().at(Block::vel),
              ia = ekf_->layout().at(Block::att);
    const double qa = cfg_.imu_gap_accel_m_s2 * cfg_.imu_gap_accel_m_s2;
    const double w = cfg_.imu_gap_rate_deg_s * M_PI / 180.0;
    p.block<3, 3>(ip, ip) += Mat3::Identity() * qa * du * du * du / 3.0;
    p.block<3, 3>(ip, iv) += Mat3::Identity() * qa * du * du / 2.0;
    p.block<3, 3>(iv, ip) += Mat3::Identity() * qa * du * du / 2.0;
    p.block<3, 3>(iv, iv) += Mat3::Identity() * qa * du;
    p.block<3, 3>(ia, ia) += Mat3::Identity() * w * w * du * du;
    ekf_->set_covariance(p);
}

// A clean restart: the filter and its history go, the next fixes start it again (the heading bank too).
void Estimator::restart(int64_t t_ns, const char *why, double jump_s, std::vector<InnovationRecord> &innov)
{
    if (ekf_) {
        carry_.valid = true;
        carry_.t_ns = t_last_imu_ns_;
        carry_.gyro_bias_rad_s = ekf_->x.gyro_bias_rad_s;
        carry_.accel_bias_m_s2 = ekf_->x.accel_bias_m_s2;
        carry_.cov_gyro_bias = ekf_->cov(Block::gyro_bias, Block::gyro_bias);
        carry_.cov_accel_bias = ekf_->cov(Block::accel_bias, Block::accel_bias);
        n_.restarts++;
        InnovationRecord r;
        r.t_ns = t_ns;
        r.source = "imu";
        r.dim = 1;
        r.innovation[0] = jump_s;
        r.reason = why;
        innov.push_back(r);
    }
    ekf_.reset();
    have_first_fix_ = false;
    ring_head_ = ring_count_ = 0;
    pending_.clear();
    still_accel_.clear();
    still_gyro_.clear();
    still_t_ns_.clear();
    for (RateSlot &r : rate_aids_)
        r.aid->restart();
    prestart_.clear();
    nis_recent_.clear();
    gated_in_a_row_ = 0;
    ll_ = 0.0;
    bank_start_ = false;
    have_imu_ = false;
    last_zupt_full_ns_ = INT64_MIN / 2;
    time_cand_n_ = 0;
    wait_for_levelling();
}

void Estimator::apply_event(Event &e, std::vector<InnovationRecord> &innov)
{
    const bool first = !e.published;
    if (e.is_fix) {
        if (!first && e.did_reset) {
            Mat3 cov;
            camera_.body_fix(e.fix, ekf_->x.p_m, cov);  // repeat the reset this fix caused the first time
            ekf_->reset_block(Block::pos, cov);         // (CameraAid::apply: the position and the velocity)
            ekf_->reset_block(Block::vel, Mat3::Identity() * cfg_.init_vel_sigma_m_s * cfg_.init_vel_sigma_m_s);
            ekf_->x.velocity_reset = true;
            return;
        }
        const size_t before = innov.size();
        const bool used = camera_.apply(*ekf_, e.fix, innov);
        if (first) {
            n_.fixes_accepted += used;
            n_.fixes_rejected += !used;
            if (used)
                last_fix_accept_ns_ = std::max(last_fix_accept_ns_, e.fix.t_ns);
            if (innov.size() > before && innov[before].reason == "reset") {
                e.did_reset = true;
                n_.resets++;
            }
            if (innov.size() > before)
                note_fix(innov[before], used);
        }
        if (innov.size() > before && innov[before].reason == "reset")
            ekf_->x.velocity_reset = true;
        if (innov.size() > before)
            check_still_against_fix(innov[before], first, innov);
    } else {
        for (auto &a : ins_aids_)
            a->apply(*ekf_, e.ins, innov);
    }
}

void Estimator::queue_event(Event e, std::vector<InnovationRecord> &innov)
{
    if (e.t_ns > t_last_imu_ns_) {
        pending_.push_back(e);
        return;
    }
    // late: find the interval (t_prev, t] holding the instant, restore it and re-propagate to now
    size_t k = ring_count_;
    for (size_t i = ring_count_; i-- > 0;) {
        const Step &s = hist(i);
        const int64_t t0 = s.t0_ns;
        if (e.t_ns > t0 && e.t_ns <= s.imu.t_ns) {
            k = i;
            break;
        }
    }
    const double age_s = (t_last_imu_ns_ - e.t_ns) * 1e-9;
    if (k == ring_count_ && e.t_ns <= t_start_ns_) {
        if (e.is_fix) {  // it predates the filter's start (it arrived after a later fix that started it)
            innov.push_back(camera_record(e.t_ns, "not_started"));
        }
        return;
    }
    if (k == ring_count_ || age_s > camera_cfg_.max_latency_s) {
        if (e.is_fix) {
            n_.fixes_stale++;
            innov.push_back(camera_record(e.t_ns, "stale"));
        }
        return;
    }
    if (e.is_fix)
        n_.fixes_late++;
    Step &sk = hist(k);
    sk.events.push_back(e);
    sort_events(sk.events);
    ekf_->restore(sk.before);
    for (size_t j = k; j < ring_count_; j++) {
        if (j > k)
            ekf_->save(hist(j).before);
        // only the new event reports; everything else was reported the first time
        bool has_new = false;
        for (const auto &ev : hist(j).events)
            has_new = has_new || !ev.published;
        run_step(hist(j), has_new ? innov : scratch_);
        n_.repropagated_steps++;
    }
}

void Estimator::on_fix(const FixInput &fix, std::vector<InnovationRecord> &innov)
{
    n_.fixes++;
    if (!fix.p_body_m.allFinite() || !fix.cov_p_m2.allFinite()) {
        innov.push_back(camera_record(fix.t_ns, "invalid"));
        n_.fixes_rejected++;
        return;
    }
    if (!camera_cfg_.enabled)
        return;
    if (!camera_.median_ok(fix)) {
        innov.push_back(camera_record(fix.t_ns, "median", 3));
        n_.fixes_rejected++;
        return;
    }
    if (!ekf_) {
        if (min_start_samples_ > 1 && still_accel_.size() < min_start_samples_) {
            // after a restart: the fixes wait for a full levelling window
            innov.push_back(camera_record(fix.t_ns, "not_started"));
            return;
        }
        if (!have_imu_ || fix.t_ns > t_last_imu_ns_ || still_accel_.size() < min_start_samples_) {
            Event e;
            e.fix = fix;
            e.t_ns = fix.t_ns;
            pending_.push_back(e);  // start when the IMU has reached the fix
            return;
        }
        start(fix, innov);
        return;
    }
    Event e;
    e.is_fix = true;
    e.fix = fix;
    e.t_ns = fix.t_ns;
    queue_event(e, innov);
}

void Estimator::on_ins(const InsInput &ins, std::vector<InnovationRecord> &innov)
{
    if (!ins.valid)
        return;
    have_ins_ = true;
    last_ins_ = ins;
    if (!ekf_ || ins_aids_.empty())
        return;
    Event e;
    e.is_fix = false;
    e.ins = ins;
    e.t_ns = ins.t_ns;
    queue_event(e, innov);
}

// a fix's position variance per axis (the mean of its covariance's diagonal; 5 cm when it states none)
static double fix_cov_trace_per_axis(const FixInput &f)
{
    const double t = f.cov_p_m2.trace();
    return std::isfinite(t) && t > 0.0 ? t / 3.0 : 0.05 * 0.05;
}

Estimator::StillWindow Estimator::still_window(int64_t t_ref_ns) const
{
    StillWindow w;
    const size_t n = still_accel_.size();
    for (size_t i = 0; i < n; i++) {
        w.mean_accel += still_accel_[i];
        w.mean_gyro += still_gyro_[i];
    }
    const double nd = (double)std::max<size_t>(1, n);
    w.mean_accel /= nd;
    w.mean_gyro /= nd;
    double va = 0, vg = 0;
    for (size_t i = 0; i < n; i++) {
        va += (still_accel_[i] - w.mean_accel).squaredNorm();
        vg += (still_gyro_[i] - w.mean_gyro).squaredNorm();
    }
    w.still = n >= 2 && std::sqrt(va / nd / 3) < cfg_.still_accel_std_m_s2 &&
              std::sqrt(vg / nd / 3) < cfg_.still_gyro_std_rad_s;
    w.level_accel = w.mean_accel;
    if (n < 2)
        return w;
    // each sample's body relative to the first's (R_0i = R_0(i-1) exp(w_i dt)), then into the body at t_ref (the
    // last sample not after it): the hand's rotation over the window does not blur the level
    const double dt = 1.0 / cfg_.imu_rate_hz;
    std::vector<Quat> q(n);
    Quat r = Quat::Identity();
    size_t iref = 0;
    for (size_t i = 0; i < n; i++) {
        r = (r * quat_exp(still_gyro_[i] * dt)).normalized();
        q[i] = r;
        if (still_t_ns_[i] <= t_ref_ns)
            iref = i;
    }
    const Quat to_ref = q[iref].conjugate();
    std::vector<Vec3> f(n);
    Vec3 lev = Vec3::Zero();
    for (size_t i = 0; i < n; i++)
        lev += f[i] = to_ref * (q[i] * still_accel_[i]);
    lev /= nd;
    w.level_accel = lev;
    // The mean's error as a level is the velocity change over the window over its length (a sway at the window's
    // ends does not average out). The increments' deviations from the mean, integrated, give the velocity swing
    // less its trend (a bridge, zero at both ends); its rms across the level, per axis, bounds the change at
    // 2 sigma_v at 1 sigma (a sinusoid of random phase: the change's rms is at most twice the swing's): 2 sigma_v / T.
    // A trend (a slow acceleration over the whole window) looks like tilt to any window: start() keeps a floor.
    const Vec3 up = lev.normalized();
    Vec3 v = Vec3::Zero();
    double s2 = 0.0;
    for (size_t i = 0; i < n; i++) {
        v += (f[i] - lev) * dt;
        const Vec3 across = v - up * up.dot(v);
        s2 += across.squaredNorm();
    }
    const double sigma_v = std::sqrt(s2 / nd / 2.0);
    w.level_sigma_m_s2 = 2.0 * sigma_v / (nd * dt);
    return w;
}

constexpr double kMovingStartMinS = 0.3;   // the shortest baseline of the two fixes of a moving restart
constexpr double kMovingStartMaxS = 10.0;  // ... and the longest (a platform turns: the mean velocity goes stale)

void Estimator::start(const FixInput &fix, std::vector<InnovationRecord> &innov)
{
    const double d = M_PI / 180.0;
    // A restart while moving (a long gap, a time step) starts with no idea of the velocity; a zero velocity with a
    // wide sigma is a poor linearisation point (with the trolley's NHC no heading hypothesis fits the fixes that
    // follow, and it diverged for good). The restart waits for a second fix and starts from the mean velocity
    // between the two, its sigma the fixes' noise over the baseline and the platform's acceleration over half of it.
    Vec3 v0 = Vec3::Zero();
    double v0_sigma = -1.0;
    // the filter starts at the fix's instant when the IMU kept from before reaches back to it, else at the oldest
    const int64_t t_from = prestart_.empty()
                               ? t_last_imu_ns_
                               : std::max(fix.t_ns,
                                          prestart_.front().t_ns - (int64_t)std::llround(prestart_.front().dt_s * 1e9));
    const StillWindow sw = still_window(t_from);
    if (carry_.valid && !sw.still) {
        const double dt = have_first_fix_ ? (fix.t_ns - first_fix_.t_ns) * 1e-9 : -1.0;
        if (dt <= 0.0 || dt < kMovingStartMinS) {
            if (dt <= 0.0) {
                first_fix_ = fix;
                have_first_fix_ = true;
            }
            innov.push_back(camera_record(fix.t_ns, "not_started"));
            return;
        }
        if (dt <= kMovingStartMaxS) {
            v0 = (fix.p_body_m - first_fix_.p_body_m) / dt;
            const double sp2 = fix_cov_trace_per_axis(fix) + fix_cov_trace_per_axis(first_fix_);
            const double a = cfg_.imu_gap_accel_m_s2 * dt / 2.0;
            v0_sigma = std::sqrt(sp2 / (dt * dt) + a * a);
        }  // fixes further apart say nothing of the velocity now: the zero-velocity start (never waiting for ever)
        have_first_fix_ = false;
    }
    ekf_ = ekf_create(cfg_.layout(), earth_, cfg_.process_noise());
    Ekf &f = *ekf_;
    // the still window: mean of specific force and rate, and whether it was still
    const Vec3 &ma = sw.mean_accel, &mg = sw.mean_gyro;
    const bool still = sw.still;

    // level from the accelerometers (the specific force points up when still)
    double roll = std::atan2(ma.y(), ma.z());
    double pitch = std::atan2(-ma.x(), std::sqrt(ma.y() * ma.y() + ma.z() * ma.z()));
    double tilt_sigma = cfg_.init_tilt_sigma_deg * d;
    const Vec3 &la = sw.level_accel;
    const double g_site = earth_.g_site_m_s2.norm();
    // a window of one or two samples (a fix at the IMU's first instant), or one whose mean is not gravity's size,
    // cannot level: the fix's attitude does, at its stated covariance (3x the still sigma at least), else the mean
    // at 3x as before
    const bool level_ok = still_accel_.size() >= 2 && std::abs(la.norm() - g_site) < 0.2 * g_site;
    // the fix's tilt (when it has an attitude) and its variance: the larger eigenvalue of its roll-pitch block (0
    // when it states none)
    const Mat3 &ca = fix.cov_att_rad2;
    const double ca_a = ca(0, 0), ca_b = 0.5 * (ca(0, 1) + ca(1, 0)), ca_e = ca(1, 1);
    const double fix_tilt_var = std::isfinite(ca_a + ca_b + ca_e)
                                    ? 0.5 * (ca_a + ca_e) + std::hypot(0.5 * (ca_a - ca_e), ca_b)
                                    : 0.0;
    double froll = 0.0, fpitch = 0.0;
    if (fix.has_attitude) {
        const Mat3 c = fix.q_site_from_body.toRotationMatrix();
        fpitch = std::asin(std::max(-1.0, std::min(1.0, -c(2, 0))));
        froll = std::atan2(c(2, 1), c(2, 2));
    }
    if (!still && !level_ok) {
        tilt_sigma *= 3.0;
        if (fix.has_attitude) {
            pitch = fpitch;
            roll = froll;
            tilt_sigma = std::max(tilt_sigma, std::sqrt(std::max(0.0, fix_tilt_var)));
        }
    } else if (!still) {
        // held in a swaying hand (or a restart while moving): the window's specific force, rotated to the start's
        // body, still levels (the sway averages out over it) with a sigma from what did not average out and the
        // accelerometer bias, never below the still one (a trend over the window is not seen by it; a restart
        // while moving: 3x, a walk's or a trolley's speed changes are trends); a fix's attitude is a second,
        // independent level, weighed by its own stated covariance. (An ambiguous single-tag attitude is ~8 deg
        // 1-sigma on roll and pitch: taken at the still sigma it left the tilt 16 deg off at a stated 2 deg, and
        // the heading bank then settled 90-150 deg off, reliable. On the adversarial bench's hand-held starts,
        // 1-5 mm of sway at 3-10 Hz, the window's level was within 2 deg, its sigma 0.7-3.6 deg.)
        roll = std::atan2(la.y(), la.z());
        pitch = std::atan2(-la.x(), std::sqrt(la.y() * la.y() + la.z() * la.z()));
        const double ba_sigma = cfg_.accel_bias_turn_on_mg * 1e-3 * 9.80665;
        const double g = std::max(la.norm(), 1.0);
        // (a window shorter than still_window_s: 3x too, a sway slower than the window is in its mean, not in
        // its spread)
        const bool full = still_accel_.size() >= (size_t)std::lround(cfg_.still_window_s * cfg_.imu_rate_hz);
        tilt_sigma = std::max(carry_.valid || !full ? 3.0 * tilt_sigma : tilt_sigma,
                              std::sqrt(sw.level_sigma_m_s2 * sw.level_sigma_m_s2 + ba_sigma * ba_sigma) / g);
        if (fix.has_attitude && fix_tilt_var > 0.0) {
            const double wv = tilt_sigma * tilt_sigma, k = wv / (wv + fix_tilt_var);
            roll = wrap_pi(roll + k * wrap_pi(froll - roll));
            pitch += k * (fpitch - pitch);
            tilt_sigma = std::sqrt(wv * fix_tilt_var / (wv + fix_tilt_var));
        }
    }
    double yaw = 0.0, yaw_sigma = cfg_.init_heading_sigma_unknown_deg * d;
    if (fix.has_attitude) {
        yaw = yaw_of(fix.q_site_from_body);
        yaw_sigma = cfg_.init_heading_sigma_deg * d;
        // the fix's own attitude covariance, when it has one, says how good its heading is
        const double czz = fix.cov_att_rad2(2, 2);
        if (std::isfinite(czz) && czz > 0.0)
            yaw_sigma = std::max(std::sqrt(czz), 0.1 * d);
    } else if (have_ins_) {
        yaw = yaw_of(last_ins_.q_site_from_body());
        yaw_sigma = cfg_.init_heading_sigma_deg * d;
    }
    // no usable heading: this filter is one hypothesis of a bank over the full circle
    bank_start_ = hyp_n_ > 1 && yaw_sigma > cfg_.heading_bank_above_deg * d;
    if (bank_start_) {
        yaw = wrap_pi(yaw + 2.0 * M_PI * hyp_k_ / hyp_n_);
        yaw_sigma = M_PI / hyp_n_;
    }
    f.x.q_site_from_body = quat_from_ypr(yaw, pitch, roll);
    f.x.p_m = fix.p_body_m;
    f.x.v_m_s = v0;
    const double vs = v0_sigma > 0.0 ? v0_sigma : still ? 0.02 : cfg_.init_vel_sigma_m_s;
    t_start_ns_ = t_from;
    const double lag_s = std::max(0.0, (t_from - fix.t_ns) * 1e-9);
    Mat3 pc = 0.5 * (fix.cov_p_m2 + fix.cov_p_m2.transpose());
    if (pc.trace() <= 0)
        pc = Mat3::Identity() * 0.05 * 0.05;
    pc += Mat3::Identity() * (vs * lag_s) * (vs * lag_s);
    f.reset_block(Block::pos, pc);
    f.reset_block(Block::vel, Mat3::Identity() * vs * vs);
    f.reset_block(Block::att, Vec3(tilt_sigma * tilt_sigma, tilt_sigma * tilt_sigma, yaw_sigma * yaw_sigma).asDiagonal());
    const double ba = cfg_.accel_bias_turn_on_mg * 1e-3 * 9.80665;
    f.reset_block(Block::accel_bias, Mat3::Identity() * ba * ba);
    double bg = cfg_.gyro_bias_turn_on_deg_h * d / 3600.0;
    if (still && cfg_.gyro_bias_from_still) {
        const Vec3 w_ie_body = f.x.q_site_from_body.toRotationMatrix().transpose() * earth_.omega_ie_site_rad_s;
        f.x.gyro_bias_rad_s = mg - w_ie_body;
        const double window_s = (double)still_accel_.size() / cfg_.imu_rate_hz;  // still: 2 samples at least
        const double arw = cfg_.process_noise().arw_rad_sqrt_s;
        bg = std::min(bg, 2.0 * arw / std::sqrt(window_s) + cfg_.process_noise().gyro_bias_sigma_rad_s);
    }
    Mat3 cov_bg = Mat3::Identity() * bg * bg;
    if (carry_.valid) {
        // after a restart: the biases the last filter had, grown by their Gauss-Markov model over the time between
        // (a stepped time base: its own length is no guide, so at most the model's full variance is added)
        const ProcessNoise pn = cfg_.process_noise();
        const double dt = std::max(0.0, (fix.t_ns - carry_.t_ns) * 1e-9);
        auto grow = [dt](double sigma, double tau) { return sigma * sigma * (1.0 - std::exp(-2.0 * dt / tau)); };
        f.x.gyro_bias_rad_s = carry_.gyro_bias_rad_s;
        f.x.accel_bias_m_s2 = carry_.accel_bias_m_s2;
        cov_bg = carry_.cov_gyro_bias + Mat3::Identity() * grow(pn.gyro_bias_sigma_rad_s, pn.gyro_bias_tau_s);
        const Mat3 cov_ba = carry_.cov_accel_bias +
                            Mat3::Identity() * grow(pn.accel_bias_sigma_m_s2, pn.accel_bias_tau_s);
        f.reset_block(Block::accel_bias, 0.5 * (cov_ba + cov_ba.transpose()));
    }
    f.reset_block(Block::gyro_bias, 0.5 * (cov_bg + cov_bg.transpose()));
    const double sc = cfg_.scale_turn_on_ppm * 1e-6;
    f.reset_block(Block::accel_scale, Mat3::Identity() * sc * sc);
    f.reset_block(Block::gyro_scale, Mat3::Identity() * sc * sc);
    const double mis = cfg_.cam_misalign_sigma_deg * d;
    f.reset_block(Block::cam_misalign, Mat3::Identity() * mis * mis);
    camera_.correct_start(f, fix);  // the lever move's second-order error
    last_fix_accept_ns_ = fix.t_ns;
    n_.fixes_accepted++;
    innov.push_back(camera_record(fix.t_ns, "start", 3, true));
    catch_up(t_from, innov);
}

// Propagates the new filter from t_from over the IMU kept from before its start, as history steps: a fix between
// the first one and the newest IMU sample finds its interval (the second fix of a run is not stale).
void Estimator::catch_up(int64_t t_from_ns, std::vector<InnovationRecord> &innov)
{
    for (const ImuInterval &iv : prestart_) {
        if (iv.t_ns <= t_from_ns)
            continue;
        Step &s = hist_push();
        s.imu = iv;
        s.t0_ns = iv.t_ns - (int64_t)std::llround(iv.dt_s * 1e9);
        if (s.t0_ns < t_from_ns) {
            const double a = (double)(iv.t_ns - t_from_ns) / (double)(iv.t_ns - s.t0_ns);
            s.imu.dt_s *= a;
            s.imu.dtheta_rad *= a;
            s.imu.dvel_m_s *= a;
            s.t0_ns = t_from_ns;
        }
        s.index = step_index_++;
        s.due = 0;
        ekf_->save(s.before);
        run_step(s, innov);
    }
    prestart_.clear();
}

constexpr double kNisCap = 50.0;  // one fix's share of the likelihood and of the NIS window (outliers)

void Estimator::note_fix(const InnovationRecord &rec, bool used)
{
    if (rec.dim <= 0)
        return;
    const double nis = std::min(rec.nis, kNisCap);
    ll_ -= 0.5 * (nis + rec.log_det_s);
    if (cfg_.nis_window > 0) {
        nis_recent_.push_back(nis);
        while ((int)nis_recent_.size() > cfg_.nis_window)
            nis_recent_.pop_front();
    }
    gated_in_a_row_ = used && rec.reason.empty() ? 0 : gated_in_a_row_ + 1;
}

// chi-square quantile (Wilson-Hilferty) at the standard normal quantile z, for the NIS bounds
static double chi2_quantile(double k, double z)
{
    const double a = 2.0 / (9.0 * k);
    const double c = 1.0 - a + z * std::sqrt(a);
    return k * c * c * c;
}

// A fix inside a full ZUPT's still spell: its NIS joins the spell's (weight 0.8 a fix, ~5 fixes); beyond the 99.99 %
// bound the fixes say the platform moves while the IMU looks still (a glide, a creep: a constant velocity is
// invisible to the detector) and the spell is vetoed (zupt_full.veto_*). Run on every pass over the fix (a
// re-propagation repeats it), counted on the first.
void Estimator::check_still_against_fix(const InnovationRecord &rec, bool first, std::vector<InnovationRecord> &innov)
{
    NominalState &x = ekf_->x;
    if (x.still_since_ns < 0 || rec.dim <= 0 || !std::isfinite(rec.nis))
        return;
    constexpr double kDecay = 0.8;
    x.still_fix_nis = kDecay * x.still_fix_nis + std::min(rec.nis, kNisCap);
    x.still_fix_dof = kDecay * x.still_fix_dof + rec.dim;
    if (x.still_fix_nis <= chi2_quantile(x.still_fix_dof, 3.7190164854556804))  // 99.99 %
        return;
    const ZuptFullConfig &z = cfg_.aiding.get<ZuptFullConfig>();
    const double spell_s = std::clamp((rec.t_ns - x.still_since_ns) * 1e-9, 0.0, z.veto_s);
    x.position_held = false;
    x.velocity_reset = true;
    x.still_since_ns = -1;
    x.zupt_veto_until_ns = rec.t_ns + (int64_t)std::llround(z.veto_s * 1e9);
    Eigen::MatrixXd p = ekf_->covariance();
    const int ip = ekf_->layout().at(Block::pos), iv = ekf_->layout().at(Block::vel);
    const double c2 = z.veto_creep_m_s * z.veto_creep_m_s;
    p.block<3, 3>(iv, iv) += Mat3::Identity() * c2;
    p.block<3, 3>(ip, ip) += Mat3::Identity() * c2 * spell_s * spell_s;
    ekf_->set_covariance(p);
    if (first) {
        n_.zupt_vetoes++;
        InnovationRecord r;
        r.t_ns = rec.t_ns;
        r.source = "zupt_full";
        r.reason = "veto";
        innov.push_back(r);
    }
}

// The filter's own consistency checks: the recent fixes agree with the stated covariance
bool Estimator::consistent() const
{
    if (cfg_.gated_in_a_row > 0 && gated_in_a_row_ >= cfg_.gated_in_a_row)
        return false;
    const size_t n = nis_recent_.size();
    if (n >= 3) {
        double sum = 0.0;
        for (double v : nis_recent_)
            sum += v;
        if (sum > chi2_quantile(3.0 * (double)n, 2.3263478740408408))  // 99 %
            return false;
    }
    return true;
}

double Estimator::yaw_sigma_rad() const
{
    if (!ekf_)
        return M_PI;
    return std::sqrt(std::max(0.0, ekf_->cov(Block::att, Block::att)(2, 2)));
}

void Estimator::pose_now(int64_t t_ns, PoseRecord &p) const
{
    p.t_ns = t_ns;
    p.x = ekf_->x;
    const bool cov_finite = ekf_->pose_cov(p.cov_p_m2, p.cov_v_m2_s2, p.cov_att_rad2);
    p.since_fix_s = std::max(0.0, (t_ns - last_fix_accept_ns_) * 1e-9);
    p.horiz_err_2sigma_m = 2.0 * std::sqrt(std::max(0.0, p.cov_p_m2(0, 0) + p.cov_p_m2(1, 1)));
    const bool finite = cov_finite && p.x.p_m.allFinite();
    p.reliable = finite && 0.5 * cfg_.reliable_drms * p.horiz_err_2sigma_m <= cfg_.tolerance_m &&
                 2.0 * yaw_sigma_rad() <= cfg_.heading_tolerance_deg * M_PI / 180.0 && consistent();
    if (p.since_fix_s <= cfg_.camera_aiding_hold_s)
        p.aiding = Aiding::camera;
    else if ((t_ns - last_zupt_full_ns_) * 1e-9 <= 0.5)
        p.aiding = Aiding::zupt;
    else
        p.aiding = Aiding::inertial;
}

EstimatorBank::EstimatorBank(const EstimatorConfig &cfg, const Rig &rig) : cfg_(cfg), rig_(rig)
{
    const int n = std::max(1, cfg.heading_hypotheses);
    for (int k = 0; k < n; k++) {
        m_.push_back(std::make_unique<Estimator>(cfg_, rig_));
        m_.back()->set_heading_hypothesis(k, n);
    }
    mp_.resize(m_.size());
    mi_.resize(m_.size());
}

// After a restart of a settled bank: every hypothesis again, from the sample the restart began with.
void EstimatorBank::rebuild(const ImuInput &first)
{
    base_ += m_[best_]->counters();
    const Estimator::SensorPrior prior = m_[best_]->sensor_prior();
    m_.clear();
    const int n = std::max(1, cfg_.heading_hypotheses);
    std::vector<PoseRecord> p;
    std::vector<InnovationRecord> r;
    for (int k = 0; k < n; k++) {
        m_.push_back(std::make_unique<Estimator>(cfg_, rig_));
        m_.back()->set_heading_hypothesis(k, n);
        m_.back()->wait_for_levelling();
        m_.back()->set_sensor_prior(prior);
        m_.back()->on_imu(first, p, r);
    }
    mp_.assign(m_.size(), {});
    mi_.assign(m_.size(), {});
    best_ = 0;
    moved_ = have_ref_ = false;
}

EstimatorCounters EstimatorBank::counters() const
{
    EstimatorCounters c = m_[best_]->counters();
    c += base_;
    return c;
}

template <class F> void EstimatorBank::each(F &&f, std::vector<PoseRecord> *poses, std::vector<InnovationRecord> &innov)
{
    for (size_t i = 0; i < m_.size(); i++) {
        mp_[i].clear();
        mi_[i].clear();
        f(*m_[i], mp_[i], mi_[i]);
    }
    settle();
    const bool bank = m_.size() > 1;
    if (poses) {
        // while the bank is open the pose is the most likely member's, its covariance the mixture's about it: each
        // member's weight (its likelihood) times its offset from the pose, added to the member's own covariance
        // (the best member's covariance alone was up to 20x too small while the hypotheses disagreed)
        std::vector<double> w(m_.size(), 0.0);
        if (bank) {
            double sum = 0.0;
            const double top = m_[best_]->log_likelihood();
            for (size_t i = 0; i < m_.size(); i++)
                sum += w[i] = std::exp(std::max(-700.0, m_[i]->log_likelihood() - top));
            for (double &wi : w)
                wi /= sum;
        }
        for (size_t j = 0; j < mp_[best_].size(); j++) {
            PoseRecord p = mp_[best_][j];
            p.reliable = p.reliable && !bank;  // the heading is not settled yet
            if (bank) {
                Mat3 sp = Mat3::Zero(), sv = Mat3::Zero();
                double sy = 0.0, wp = 0.0;
                const double yb = yaw_of(p.x.q_site_from_body);
                for (size_t i = 0; i < m_.size(); i++) {
                    if (mp_[i].size() <= j || mp_[i][j].t_ns != p.t_ns)
                        continue;
                    const PoseRecord &q = mp_[i][j];
                    const Vec3 dp = q.x.p_m - p.x.p_m, dv = q.x.v_m_s - p.x.v_m_s;
                    const double dy = wrap_pi(yaw_of(q.x.q_site_from_body) - yb);
                    sp += w[i] * (q.cov_p_m2 + dp * dp.transpose());
                    sv += w[i] * (q.cov_v_m2_s2 + dv * dv.transpose());
                    sy += w[i] * (q.cov_att_rad2(2, 2) + dy * dy);
                    wp += w[i];
                }
                if (wp > 0.0) {
                    p.cov_p_m2 = sp / wp;
                    p.cov_v_m2_s2 = sv / wp;
                    p.cov_att_rad2(2, 2) = sy / wp;
                    p.horiz_err_2sigma_m = 2.0 * std::sqrt(std::max(0.0, p.cov_p_m2(0, 0) + p.cov_p_m2(1, 1)));
                }
            }
            poses->push_back(p);
        }
    }
    innov.insert(innov.end(), mi_[best_].begin(), mi_[best_].end());
}

void EstimatorBank::on_imu(const ImuInput &imu, std::vector<PoseRecord> &poses, std::vector<InnovationRecord> &innov)
{
    const bool was = m_[0]->started();
    const int64_t restarts = m_[0]->counters().restarts;
    each([&](Estimator &e, std::vector<PoseRecord> &p, std::vector<InnovationRecord> &i) { e.on_imu(imu, p, i); },
         &poses, innov);
    if (m_[0]->counters().restarts > restarts) {
        if (was && m_.size() < (size_t)std::max(1, cfg_.heading_hypotheses))
            rebuild(imu);
        else
            moved_ = have_ref_ = false;  // each member restarted: the fixes before it show no motion after it
    }
}

void EstimatorBank::on_fix(const FixInput &fix, std::vector<InnovationRecord> &innov)
{
    each([&](Estimator &e, std::vector<PoseRecord> &, std::vector<InnovationRecord> &i) { e.on_fix(fix, i); }, nullptr,
         innov);
    if (m_.size() > 1 && !moved_ && m_[best_]->started()) {
        for (const InnovationRecord &r : mi_[best_])
            if (r.source == "camera" && r.accepted && r.t_ns == fix.t_ns) {
                note_motion(fix);
                break;
            }
        if (moved_)
            settle();
    }
}

constexpr double kBankMovedChi2 = 18.42;  // 99.99 % of chi-square with 2 dof: a horizontal displacement, not noise

// An accepted fix: the first is the reference; a later one whose horizontal offset from it is beyond the 99.99 %
// bound of both fixes' stated covariances says the platform moved.
void EstimatorBank::note_motion(const FixInput &fix)
{
    auto horiz_cov = [](const Mat3 &c) {
        Eigen::Matrix2d h = 0.5 * (c.topLeftCorner<2, 2>() + c.topLeftCorner<2, 2>().transpose());
        if (!h.allFinite() || h.trace() <= 0.0)
            h = Eigen::Matrix2d::Identity() * 0.05 * 0.05;  // a fix that states none: 5 cm (as the start takes it)
        return h;
    };
    if (!have_ref_) {
        ref_p_m_ = fix.p_body_m;
        ref_cov_m2_ = fix.cov_p_m2;
        have_ref_ = true;
        return;
    }
    const Eigen::Vector2d d = (fix.p_body_m - ref_p_m_).head<2>();
    const Eigen::Matrix2d s = horiz_cov(ref_cov_m2_) + horiz_cov(fix.cov_p_m2);
    const double det = s(0, 0) * s(1, 1) - s(0, 1) * s(1, 0);
    if (!(det > 0.0))
        return;
    const double m2 = (s(1, 1) * d.x() * d.x() - 2.0 * s(0, 1) * d.x() * d.y() + s(0, 0) * d.y() * d.y()) / det;
    moved_ = m2 > kBankMovedChi2;
}

void EstimatorBank::on_ins(const InsInput &ins, std::vector<InnovationRecord> &innov)
{
    each([&](Estimator &e, std::vector<PoseRecord> &, std::vector<InnovationRecord> &i) { e.on_ins(ins, i); }, nullptr,
         innov);
}

constexpr double kBankPruneLogLik = 20.0;  // a hypothesis e^20 times less likely than the best is dropped
constexpr double kBankMergeYawRad = 3.0 * M_PI / 180.0;
constexpr double kBankMergePosM = 0.1;

void EstimatorBank::settle()
{
    auto drop = [&](size_t i) {
        m_.erase(m_.begin() + (long)i);
        mp_.erase(mp_.begin() + (long)i);
        mi_.erase(mi_.begin() + (long)i);
    };
    best_ = 0;
    if (m_.size() == 1 || !m_[0]->started())
        return;
    if (!m_[0]->bank_start()) {  // the start had a heading: one filter
        while (m_.size() > 1)
            drop(m_.size() - 1);
        return;
    }
    double top = -INFINITY;
    for (const auto &e : m_)
        top = std::max(top, e->log_likelihood());
    for (size_t i = m_.size(); moved_ && i-- > 0;)  // (not before the fixes show motion: note_motion)
        if (m_.size() > 1 && m_[i]->log_likelihood() < top - kBankPruneLogLik)
            drop(i);
    // two hypotheses that came to the same heading and position: the less likely one goes
    for (size_t i = 0; i < m_.size(); i++)
        for (size_t j = m_.size(); j-- > i + 1;) {
            const NominalState &a = m_[i]->ekf()->x, &b = m_[j]->ekf()->x;
            if (std::abs(wrap_pi(yaw_of(a.q_site_from_body) - yaw_of(b.q_site_from_body))) < kBankMergeYawRad &&
                (a.p_m - b.p_m).head<2>().norm() < kBankMergePosM) {
                if (m_[j]->log_likelihood() > m_[i]->log_likelihood())
                    std::swap(m_[i], m_[j]), std::swap(mp_[i], mp_[j]), std::swap(mi_[i], mi_[j]);
                drop(j);
            }
        }
    for (size_t i = 1; i < m_.size(); i++)
        if (m_[i]->log_likelihood() > m_[best_]->log_likelihood())
            best_ = i;
}

}  // namespace rigsync
