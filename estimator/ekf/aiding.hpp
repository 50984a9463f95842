// Aiding inputs and the innovation record every aiding source reports (camera, ZUPTs, INS).
#pragma once

#include <string>
#include <vector>

#include "ekf.hpp"

namespace rigsync {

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
    bool accepted = false;
    std::string reason;   // "" when accepted: gate, median, stale, not_started, numeric, reset (accepted)
};

// Fills a record from a measurement and its update result.
InnovationRecord innovation_record(int64_t t_ns, const char *source, const Measurement &m, const UpdateResult &r);

}  // namespace rigsync
