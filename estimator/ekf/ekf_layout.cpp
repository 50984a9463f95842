// The state's layout: which error-state blocks there are and where (ekf.hpp), apart from the filter so the tuning
// reader links without it.
#include "ekf.hpp"

namespace rigsync
{

const char *block_name(Block b)
{
    switch (b) {
    case Block::pos:
        return "pos";
    case Block::vel:
        return "vel";
    case Block::att:
        return "att";
    case Block::accel_bias:
        return "accel_bias";
    case Block::gyro_bias:
        return "gyro_bias";
    case Block::accel_scale:
        return "accel_scale";
    case Block::gyro_scale:
        return "gyro_scale";
    case Block::cam_misalign:
        return "cam_misalign";
    default:
        return "?";
    }
}

StateLayout StateLayout::make(bool accel_scale, bool gyro_scale, bool cam_misalign)
{
    StateLayout l;
    l.offset.fill(-1);
    auto add = [&](Block b) {
        l.offset[(int)b] = l.dim;
        l.dim += 3;
    };
    add(Block::pos);
    add(Block::vel);
    add(Block::att);
    add(Block::accel_bias);
    add(Block::gyro_bias);
    if (accel_scale)
        add(Block::accel_scale);
    if (gyro_scale)
        add(Block::gyro_scale);
    if (cam_misalign)
        add(Block::cam_misalign);
    return l;
}

}  // namespace rigsync
