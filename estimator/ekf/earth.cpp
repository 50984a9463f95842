// Earth model at the site from GeographicLib: normal gravity at latitude and height, Earth rate at latitude.
#include "earth.hpp"

#include <GeographicLib/Constants.hpp>
#include <GeographicLib/NormalGravity.hpp>

namespace rigsync {

EarthModel earth_at(double lat_deg, double alt_m)
{
    EarthModel e;
    e.lat_deg = lat_deg;
    e.alt_m = alt_m;
    double gy = 0, gz = 0;
    // Gravity() includes the centrifugal part: what an accelerometer at rest on the Earth senses (negated)
    GeographicLib::NormalGravity::WGS84().Gravity(lat_deg, alt_m, gy, gz);
    e.g_site_m_s2 = Vec3(0.0, gy, gz);
    const double w = GeographicLib::Constants::WGS84_omega<double>();
    const double lat = lat_deg * M_PI / 180.0;
    e.omega_ie_site_rad_s = Vec3(0.0, w * std::cos(lat), w * std::sin(lat));
    return e;
}

}  // namespace rigsync
