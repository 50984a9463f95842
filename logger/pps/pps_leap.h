/* pps_leap: GPS - UTC from a leap-second file (the IERS/NTP leap-seconds.list format). */
#ifndef PPS_LEAP_H
#define PPS_LEAP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* where Debian's tzdata puts the list (the default of rigsync-pps --leap-file) */
#define PPS_LEAP_FILE_DEFAULT "/usr/share/zoneinfo/leap-seconds.list"
#define PPS_LEAP_MAX 64
#define PPS_NTP_MINUS_UNIX_S 2208988800LL   /* 1900-01-01 to 1970-01-01 */
#define PPS_TAI_MINUS_GPS_S 19

/*
 * The file: comment lines start with '#' ("#@ NTP-SECONDS" is the list's expiry); every other line is
 * "NTP-SECONDS TAI-UTC [# date]": from that instant (s since 1900-01-01 UTC) on, TAI - UTC is TAI-UTC seconds.
 * GPS - UTC = TAI - UTC - 19.
 */
typedef struct pps_leap {
    int n;
    int64_t from_utc_s[PPS_LEAP_MAX];   /* s since 1970, ascending */
    int tai_utc_s[PPS_LEAP_MAX];
    int64_t expires_utc_s;              /* 0: the file does not say */
} pps_leap_t;

/* 0, or -1 with err naming the file and the line that is wrong */
int pps_leap_load(pps_leap_t *l, const char *path, char *err, size_t errlen);
/* the same from text in memory (the tests) */
int pps_leap_parse(pps_leap_t *l, const char *text, const char *name, char *err, size_t errlen);
/* GPS - UTC at UTC second utc_s (s since 1970), or -1 before the table's first entry */
int pps_leap_gps_utc(const pps_leap_t *l, int64_t utc_s);

#ifdef __cplusplus
}
#endif
#endif
