/* test_rovins_time: INS UTC to GPS ns, and the local ENU frame of --origin. */
#include "rs_test.h"
#include "rovins_enu.h"
#include "rovins_time.h"

static void rovins_time_converts_utc_date_to_gps_ns(void)
{
    RS_CHECK(rovins_days_from_civil(1970, 1, 1) == 0);
    RS_CHECK(rovins_days_from_civil(1980, 1, 6) == 3657);
    /* GPS epoch itself, no leap seconds then */
    RS_CHECK(rovins_utc_to_gps_ns(1980, 1, 6, 0, 0) == 0);
    /* 2019-03-14 15:44:58.3535 UTC (the V3 capture's validity 566983535 as time of day) */
    int64_t tod = 566983535LL * 100000LL;
    int64_t g = rovins_utc_to_gps_ns(2019, 3, 14, tod, 18);
    int64_t days = rovins_days_from_civil(2019, 3, 14) - 3657;
    RS_CHECK(g == days * ROVINS_DAY_NS + tod + 18000000000LL);
    RS_CHECK(rovins_utc_to_gps_ns(2019, 2, 30, 0, 18) == -1);
    RS_CHECK(rovins_utc_to_gps_ns(2019, 13, 1, 0, 18) == -1);
}

static void rovins_time_resolves_day_from_nearby_gps_time(void)
{
    int64_t tod = 23LL * 3600 * 1000000000LL + 59LL * 60 * 1000000000LL;   /* 23:59 UTC */
    int64_t truth = rovins_utc_to_gps_ns(2026, 12, 13, tod, 18);
    /* the stamp is a few seconds off and already past midnight in GPS time */
    RS_CHECK(rovins_tod_near_gps_ns(tod, truth + 90LL * 1000000000LL, 18) == truth);
    RS_CHECK(rovins_tod_near_gps_ns(tod, truth - 5LL * 1000000000LL, 18) == truth);
    int64_t tod2 = 30LL * 1000000000LL;                                  /* 00:00:30 next day */
    int64_t truth2 = rovins_utc_to_gps_ns(2026, 12, 14, tod2, 18);
    RS_CHECK(rovins_tod_near_gps_ns(tod2, truth2 - 60LL * 1000000000LL, 18) == truth2);
}

static void rovins_enu_puts_points_where_wgs84_says(void)
{
    rovins_enu_t *e = rovins_enu_new(48.8991, 2.062, 3000.0);
    RS_CHECK(e != NULL);
    if (!e)
        return;
    double p[3];
    rovins_enu_forward(e, 48.8991, 2.062, 3000.0, p);
    RS_CHECK_NEAR(p[0], 0.0, 1e-6);
    RS_CHECK_NEAR(p[1], 0.0, 1e-6);
    RS_CHECK_NEAR(p[2], 0.0, 1e-6);
    /* 0.001 deg north is about 111.2 m at this latitude (meridian arc) */
    rovins_enu_forward(e, 48.8992 + 0.0009, 2.062, 3000.0, p);
    RS_CHECK_NEAR(p[1], 111.19, 0.1);
    RS_CHECK_NEAR(p[0], 0.0, 1e-3);
    /* longitude 0..360 as Std Bin sends it means the same place */
    double q[3];
    rovins_enu_forward(e, 48.8991, 2.063, 3001.0, p);
    rovins_enu_forward(e, 48.8991, 362.063, 3001.0, q);
    RS_CHECK_NEAR(p[0], q[0], 1e-6);
    RS_CHECK_NEAR(p[0], 73.2, 0.2);
    RS_CHECK_NEAR(p[2], 1.0, 1e-3);
    double lat, lon, h;
    rovins_enu_reverse(e, p, &lat, &lon, &h);
    RS_CHECK_NEAR(lat, 48.8991, 1e-9);
    RS_CHECK_NEAR(lon, 2.063, 1e-9);
    rovins_enu_free(e);
    RS_CHECK(rovins_enu_new(91.0, 0, 0) == NULL);
}

int main(void)
{
    RS_RUN(rovins_time_converts_utc_date_to_gps_ns);
    RS_RUN(rovins_time_resolves_day_from_nearby_gps_time);
    RS_RUN(rovins_enu_puts_points_where_wgs84_says);
    RS_DONE();
}
