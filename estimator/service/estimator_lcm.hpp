// Conversions between the rigsync LCM types (imu_t, camera_fix_t, ins_t, pose_t, innovation_t) and the estimator.
#pragma once

#include <rigsync/camera_fix_t.hpp>
#include <rigsync/imu_t.hpp>
#include <rigsync/innovation_t.hpp>
#include <rigsync/ins_t.hpp>
#include <rigsync/pose_t.hpp>

#include "estimator.hpp"

namespace rigsync {

ImuInput imu_from_lcm(const imu_t &m, double rate_hz);
FixInput fix_from_lcm(const camera_fix_t &m);
InsInput ins_from_lcm(const ins_t &m);
// src: the header of the IMU sample the pose belongs to; seq: the POSE channel's sequence
pose_t pose_to_lcm(const PoseRecord &p, const header_t &src, int64_t seq);
innovation_t innovation_to_lcm(const InnovationRecord &r, int64_t seq, int8_t sync);
// The same into an existing message (its strings and arrays keep their storage).
void innovation_to_lcm(const InnovationRecord &r, int64_t seq, int8_t sync, innovation_t &o);

}  // namespace rigsync
