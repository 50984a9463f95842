// Earth model at the site: WGS84 normal gravity and Earth rate in the site ENU frame (GeographicLib).
#pragma once

#include "ekf_state.hpp"

namespace rigsync {

struct EarthModel {
    Vec3 g_site_m_s2 = Vec3(0, 0, -9.80665);  // gravity (gravitation + centrifugal), site ENU
    Vec3 omega_ie_site_rad_s = Vec3::Zero();  // Earth rotation rate seen in the site frame
    double lat_deg = 0.0;
    double alt_m = 0.0;
};

EarthModel earth_at(double lat_deg, double alt_m);

}  // namespace rigsync
