/* rovins_time: calendar arithmetic from INS UTC to GPS ns. */
#include "rovins_time.h"

#define GPS_EPOCH_UNIX_S 315964800LL    /* 1980-01-06T00:00:00Z */

int64_t rovins_days_from_civil(int y, int m, int d)
{
    /* the era-based algorithm for the proleptic Gregorian calendar */
    y -= m <= 2;
    int64_t era = (y >= 0 ? y : y - 399) / 400;
    int64_t yoe = y - era * 400;
    int64_t doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
    int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    return era * 146097 + doe - 719468;
}

int64_t rovins_utc_to_gps_ns(int year, int month, int day, int64_t tod_ns, int leap_s)
{
    static const int mdays[12] = {31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    if (year < 1980 || year > 2200 || month < 1 || month > 12 || day < 1 || day > mdays[month - 1])
        return -1;
    if (tod_ns < 0 || tod_ns >= ROVINS_DAY_NS + 1000000000LL)
        return -1;
    int64_t unix_s = rovins_days_from_civil(year, month, day) * 86400LL;
    return (unix_s - GPS_EPOCH_UNIX_S + leap_s) * 1000000000LL + tod_ns;
}

int64_t rovins_tod_near_gps_ns(int64_t tod_ns, int64_t near_gps_ns, int leap_s)
{
    /* UTC ns since the GPS epoch's midnight grid: GPS epoch is itself a UTC midnight */
    int64_t utc_ns = near_gps_ns - (int64_t)leap_s * 1000000000LL;
    int64_t day = utc_ns >= 0 ? utc_ns / ROVINS_DAY_NS : -((-utc_ns + ROVINS_DAY_NS - 1) / ROVINS_DAY_NS);
    int64_t best = 0, best_err = -1;
    for (int k = -1; k <= 1; k++) {
        int64_t cand = (day + k) * ROVINS_DAY_NS + tod_ns + (int64_t)leap_s * 1000000000LL;
        int64_t err = cand > near_gps_ns ? cand - near_gps_ns : near_gps_ns - cand;
        if (best_err < 0 || err < best_err) {
            best = cand;
            best_err = err;
        }
    }
    return best;
}
