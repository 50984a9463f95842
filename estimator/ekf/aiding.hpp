// Aiding sources: their inputs, the innovation record each reports, their own tuning sections and the registry of them.
//
// An aiding source is one aid_*.cpp that owns
// - its tuning: a config struct (defaults in the struct) and the parser of its section of the tuning file;
// - when it runs (its kind): at IMU steps at its own rate (ZUPTs, NHC), or on an input event (FIX, INS);
// - its update: a RateAid (at IMU steps) or an InsAid (on each INS event); the camera, which also starts and
//   resets the filter, is the estimator's own.
// It describes itself in one AidingSourceInfo and is registered with one line in aiding_sources.def; the
// estimator, the tuning parser and the build find it from there. A new source at IMU steps or on INS events is
// its file plus that line. (A source on a new input also needs the input: its LCM type, its channel in the
// service and an Estimator entry point like on_ins.)
#pragma once

#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "earth.hpp"
#include "ekf.hpp"

namespace YAML {
class Node;
}

namespace rigsync {

struct YamlAt;

struct FixInput {
    int64_t t_ns = 0;                 // the frame's instant
    Vec3 p_body_m = Vec3::Zero();     // IMU origin, site frame
    Mat3 cov_p_m2 = Mat3::Zero();
    bool has_attitude = false;
    Quat q_site_from_body = Quat::Identity();
    Mat3 cov_att_rad2 = Mat3::Zero();
};

struct InsInput {
    int64_t t_ns = 0;
    double heading_deg = 0, roll_deg = 0, pitch_deg = 0;            // iXblue conventions
    double heading_sigma_deg = 0, roll_sigma_deg = 0, pitch_sigma_deg = 0;
    bool valid = false;                                             // navigating, no failure
    Quat q_site_from_body() const;  // body FLU, site ENU
};

// The record each update publishes on INNOVATION.
struct InnovationRecord {
    int64_t t_ns = 0;
    std::string source;   // camera, camera_attitude, zupt_vertical, zupt_full, ins_heading, ins_attitude
    int dim = 0;
    double innovation[kMaxMeasDim] = {0};
    double variance[kMaxMeasDim] = {0};
    double test_ratio = 0.0;
    double nis = 0.0;        // normalised innovation squared (also when gated), for the consistency checks
    double log_det_s = 0.0;  // log det S
    bool accepted = false;
    std::string reason;   // "" when accepted: gate, median, stale, not_started, numeric, reset (accepted)
};

// Fills a record from a measurement and its update result.
InnovationRecord innovation_record(int64_t t_ns, const char *source, const Measurement &m, const UpdateResult &r);

// ---- a source's tuning ----

// Base of every source's config struct (copied with the EstimatorConfig that holds it).
struct AidingConfig {
    virtual ~AidingConfig() = default;
    virtual std::unique_ptr<AidingConfig> clone() const = 0;
};
template <class Self>
struct AidingConfigOf : AidingConfig {
    std::unique_ptr<AidingConfig> clone() const override
    {
        return std::make_unique<Self>(static_cast<const Self &>(*this));
    }
};

// The configs of every registered source, in registry order; get<C>() finds a source's by its type.
class AidingConfigs {
public:
    AidingConfigs();  // every source's defaults
    AidingConfigs(const AidingConfigs &o);
    AidingConfigs &operator=(const AidingConfigs &o);
    AidingConfigs(AidingConfigs &&) = default;
    AidingConfigs &operator=(AidingConfigs &&) = default;

    template <class C>
    const C &get() const
    {
        for (const auto &c : v_)
            if (const C *p = dynamic_cast<const C *>(c.get()))
                return *p;
        throw std::logic_error("aiding config type not registered in aiding_sources.def");
    }
    template <class C>
    C &get()
    {
        return const_cast<C &>(static_cast<const AidingConfigs &>(*this).get<C>());
    }
    AidingConfig &at(size_t registry_index) { return *v_[registry_index]; }
    const AidingConfig &at(size_t registry_index) const { return *v_[registry_index]; }

private:
    std::vector<std::unique_ptr<AidingConfig>> v_;
};

// ---- rate-driven sources ----

// What a rate-driven source noted of the IMU up to a step (kept with the step for re-propagation).
struct AidNote {
    bool stationary = false;                // a stationary detector fired at this step
    bool moving = false;                    // this step's sample alone shows motion: a held position is released
    Vec3 mean_gyro_rad_s = Vec3::Zero();    // the detector window's mean rate
};

// One due step of a rate-driven source: its instant, its note, and what the sources before it in the registry
// order did at the same instant.
struct AidStep {
    int64_t t_ns = 0;
    AidNote note;
    bool velocity_held = false;       // in/out: a source already constrained the velocity at this instant
    bool zero_velocity_accepted = false;  // out: an accepted zero-velocity update (the pose reports aiding ZUPT)
};

struct EstimatorConfig;

// The runtime of a source (one per estimator).
class AidSource {
public:
    virtual ~AidSource() = default;
    virtual bool enabled() const = 0;
};

// A rate-driven source.
class RateAid : public AidSource {
public:
    virtual double rate_hz() const = 0;  // due every round(imu_rate_hz / rate_hz) IMU steps
    // Every IMU sample (specific force and rate, body), due or not; due: the source runs at this step (the filter
    // has started). What it notes here travels with the step.
    virtual void observe(const Vec3 &gyro_rad_s, const Vec3 &accel_m_s2, bool due, AidNote &note)
    {
        (void)gyro_rad_s, (void)accel_m_s2, (void)due, (void)note;
    }
    // At a due step, after the propagation to its end.
    virtual void apply(Ekf &ekf, AidStep &step, std::vector<InnovationRecord> &out) = 0;
    // A clean restart (Estimator::restart): forget what observe() kept of the IMU before it (a still run's
    // reference: the rig may have been moved over the gap, and the source is not due while the filter waits)
    virtual void restart() {}
};

// A source on INS events: applied at the event's instant (inside an IMU interval, or by re-propagation).
class InsAid : public AidSource {
public:
    virtual void apply(Ekf &ekf, const InsInput &ins, std::vector<InnovationRecord> &out) = 0;
};

// ---- the registry ----

enum class AidingKind { imu_rate, fix_event, ins_event };

struct AidingSourceInfo {
    const char *section;  // its tuning-file section (lower_case)
    AidingKind kind;      // when it runs
    std::unique_ptr<AidingConfig> (*defaults)();
    // its section (a mapping) into its config; errors name the file and the key (RigError)
    void (*parse)(const YAML::Node &section, const YamlAt &at, AidingConfig &cfg);
    // the runtime: a RateAid for imu_rate, an InsAid for ins_event; nullptr for the camera (fix_event), which the
    // estimator drives itself
    std::unique_ptr<AidSource> (*create)(const EstimatorConfig &cfg, const EarthModel &earth);
};

// Every registered source, in aiding_sources.def order (the order they update at one instant).
const std::vector<const AidingSourceInfo *> &aiding_sources();

}  // namespace rigsync
