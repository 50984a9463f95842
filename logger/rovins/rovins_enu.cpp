// rovins_enu: the C wrapper around GeographicLib::LocalCartesian used for --origin.
#include "rovins_enu.h"

#include <GeographicLib/LocalCartesian.hpp>

#include <cmath>
#include <new>

struct rovins_enu {
    GeographicLib::LocalCartesian lc;
};

extern "C" rovins_enu_t *rovins_enu_new(double lat0_deg, double lon0_deg, double h0_m)
{
    if (!std::isfinite(lat0_deg) || !std::isfinite(lon0_deg) || !std::isfinite(h0_m) || std::fabs(lat0_deg) > 90.0)
        return nullptr;
    try {
        rovins_enu_t *e = new rovins_enu_t;
        e->lc.Reset(lat0_deg, lon0_deg, h0_m);
        return e;
    } catch (...) {
        return nullptr;
    }
}

extern "C" void rovins_enu_free(rovins_enu_t *enu)
{
    delete enu;
}

extern "C" void rovins_enu_forward(const rovins_enu_t *enu, double lat_deg, double lon_deg, double h_m, double p[3])
{
    double x = 0, y = 0, z = 0;
    try {
        enu->lc.Forward(lat_deg, lon_deg, h_m, x, y, z);
    } catch (...) {
        x = y = z = NAN;
    }
    p[0] = x;
    p[1] = y;
    p[2] = z;
}

extern "C" void rovins_enu_reverse(const rovins_enu_t *enu, const double p[3], double *lat_deg, double *lon_deg, double *h_m)
{
    try {
        enu->lc.Reverse(p[0], p[1], p[2], *lat_deg, *lon_deg, *h_m);
    } catch (...) {
        *lat_deg = *lon_deg = *h_m = NAN;
    }
}
