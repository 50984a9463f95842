// Decoding the fused POSE for the tags service (any bytes: the fuzz target fuzz_tags_pose_msg drives it).
#include "tags_pose_msg.hpp"

#include <cmath>

#include "rigsync/pose_t.hpp"

namespace rigsync {

int tags_fused_pose_from_lcm(const void *data, int size, TagsFusedPose &out)
{
    pose_t p;  // no variable-length field: exactly its size, then the generated decoder is safe
    if (!data || size != p.getEncodedSize() || p.decode(data, 0, size) != size)
        return TAGS_POSE_MALFORMED;
    TagsFusedPose q;
    q.t_ns = p.header.t_ns;
    q.q = Eigen::Quaterniond(p.q_site_from_body[0], p.q_site_from_body[1], p.q_site_from_body[2],
                             p.q_site_from_body[3]);
    const double tr = p.cov_att_rad2[0] + p.cov_att_rad2[4] + p.cov_att_rad2[8];
    if (!(q.q.norm() > 0.5) || !std::isfinite(q.q.norm()) || !std::isfinite(tr) || tr < 0)
        return TAGS_POSE_UNUSABLE;
    q.q.normalize();
    q.sigma_rad = std::sqrt(tr);
    const double trp = p.cov_p_m2[0] + p.cov_p_m2[4] + p.cov_p_m2[8];
    q.p = Eigen::Vector3d(p.p_m[0], p.p_m[1], p.p_m[2]);
    q.v = Eigen::Vector3d(p.v_m_s[0], p.v_m_s[1], p.v_m_s[2]);
    q.sigma_p_m = std::isfinite(trp) && trp >= 0 ? std::sqrt(trp) : -1.0;
    if (!q.p.allFinite() || !q.v.allFinite())
        q.sigma_p_m = -1.0;  // attitude only
    out = q;
    return TAGS_POSE_OK;
}

}  // namespace rigsync
