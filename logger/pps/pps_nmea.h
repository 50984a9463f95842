/* pps_nmea: a stream parser for the GNSS receiver's time sentences (ZDA, RMC from any talker), checksum checked. */
#ifndef PPS_NMEA_H
#define PPS_NMEA_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PPS_NMEA_MAX_LEN 120   /* NMEA 0183 allows 82; some receivers send longer */
#define PPS_GPS_EPOCH_UNIX_S 315964800LL  /* 1980-01-06T00:00:00Z */

typedef struct pps_nmea_time {
    int64_t utc_s;     /* whole UTC second of the time field, s since 1970-01-01 (23:59:60 counts as the next 00) */
    int32_t frac_ns;   /* the sentence's fraction of a second, ns */
    char talker[3];    /* "GP", "GN", "GL", "GA", "BD", ... */
    char kind[4];      /* "ZDA", "RMC" or "P04" (u-blox $PUBX,04) */
    int valid;         /* RMC status A, or a ZDA or PUBX,04; 0 for RMC status V */
    int leap_second;   /* the time field said second 60 (a positive leap second: utc_s is the next 00) */
    int gps_utc_s;     /* GPS - UTC the receiver says, s (PUBX,04 leapSec), when gps_utc_known */
    int gps_utc_known; /* 1: from the satellites; 0: not sent, or the firmware's default (PUBX,04 "18D") */
} pps_nmea_time_t;

typedef struct pps_nmea {
    char   buf[PPS_NMEA_MAX_LEN + 1];
    size_t len;
    int    in_sentence;
    uint64_t sentences;        /* complete sentences with a good checksum */
    uint64_t times;            /* of them, time sentences delivered */
    uint64_t checksum_errors;  /* bad or missing checksum */
    uint64_t malformed;        /* a ZDA/RMC with a bad field, junk inside a sentence, too long */
} pps_nmea_t;

typedef void (*pps_nmea_cb)(void *user, const pps_nmea_time_t *t);

void pps_nmea_init(pps_nmea_t *p);
/* any bytes, any split; calls cb for each ZDA/RMC with a good checksum and sane fields */
void pps_nmea_push(pps_nmea_t *p, const uint8_t *buf, size_t len, pps_nmea_cb cb, void *user);

/*
 * One sentence from '$' up to (not including) the line end. Returns 1 and
 * fills *out for a ZDA/RMC/PUBX,04 (u-blox: time, date, UTC time of week and week, leapSec: GPS - UTC with a
 * 'D' when it is the firmware's default, not yet from the satellites), 0 for another good sentence, -1 for a bad or
 * missing checksum, -2 for a malformed ZDA/RMC or address.
 */
int pps_nmea_parse(const char *s, size_t len, pps_nmea_time_t *out);

/* days since 1970-01-01 of a proleptic Gregorian date */
int64_t pps_days_from_civil(int year, int month, int day);

/* GPS seconds of a UTC second given GPS - UTC in leap seconds */
static inline int64_t pps_gps_from_utc_s(int64_t utc_s, int leap_s)
{
    return utc_s - PPS_GPS_EPOCH_UNIX_S + leap_s;
}

#ifdef __cplusplus
}
#endif
#endif
