/* rovins_nav: one decoded iXblue INS output (Std Bin frame or PHINS ASCII burst), in the device's own units. */
#ifndef ROVINS_NAV_H
#define ROVINS_NAV_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { ROVINS_PROTO_STDBIN = 0, ROVINS_PROTO_ASCII = 1 };

/* fields present in a rovins_nav_t (bits of rovins_nav_t.have) */
enum {
    ROVINS_HAVE_HEADING       = 1ull << 0,
    ROVINS_HAVE_ROLL_PITCH    = 1ull << 1,
    ROVINS_HAVE_ATT_SD        = 1ull << 2,
    ROVINS_HAVE_RT_HEAVE      = 1ull << 3,
    ROVINS_HAVE_SMART_HEAVE   = 1ull << 4,
    ROVINS_HAVE_HPR_RATE      = 1ull << 5,
    ROVINS_HAVE_ROT_RATE      = 1ull << 6,
    ROVINS_HAVE_ACCEL         = 1ull << 7,
    ROVINS_HAVE_POSITION      = 1ull << 8,
    ROVINS_HAVE_POS_SD        = 1ull << 9,
    ROVINS_HAVE_SPEED_GEO     = 1ull << 10,
    ROVINS_HAVE_SPEED_GEO_SD  = 1ull << 11,
    ROVINS_HAVE_CURRENT       = 1ull << 12,
    ROVINS_HAVE_CURRENT_SD    = 1ull << 13,
    ROVINS_HAVE_DATE          = 1ull << 14,
    ROVINS_HAVE_SENSOR_STATUS = 1ull << 15,
    ROVINS_HAVE_ALGO_STATUS   = 1ull << 16,
    ROVINS_HAVE_SYSTEM_STATUS = 1ull << 17,
    ROVINS_HAVE_USER_STATUS   = 1ull << 18,
    ROVINS_HAVE_AHRS_STATUS   = 1ull << 19,
    ROVINS_HAVE_HSS_SPEED     = 1ull << 20,
    ROVINS_HAVE_SPEED_BODY    = 1ull << 21,
    ROVINS_HAVE_ACCEL_GEO     = 1ull << 22,
    ROVINS_HAVE_COG_SOG       = 1ull << 23,
    ROVINS_HAVE_TEMPERATURES  = 1ull << 24,
    ROVINS_HAVE_QUATERNION    = 1ull << 25,
    ROVINS_HAVE_QUAT_SD       = 1ull << 26,
    ROVINS_HAVE_RAW_ACCEL     = 1ull << 27,
    ROVINS_HAVE_ACCEL_SD      = 1ull << 28,
    ROVINS_HAVE_ROT_RATE_SD   = 1ull << 29,
    ROVINS_HAVE_ROT_ACCEL     = 1ull << 30,
    ROVINS_HAVE_ROT_ACCEL_SD  = 1ull << 31,
    ROVINS_HAVE_RAW_ROT_RATE  = 1ull << 32,
    ROVINS_HAVE_VEHICLE_ATT   = 1ull << 33,
    ROVINS_HAVE_VEHICLE_ATT_SD = 1ull << 34,
    ROVINS_HAVE_VEHICLE_POS   = 1ull << 35,
    ROVINS_HAVE_VEHICLE_POS_SD = 1ull << 36,
    ROVINS_HAVE_UTC           = 1ull << 37,  /* Std Bin UTC block, or ASCII TIME__ */
    ROVINS_HAVE_UTM           = 1ull << 38,  /* ASCII UTMWGS */
    ROVINS_HAVE_HT_STATUS     = 1ull << 39,  /* ASCII HT_STS */
    ROVINS_HAVE_DEPTH         = 1ull << 40,  /* Std Bin depth block or ASCII DEPIN_ */
};

typedef struct rovins_gnss {
    uint32_t validity_100us;
    uint8_t id, quality;
    double lat_deg, lon_deg;
    float alt_m, lat_sd_m, lon_sd_m, alt_sd_m, lat_lon_cov_m2, geoid_sep_m;
} rovins_gnss_t;

typedef struct rovins_usbl {
    uint32_t validity_100us;
    uint8_t id;
    char beacon[9];                 /* 8 ASCII characters, NUL-terminated here */
    double lat_deg, lon_deg;
    float alt_m, north_sd_m, east_sd_m, lat_lon_cov_m2, alt_sd_m;
} rovins_usbl_t;

typedef struct rovins_dvl {
    uint32_t validity_100us;
    uint8_t id;
    float v_m_s[3];                 /* xv1, xv2, xv3 (DVL frame), m/s */
    float sound_speed_m_s;
    float altitude_m;               /* ground-speed blocks only */
    float sd_m_s[3];
} rovins_dvl_t;

typedef struct rovins_lbl {
    uint32_t validity_100us;
    uint8_t rfu;
    char beacon[9];
    double lat_deg, lon_deg;
    float alt_m, range_m, range_sd_m;
} rovins_lbl_t;

