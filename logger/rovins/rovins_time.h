/* rovins_time: INS UTC time of day (+ date) to GPS time in ns, the rig time base. */
#ifndef ROVINS_TIME_H
#define ROVINS_TIME_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define ROVINS_GPS_MINUS_UTC_S 18       /* leap seconds since 2017-01-01 (default of --leap-s) */
#define ROVINS_DAY_NS 86400000000000LL

/* days from 1970-01-01 to a civil date (proleptic Gregorian) */
int64_t rovins_days_from_civil(int year, int month, int day);

/* GPS ns since 1980-01-06 of a UTC date and time of day; -1 when the date is not valid */
int64_t rovins_utc_to_gps_ns(int year, int month, int day, int64_t tod_ns, int leap_s);

/* GPS ns of a UTC time of day on the day (+-1) that puts it nearest to a GPS time known to within hours */
int64_t rovins_tod_near_gps_ns(int64_t tod_ns, int64_t near_gps_ns, int leap_s);

#ifdef __cplusplus
}
#endif
#endif
