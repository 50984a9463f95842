/* rovins_enu: a C-callable local East-North-Up frame around an origin (GeographicLib LocalCartesian, WGS84). */
#ifndef ROVINS_ENU_H
#define ROVINS_ENU_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct rovins_enu rovins_enu_t;

/* origin latitude/longitude in degrees (any longitude convention), height in m; NULL on bad input */
rovins_enu_t *rovins_enu_new(double lat0_deg, double lon0_deg, double h0_m);
void rovins_enu_free(rovins_enu_t *enu);
/*
 * Position of (lat, lon, h) in the frame, m. Heights must share the origin's
 * reference (the INS reports geoid or ellipsoid heights per its setting;
 * over a site the difference is a constant that cancels).
 */
void rovins_enu_forward(const rovins_enu_t *enu, double lat_deg, double lon_deg, double h_m, double p_enu_m[3]);
void rovins_enu_reverse(const rovins_enu_t *enu, const double p_enu_m[3], double *lat_deg, double *lon_deg, double *h_m);

#ifdef __cplusplus
}
#endif
#endif