/* external sensor blocks of a Std Bin frame (bit in the external sensor mask in comments) */
typedef struct rovins_ext {
    struct { uint32_t validity_100us; uint8_t source; } utc;                       /* 0 */
    rovins_gnss_t gnss[3];                                                         /* 1 GNSS1, 2 GNSS2, 3 manual */
    struct { uint32_t validity_100us; uint8_t id; float speed_m_s, sd_m_s; } emlog[2]; /* 4, 5 */
    rovins_usbl_t usbl[3];                                                         /* 6, 7, 8 */
    struct { uint32_t validity_100us; float depth_m, sd_m; } depth;                /* 9 */
    rovins_dvl_t dvl_ground[2];                                                    /* 10, 21 */
    rovins_dvl_t dvl_water[2];                                                     /* 11, 22 */
    struct { uint32_t validity_100us; float speed_m_s; } sound_velocity;           /* 12 */
    struct { uint32_t validity_100us; int32_t pulses; } dmi;                       /* 13 */
    rovins_lbl_t lbl[4];                                                           /* 14..17 */
    struct { uint32_t validity_100us; uint8_t id; uint32_t count; } event[3];      /* 18, 19, 20 (A, B, C) */
    struct { uint32_t validity_100us; float heading_deg, roll_deg, elevation_deg; } turret; /* 24 */
    struct { uint32_t validity_100us; uint8_t id; float true_course_deg, magnetic_course_deg, sog_m_s; } vtg[2]; /* 25, 26 */
    struct { uint32_t validity_100us; uint32_t id; char text[33]; } logbook;      /* 27 */
} rovins_ext_t;

#define ROVINS_MAX_BLOCKS 96

typedef struct rovins_nav {
    int protocol;                   /* ROVINS_PROTO_* */
    int version;                    /* Std Bin version 2..5, 0 for ASCII */
    uint32_t nav_mask, ext_nav_mask, ext_sensor_mask;
    uint16_t nav_data_size;         /* V4+: bytes of navigation + extended navigation blocks */
    uint16_t telegram_size;         /* whole frame, bytes */
    uint32_t validity_100us;        /* validity time: time of day with UTC, else since power-up */
    uint32_t counter;               /* telegram counter */
    uint64_t have;                  /* ROVINS_HAVE_* */
    uint32_t ext_sensor_have;       /* external sensor blocks decoded (bits as in the mask) */

    float heading_deg, roll_deg, pitch_deg;
    float heading_sd_deg, roll_sd_deg, pitch_sd_deg;
    float rt_heave_no_lever_m, rt_heave_m, rt_surge_m, rt_sway_m;
    uint32_t smart_heave_validity_100us;
    float smart_heave_m;
    float heading_rate_dps, roll_rate_dps, pitch_rate_dps;
    float rot_rate_dps[3];          /* vessel frame xv1, xv2, xv3, deg/s */
    float accel_m_s2[3];            /* vessel frame, m/s^2 */
    double lat_deg, lon_deg;        /* lon 0..360 in Std Bin */
    uint8_t alt_ref;                /* 0 geoid, 1 ellipsoid */
    float alt_m;
    float north_sd_m, east_sd_m, north_east_corr, alt_sd_m;
    float v_north_m_s, v_east_m_s, v_up_m_s;
    float v_north_sd_m_s, v_east_sd_m_s, v_up_sd_m_s;
    float current_north_m_s, current_east_m_s, current_north_sd_m_s, current_east_sd_m_s;
    uint8_t day, month;
    uint16_t year;
    uint32_t sensor_status[2], algo_status[4], system_status[3], user_status;
    uint32_t ahrs_algo_status, ahrs_system_status[3], ahrs_user_status;
    float heave_speed_m_s, surge_speed_m_s, sway_speed_m_s;
    float v_body_m_s[3];            /* vessel frame xv1, xv2, xv3 */
    float accel_north_m_s2, accel_east_m_s2, accel_up_m_s2;
    float cog_deg, sog_m_s;
    float temp_fog_c, temp_acc_c, temp_board_c;
    float quat[4];                  /* q0 (scalar), q1, q2, q3 as sent */
    float quat_sd[3];
    float raw_accel_m_s2[3], accel_sd_m_s2[3], rot_rate_sd_dps[3];
    float rot_accel_dps2[3], rot_accel_sd_dps2[3], raw_rot_rate_dps[3];
    float veh_heading_deg, veh_roll_deg, veh_pitch_deg;
    float veh_heading_sd_deg, veh_roll_sd_deg, veh_pitch_sd_deg;
    double veh_lat_deg, veh_lon_deg;
    uint8_t veh_alt_ref;
    float veh_alt_m;
    float veh_north_sd_m, veh_east_sd_m, veh_north_east_corr, veh_alt_sd_m;
    rovins_ext_t ext;

    /* PHINS ASCII only */
    double utc_time_of_day_s;       /* TIME__ (or Std Bin: -1) */
    char utm_letter;
    int utm_zone;
    double utm_east_m, utm_north_m, utm_alt_m;
    uint32_t ht_status;
    double depth_m;                 /* DEPIN_ */
    double depth_time_of_day_s;

    int nblocks;                    /* blocks (Std Bin) or sentences (ASCII) decoded, in order */
    const char *blocks[ROVINS_MAX_BLOCKS];
} rovins_nav_t;

/* decoded status flags a field crew needs (from the raw words; 0 when the words are absent) */
typedef struct rovins_flags {
    int navigation, alignment, fine_alignment;
    int pps_detected, utc_detected, internal_time;
    int degraded, failure;
} rovins_flags_t;

void rovins_nav_flags(const rovins_nav_t *nav, rovins_flags_t *flags);

/* --origin LAT,LON,ALT (deg, deg, m): 0 with v filled; -1 not three finite numbers so separated; -2 latitude
 * outside -90..90 (v[0] holds it) */
int rovins_parse_origin(const char *s, double v[3]);

#ifdef __cplusplus
}
#endif
#endif
