/* rovins_stdbin: iXblue Std Bin telegram decoding (block table, size and checksum checks) and the resyncing stream parser. */
#include "rovins_stdbin.h"

#include <stdio.h>
#include <string.h>

/* ---- block table: sizes in bytes per bit, from the Std Bin interface description ---- */

typedef struct rovins_block_def {
    const char *name;
    uint16_t bytes;
} rovins_block_def_t;

static const rovins_block_def_t nav_blocks[32] = {
    {"attitude_heading", 12},          /* 0: heading, roll, pitch f32 deg */
    {"attitude_heading_sd", 12},       /* 1 */
    {"rt_heave_surge_sway", 16},       /* 2: heave without lever arm, heave, surge, sway f32 m */
    {"smart_heave", 8},                /* 3: validity u32, heave f32 */
    {"heading_roll_pitch_rate", 12},   /* 4 */
    {"rotation_rate_vessel", 12},      /* 5 */
    {"acceleration_vessel", 12},       /* 6 */
    {"position", 21},                  /* 7: lat f64, lon f64, alt ref u8, alt f32 */
    {"position_sd", 16},               /* 8: north, east, north-east corr, alt f32 */
    {"speed_geographic", 12},          /* 9: north, east, up */
    {"speed_geographic_sd", 12},       /* 10 */
    {"current_geographic", 8},         /* 11: north, east */
    {"current_geographic_sd", 8},      /* 12 */
    {"system_date", 4},                /* 13: day u8, month u8, year u16 */
    {"sensor_status", 8},              /* 14: 2 x u32 */
    {"ins_algo_status", 16},           /* 15: 4 x u32 */
    {"ins_system_status", 12},         /* 16: 3 x u32 */
    {"ins_user_status", 4},            /* 17 */
    {"ahrs_algo_status", 4},           /* 18 */
    {"ahrs_system_status", 12},        /* 19 */
    {"ahrs_user_status", 4},           /* 20 */
    {"heave_surge_sway_speed", 12},    /* 21 */
    {"speed_vessel", 12},              /* 22 */
    {"acceleration_geographic", 12},   /* 23 */
    {"course_speed_over_ground", 8},   /* 24 */
    {"temperatures", 12},              /* 25: FOG, accelerometer, board f32 degC */
    {"attitude_quaternion", 16},       /* 26 */
    {"attitude_quaternion_sd", 12},    /* 27 */
    {"raw_acceleration_vessel", 12},   /* 28 */
    {"acceleration_vessel_sd", 12},    /* 29 */
    {"rotation_rate_vessel_sd", 12},   /* 30 */
    {NULL, 0},                         /* 31: not defined */
};

static const rovins_block_def_t ext_nav_blocks[32] = {
    {"ext.rotation_acceleration_vessel", 12},     /* 0 */
    {"ext.rotation_acceleration_vessel_sd", 12},  /* 1 */
    {"ext.raw_rotation_rate_vessel", 12},         /* 2 */
    {"ext.vehicle_attitude_heading", 12},         /* 3 */
    {"ext.vehicle_attitude_heading_sd", 12},      /* 4 */
    {"ext.vehicle_position", 21},                 /* 5 */
    {"ext.vehicle_position_sd", 16},              /* 6 */
};

static const rovins_block_def_t ext_sensor_blocks[32] = {
    {"sensor.utc", 5},                 /* 0: validity u32, source u8 */
    {"sensor.gnss1", 46},              /* 1 */
    {"sensor.gnss2", 46},              /* 2 */
    {"sensor.gnss_manual", 46},        /* 3 */
    {"sensor.emlog1", 13},             /* 4 */
    {"sensor.emlog2", 13},             /* 5 */
    {"sensor.usbl1", 49},              /* 6 */
    {"sensor.usbl2", 49},              /* 7 */
    {"sensor.usbl3", 49},              /* 8 */
    {"sensor.depth", 12},              /* 9 */
    {"sensor.dvl_ground_speed1", 37},  /* 10 */
    {"sensor.dvl_water_speed1", 33},   /* 11 */
    {"sensor.sound_velocity", 8},      /* 12 */
    {"sensor.dmi", 8},                 /* 13 */
    {"sensor.lbl1", 41},               /* 14 */
    {"sensor.lbl2", 41},               /* 15 */
    {"sensor.lbl3", 41},               /* 16 */
    {"sensor.lbl4", 41},               /* 17 */
    {"sensor.event_marker_a", 9},      /* 18 */
    {"sensor.event_marker_b", 9},      /* 19 */
    {"sensor.event_marker_c", 9},      /* 20 */
    {"sensor.dvl_ground_speed2", 37},  /* 21 */
    {"sensor.dvl_water_speed2", 33},   /* 22 */
    {NULL, 0},                         /* 23: not described to us: unknowable */
    {"sensor.turret_angles", 16},      /* 24 */
    {"sensor.vtg1", 17},               /* 25 */
    {"sensor.vtg2", 17},               /* 26 */
    {"sensor.logbook", 40},            /* 27: validity u32, id u32, 32 ASCII characters */
};

static const rovins_block_def_t *table_of(int kind)
{
    switch (kind) {
    case ROVINS_MASK_NAV: return nav_blocks;
    case ROVINS_MASK_EXT_NAV: return ext_nav_blocks;
    case ROVINS_MASK_EXT_SENSOR: return ext_sensor_blocks;
    default: return NULL;
    }
}

const char *rovins_stdbin_block_name(int kind, int bit)
{
    const rovins_block_def_t *t = table_of(kind);
    if (!t || bit < 0 || bit > 31)
        return NULL;
    return t[bit].name;
}

size_t rovins_stdbin_block_bytes(int kind, int bit)
{
    const rovins_block_def_t *t = table_of(kind);
    if (!t || bit < 0 || bit > 31 || !t[bit].name)
        return 0;
    return t[bit].bytes;
}

size_t rovins_stdbin_header_bytes(int version)
{
    switch (version) {
    case 2: return 21;
    case 3: return 25;
    case 4:
    case 5: return 27;
    default: return 0;
    }
}

uint32_t rovins_stdbin_checksum(const uint8_t *data, size_t len)
{
    uint32_t s = 0;
    for (size_t i = 0; i < len; i++)
        s += data[i];
    return s;
}

/* ---- big-endian reader ---- */

typedef struct rd {
    const uint8_t *p;
} rd_t;

static uint8_t rd_u8(rd_t *r) { return *r->p++; }
static uint16_t rd_u16(rd_t *r)
{
    uint16_t v = (uint16_t)((r->p[0] << 8) | r->p[1]);
    r->p += 2;
    return v;
}
static uint32_t rd_u32(rd_t *r)
{
    uint32_t v = ((uint32_t)r->p[0] << 24) | ((uint32_t)r->p[1] << 16) | ((uint32_t)r->p[2] << 8) | r->p[3];
    r->p += 4;
    return v;
}
static float rd_f32(rd_t *r)
{
    uint32_t u = rd_u32(r);
    float f;
    memcpy(&f, &u, sizeof(f));
    return f;
}
static double rd_f64(rd_t *r)
{
    uint64_t hi = rd_u32(r), lo = rd_u32(r);
    uint64_t u = (hi << 32) | lo;
    double d;
    memcpy(&d, &u, sizeof(d));
    return d;
}
static void rd_f32n(rd_t *r, float *out, int n)
{
    for (int i = 0; i < n; i++)
        out[i] = rd_f32(r);
}
static void rd_text(rd_t *r, char *out, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t c = rd_u8(r);
        out[i] = (c >= 0x20 && c < 0x7f) ? (char)c : (c == 0 ? '\0' : '?');
    }
    out[n] = '\0';
}

static void decode_nav_block(int bit, rd_t *r, rovins_nav_t *n)
{
    switch (bit) {
    case 0:
        n->heading_deg = rd_f32(r); n->roll_deg = rd_f32(r); n->pitch_deg = rd_f32(r);
        n->have |= ROVINS_HAVE_HEADING | ROVINS_HAVE_ROLL_PITCH;
        break;
    case 1:
        n->heading_sd_deg = rd_f32(r); n->roll_sd_deg = rd_f32(r); n->pitch_sd_deg = rd_f32(r);
        n->have |= ROVINS_HAVE_ATT_SD;
        break;
    case 2:
        n->rt_heave_no_lever_m = rd_f32(r); n->rt_heave_m = rd_f32(r);
        n->rt_surge_m = rd_f32(r); n->rt_sway_m = rd_f32(r);
        n->have |= ROVINS_HAVE_RT_HEAVE;
        break;
    case 3:
        n->smart_heave_validity_100us = rd_u32(r); n->smart_heave_m = rd_f32(r);
        n->have |= ROVINS_HAVE_SMART_HEAVE;
        break;
    case 4:
        n->heading_rate_dps = rd_f32(r); n->roll_rate_dps = rd_f32(r); n->pitch_rate_dps = rd_f32(r);
        n->have |= ROVINS_HAVE_HPR_RATE;
        break;
    case 5: rd_f32n(r, n->rot_rate_dps, 3); n->have |= ROVINS_HAVE_ROT_RATE; break;
    case 6: rd_f32n(r, n->accel_m_s2, 3); n->have |= ROVINS_HAVE_ACCEL; break;
    case 7:
        n->lat_deg = rd_f64(r); n->lon_deg = rd_f64(r); n->alt_ref = rd_u8(r); n->alt_m = rd_f32(r);
        n->have |= ROVINS_HAVE_POSITION;
        break;
    case 8:
        n->north_sd_m = rd_f32(r); n->east_sd_m = rd_f32(r);
        n->north_east_corr = rd_f32(r); n->alt_sd_m = rd_f32(r);
        n->have |= ROVINS_HAVE_POS_SD;
        break;
    case 9:
        n->v_north_m_s = rd_f32(r); n->v_east_m_s = rd_f32(r); n->v_up_m_s = rd_f32(r);
        n->have |= ROVINS_HAVE_SPEED_GEO;
        break;
    case 10:
        n->v_north_sd_m_s = rd_f32(r); n->v_east_sd_m_s = rd_f32(r); n->v_up_sd_m_s = rd_f32(r);
        n->have |= ROVINS_HAVE_SPEED_GEO_SD;
        break;
    case 11:
        n->current_north_m_s = rd_f32(r); n->current_east_m_s = rd_f32(r);
        n->have |= ROVINS_HAVE_CURRENT;
        break;
    case 12:
        n->current_north_sd_m_s = rd_f32(r); n->current_east_sd_m_s = rd_f32(r);
        n->have |= ROVINS_HAVE_CURRENT_SD;
        break;
    case 13:
        n->day = rd_u8(r); n->month = rd_u8(r); n->year = rd_u16(r);
        n->have |= ROVINS_HAVE_DATE;
        break;
    case 14:
        for (int i = 0; i < 2; i++) n->sensor_status[i] = rd_u32(r);
        n->have |= ROVINS_HAVE_SENSOR_STATUS;
        break;
    case 15:
        for (int i = 0; i < 4; i++) n->algo_status[i] = rd_u32(r);
        n->have |= ROVINS_HAVE_ALGO_STATUS;
        break;
    case 16:
        for (int i = 0; i < 3; i++) n->system_status[i] = rd_u32(r);
        n->have |= ROVINS_HAVE_SYSTEM_STATUS;
        break;
    case 17: n->user_status = rd_u32(r); n->have |= ROVINS_HAVE_USER_STATUS; break;
    case 18: n->ahrs_algo_status = rd_u32(r); n->have |= ROVINS_HAVE_AHRS_STATUS; break;
    case 19:
        for (int i = 0; i < 3; i++) n->ahrs_system_status[i] = rd_u32(r);
        n->have |= ROVINS_HAVE_AHRS_STATUS;
        break;
    case 20: n->ahrs_user_status = rd_u32(r); n->have |= ROVINS_HAVE_AHRS_STATUS; break;
    case 21:
        n->heave_speed_m_s = rd_f32(r); n->surge_speed_m_s = rd_f32(r); n->sway_speed_m_s = rd_f32(r);
        n->have |= ROVINS_HAVE_HSS_SPEED;
        break;
    case 22: rd_f32n(r, n->v_body_m_s, 3); n->have |= ROVINS_HAVE_SPEED_BODY; break;
    case 23:
        n->accel_north_m_s2 = rd_f32(r); n->accel_east_m_s2 = rd_f32(r); n->accel_up_m_s2 = rd_f32(r);
        n->have |= ROVINS_HAVE_ACCEL_GEO;
        break;
    case 24: n->cog_deg = rd_f32(r); n->sog_m_s = rd_f32(r); n->have |= ROVINS_HAVE_COG_SOG; break;
    case 25:
        n->temp_fog_c = rd_f32(r); n->temp_acc_c = rd_f32(r); n->temp_board_c = rd_f32(r);
        n->have |= ROVINS_HAVE_TEMPERATURES;
        break;
    case 26: rd_f32n(r, n->quat, 4); n->have |= ROVINS_HAVE_QUATERNION; break;
    case 27: rd_f32n(r, n->quat_sd, 3); n->have |= ROVINS_HAVE_QUAT_SD; break;
    case 28: rd_f32n(r, n->raw_accel_m_s2, 3); n->have |= ROVINS_HAVE_RAW_ACCEL; break;
    case 29: rd_f32n(r, n->accel_sd_m_s2, 3); n->have |= ROVINS_HAVE_ACCEL_SD; break;
    case 30: rd_f32n(r, n->rot_rate_sd_dps, 3); n->have |= ROVINS_HAVE_ROT_RATE_SD; break;
    default: break;
    }
}

static void decode_ext_nav_block(int bit, rd_t *r, rovins_nav_t *n)
{
    switch (bit) {
    case 0: rd_f32n(r, n->rot_accel_dps2, 3); n->have |= ROVINS_HAVE_ROT_ACCEL; break;
    case 1: rd_f32n(r, n->rot_accel_sd_dps2, 3); n->have |= ROVINS_HAVE_ROT_ACCEL_SD; break;
    case 2: rd_f32n(r, n->raw_rot_rate_dps, 3); n->have |= ROVINS_HAVE_RAW_ROT_RATE; break;
    case 3:
        n->veh_heading_deg = rd_f32(r); n->veh_roll_deg = rd_f32(r); n->veh_pitch_deg = rd_f32(r);
        n->have |= ROVINS_HAVE_VEHICLE_ATT;
        break;
    case 4:
        n->veh_heading_sd_deg = rd_f32(r); n->veh_roll_sd_deg = rd_f32(r); n->veh_pitch_sd_deg = rd_f32(r);
        n->have |= ROVINS_HAVE_VEHICLE_ATT_SD;
        break;
    case 5:
        n->veh_lat_deg = rd_f64(r); n->veh_lon_deg = rd_f64(r); n->veh_alt_ref = rd_u8(r); n->veh_alt_m = rd_f32(r);
        n->have |= ROVINS_HAVE_VEHICLE_POS;
        break;
    case 6:
        n->veh_north_sd_m = rd_f32(r); n->veh_east_sd_m = rd_f32(r);
        n->veh_north_east_corr = rd_f32(r); n->veh_alt_sd_m = rd_f32(r);
        n->have |= ROVINS_HAVE_VEHICLE_POS_SD;
        break;
    default: break;
    }
}

static void decode_dvl(rd_t *r, rovins_dvl_t *d, int ground)
{
    d->validity_100us = rd_u32(r);
    d->id = rd_u8(r);
    rd_f32n(r, d->v_m_s, 3);
    d->sound_speed_m_s = rd_f32(r);
    d->altitude_m = ground ? rd_f32(r) : 0.0f;
    rd_f32n(r, d->sd_m_s, 3);
}

static void decode_ext_sensor_block(int bit, rd_t *r, rovins_nav_t *n)
{
    rovins_ext_t *e = &n->ext;
    switch (bit) {
    case 0:
        e->utc.validity_100us = rd_u32(r); e->utc.source = rd_u8(r);
        n->have |= ROVINS_HAVE_UTC;
        break;
    case 1: case 2: case 3: {
        rovins_gnss_t *g = &e->gnss[bit - 1];
        g->validity_100us = rd_u32(r); g->id = rd_u8(r); g->quality = rd_u8(r);
        g->lat_deg = rd_f64(r); g->lon_deg = rd_f64(r); g->alt_m = rd_f32(r);
        g->lat_sd_m = rd_f32(r); g->lon_sd_m = rd_f32(r); g->alt_sd_m = rd_f32(r);
        g->lat_lon_cov_m2 = rd_f32(r); g->geoid_sep_m = rd_f32(r);
        break;
    }
    case 4: case 5: {
        int i = bit - 4;
        e->emlog[i].validity_100us = rd_u32(r); e->emlog[i].id = rd_u8(r);
        e->emlog[i].speed_m_s = rd_f32(r); e->emlog[i].sd_m_s = rd_f32(r);
        break;
    }
    case 6: case 7: case 8: {
        rovins_usbl_t *u = &e->usbl[bit - 6];
        u->validity_100us = rd_u32(r); u->id = rd_u8(r); rd_text(r, u->beacon, 8);
        u->lat_deg = rd_f64(r); u->lon_deg = rd_f64(r); u->alt_m = rd_f32(r);
        u->north_sd_m = rd_f32(r); u->east_sd_m = rd_f32(r); u->lat_lon_cov_m2 = rd_f32(r); u->alt_sd_m = rd_f32(r);
        break;
    }
    case 9:
        e->depth.validity_100us = rd_u32(r); e->depth.depth_m = rd_f32(r); e->depth.sd_m = rd_f32(r);
        n->depth_m = e->depth.depth_m;
        n->have |= ROVINS_HAVE_DEPTH;
        break;
    case 10: decode_dvl(r, &e->dvl_ground[0], 1); break;
    case 11: decode_dvl(r, &e->dvl_water[0], 0); break;
    case 12: e->sound_velocity.validity_100us = rd_u32(r); e->sound_velocity.speed_m_s = rd_f32(r); break;
    case 13: e->dmi.validity_100us = rd_u32(r); e->dmi.pulses = (int32_t)rd_u32(r); break;
    case 14: case 15: case 16: case 17: {
        rovins_lbl_t *l = &e->lbl[bit - 14];
        l->validity_100us = rd_u32(r); l->rfu = rd_u8(r); rd_text(r, l->beacon, 8);
        l->lat_deg = rd_f64(r); l->lon_deg = rd_f64(r); l->alt_m = rd_f32(r);
        l->range_m = rd_f32(r); l->range_sd_m = rd_f32(r);
        break;
    }
    case 18: case 19: case 20: {
        int i = bit - 18;
        e->event[i].validity_100us = rd_u32(r); e->event[i].id = rd_u8(r); e->event[i].count = rd_u32(r);
        break;
    }
    case 21: decode_dvl(r, &e->dvl_ground[1], 1); break;
    case 22: decode_dvl(r, &e->dvl_water[1], 0); break;
    case 24:
        e->turret.validity_100us = rd_u32(r); e->turret.heading_deg = rd_f32(r);
        e->turret.roll_deg = rd_f32(r); e->turret.elevation_deg = rd_f32(r);
        break;
    case 25: case 26: {
        int i = bit - 25;
        e->vtg[i].validity_100us = rd_u32(r); e->vtg[i].id = rd_u8(r); e->vtg[i].true_course_deg = rd_f32(r);
        e->vtg[i].magnetic_course_deg = rd_f32(r); e->vtg[i].sog_m_s = rd_f32(r);
        break;
    }
    case 27:
        e->logbook.validity_100us = rd_u32(r); e->logbook.id = rd_u32(r); rd_text(r, e->logbook.text, 32);
        break;
    default: break;
    }
    n->ext_sensor_have |= 1u << bit;
}

static const char *kind_name(int kind)
{
    static const char *names[] = {"navigation", "extended navigation", "external sensor"};
    return names[kind];
}

int rovins_stdbin_decode(const uint8_t *f, size_t len, rovins_nav_t *n, char *why, size_t whylen)
{
    char dummy[8];
    if (!why || !whylen) {
        why = dummy;
        whylen = sizeof(dummy);
    }
    why[0] = '\0';
    memset(n, 0, sizeof(*n));
    n->protocol = ROVINS_PROTO_STDBIN;
    n->utc_time_of_day_s = -1.0;
    if (len < 3) {
        snprintf(why, whylen, "frame of %zu B is shorter than any header", len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    if (f[0] == 'A' && f[1] == 'N') {
        if (f[2] < 3 || f[2] > 5) {
            snprintf(why, whylen, "answer frame version %u is not 3..5", f[2]);
            return ROVINS_STDBIN_BAD_VERSION;
        }
        if (len < ROVINS_STDBIN_ANSWER_HEADER_BYTES) {
            snprintf(why, whylen, "answer header needs 5 B, have %zu", len);
            return ROVINS_STDBIN_TRUNCATED;
        }
        size_t size = ((size_t)f[3] << 8) | f[4];
        n->version = f[2];
        n->telegram_size = (uint16_t)size;
        if (size < ROVINS_STDBIN_ANSWER_HEADER_BYTES + ROVINS_STDBIN_CHECKSUM_BYTES || size > ROVINS_STDBIN_MAX_BYTES) {
            snprintf(why, whylen, "answer size %zu B is outside 9..%d", size, ROVINS_STDBIN_MAX_BYTES);
            return ROVINS_STDBIN_BAD_SIZE;
        }
        if (len < size) {
            snprintf(why, whylen, "answer of %zu B, have %zu", size, len);
            return ROVINS_STDBIN_TRUNCATED;
        }
        rd_t r = {f + size - 4};
        uint32_t said = rd_u32(&r), sum = rovins_stdbin_checksum(f, size - 4);
        if (said != sum) {
            snprintf(why, whylen, "answer checksum: computed 0x%08x, frame says 0x%08x", sum, said);
            return ROVINS_STDBIN_BAD_CHECKSUM;
        }
        return ROVINS_STDBIN_ANSWER;
    }
    if (f[0] != 'I' || f[1] != 'X') {
        snprintf(why, whylen, "frame starts 0x%02x 0x%02x, not 'I','X' or 'A','N'", f[0], f[1]);
        return ROVINS_STDBIN_BAD_HEADER;
    }
    int version = f[2];
    size_t hb = rovins_stdbin_header_bytes(version);
    if (!hb) {
        snprintf(why, whylen, "Std Bin version %d is not 2..5", version);
        return ROVINS_STDBIN_BAD_VERSION;
    }
    if (len < hb) {
        snprintf(why, whylen, "V%d header needs %zu B, have %zu", version, hb, len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    rd_t r = {f + 3};
    n->version = version;
    n->nav_mask = rd_u32(&r);
    if (version >= 3)
        n->ext_nav_mask = rd_u32(&r);
    n->ext_sensor_mask = rd_u32(&r);
    if (version >= 4)
        n->nav_data_size = rd_u16(&r);
    n->telegram_size = rd_u16(&r);
    n->validity_100us = rd_u32(&r);
    n->counter = rd_u32(&r);
    size_t size = n->telegram_size;
    if (size < hb + ROVINS_STDBIN_CHECKSUM_BYTES || size > ROVINS_STDBIN_MAX_BYTES) {
        snprintf(why, whylen, "telegram size %zu B is outside %zu..%d for V%d", size,
                 hb + ROVINS_STDBIN_CHECKSUM_BYTES, ROVINS_STDBIN_MAX_BYTES, version);
        return ROVINS_STDBIN_BAD_SIZE;
    }
    if (len < size) {
        snprintf(why, whylen, "telegram of %zu B, have %zu", size, len);
        return ROVINS_STDBIN_TRUNCATED;
    }
    {
        rd_t c = {f + size - 4};
        uint32_t said = rd_u32(&c), sum = rovins_stdbin_checksum(f, size - 4);
        if (said != sum) {
            snprintf(why, whylen, "checksum: computed 0x%08x, frame says 0x%08x (counter %u)", sum, said, n->counter);
            return ROVINS_STDBIN_BAD_CHECKSUM;
        }
    }

    /* sizes first: a frame whose blocks do not add up is rejected before any block is believed */
    uint32_t masks[3] = {n->nav_mask, version >= 3 ? n->ext_nav_mask : 0, n->ext_sensor_mask};
    size_t sum_blocks = 0, sum_nav = 0;
    int unknown_kind = -1, unknown_bit = -1;
    for (int k = 0; k < 3 && unknown_kind < 0; k++) {
        for (int b = 0; b < 32; b++) {
            if (!(masks[k] & (1u << b)))
                continue;
            size_t bb = rovins_stdbin_block_bytes(k, b);
            if (!bb) {
                unknown_kind = k;
                unknown_bit = b;
                break;
            }
            sum_blocks += bb;
            if (k < 2)
                sum_nav += bb;
        }
    }
    size_t body = size - hb - ROVINS_STDBIN_CHECKSUM_BYTES;
    if (unknown_kind < 0) {
        if (sum_blocks != body) {
            snprintf(why, whylen, "blocks add up to %zu B (header %zu + blocks %zu + checksum 4), telegram size says %zu B",
                     hb + sum_blocks + 4, hb, sum_blocks, size);
            return ROVINS_STDBIN_BAD_SIZE;
        }
        if (version >= 4 && sum_nav != n->nav_data_size) {
            snprintf(why, whylen, "navigation blocks add up to %zu B, navigation data size says %u B",
                     sum_nav, n->nav_data_size);
            return ROVINS_STDBIN_BAD_SIZE;
        }
    } else if (sum_blocks > body) {
        snprintf(why, whylen, "known blocks need %zu B, telegram has %zu B for blocks", sum_blocks, body);
        return ROVINS_STDBIN_BAD_SIZE;
    }

    r.p = f + hb;
    for (int k = 0; k < 3; k++) {
        for (int b = 0; b < 32; b++) {
            if (!(masks[k] & (1u << b)))
                continue;
            if (k == unknown_kind && b == unknown_bit) {
                snprintf(why, whylen, "unknown %s block (bit %d) at offset %zu: the remaining blocks are unknowable",
                         kind_name(k), b, (size_t)(r.p - f));
                return ROVINS_STDBIN_PARTIAL;
            }
            if (k == 0)
                decode_nav_block(b, &r, n);
            else if (k == 1)
                decode_ext_nav_block(b, &r, n);
            else
                decode_ext_sensor_block(b, &r, n);
            if (n->nblocks < ROVINS_MAX_BLOCKS)
                n->blocks[n->nblocks++] = rovins_stdbin_block_name(k, b);
        }
    }
    return ROVINS_STDBIN_OK;
}

/* ---- stream parser ---- */

void rovins_stdbin_parser_init(rovins_stdbin_parser_t *p)
{
    memset(p, 0, sizeof(*p));
}

void rovins_stdbin_parser_reset(rovins_stdbin_parser_t *p)
{
    p->len = 0;
    p->quiet_until = 0;
}

static void discard(rovins_stdbin_parser_t *p, size_t n, int *in_run)
{
    if (n == 0)
        return;
    if (!*in_run) {
        p->resyncs++;
        *in_run = 1;
    }
    p->bytes_discarded += n;
    memmove(p->buf, p->buf + n, p->len - n);
    p->len -= n;
    p->quiet_until = p->quiet_until > n ? p->quiet_until - n : 0;
}

static void consume(rovins_stdbin_parser_t *p, size_t n)
{
    memmove(p->buf, p->buf + n, p->len - n);
    p->len -= n;
    p->quiet_until = p->quiet_until > n ? p->quiet_until - n : 0;
}

/* offset of a later header in the buffer whose whole frame is there with a good checksum, 0 when none */
static size_t later_good_frame(const rovins_stdbin_parser_t *p)
{
    for (size_t j = 1; j + 5 <= p->len; j++) {
        const uint8_t *b = p->buf + j;
        int answer;
        if (b[0] == 'I' && b[1] == 'X')
            answer = 0;
        else if (b[0] == 'A' && b[1] == 'N')
            answer = 1;
        else
            continue;
        size_t hb = answer ? (b[2] >= 3 && b[2] <= 5 ? ROVINS_STDBIN_ANSWER_HEADER_BYTES : 0) : rovins_stdbin_header_bytes(b[2]);
        if (!hb || j + hb > p->len)
            continue;
        size_t off = answer ? 3 : (b[2] == 2 ? 11 : b[2] == 3 ? 15 : 17);
        size_t size = ((size_t)b[off] << 8) | b[off + 1];
        if (size < hb + ROVINS_STDBIN_CHECKSUM_BYTES || j + size > p->len)
            continue;
        uint32_t said = ((uint32_t)b[size - 4] << 24) | ((uint32_t)b[size - 3] << 16) | ((uint32_t)b[size - 2] << 8) | b[size - 1];
        if (said == rovins_stdbin_checksum(b, size - 4))
            return j;
    }
    return 0;
}

/* works on the buffer; 'fed' = bytes of the caller's data in the buffer's tail so far, for end offsets */
static void process(rovins_stdbin_parser_t *p, size_t data_pos, rovins_stdbin_frame_cb on_frame,
                    rovins_stdbin_reject_cb on_reject, void *user)
{
    int in_run = 0;
    for (;;) {
        /* find a header start */
        size_t i = 0;
        while (i + 1 < p->len && !((p->buf[i] == 'I' && p->buf[i + 1] == 'X') || (p->buf[i] == 'A' && p->buf[i + 1] == 'N')))
            i++;
        if (i + 1 >= p->len) {
            /* keep a last byte that may begin a header */
            size_t keep = (p->len > 0 && (p->buf[p->len - 1] == 'I' || p->buf[p->len - 1] == 'A')) ? 1 : 0;
            discard(p, p->len - keep, &in_run);
            return;
        }
        discard(p, i, &in_run);
        if (p->len < 3)
            return;
        int answer = p->buf[0] == 'A';
        int version = p->buf[2];
        size_t hb = answer ? ROVINS_STDBIN_ANSWER_HEADER_BYTES : rovins_stdbin_header_bytes(version);
        if ((answer && (version < 3 || version > 5)) || !hb) {
            discard(p, 1, &in_run);
            continue;
        }
        if (p->len < hb)
            return;
        size_t off = answer ? 3 : (version == 2 ? 11 : version == 3 ? 15 : 17);
        size_t size = ((size_t)p->buf[off] << 8) | p->buf[off + 1];
        size_t min = hb + ROVINS_STDBIN_CHECKSUM_BYTES;
        if (size < min || size > ROVINS_STDBIN_MAX_BYTES) {
            discard(p, 1, &in_run);
            continue;
        }
        if (p->len < size) {
            /* a look-alike header can claim a long frame; a whole good frame later in the buffer proves it false */
            size_t j = later_good_frame(p);
            if (j) {
                discard(p, j, &in_run);
                continue;
            }
            return;
        }
        int real = p->quiet_until == 0;   /* not a look-alike inside a frame already rejected */
        int st = rovins_stdbin_decode(p->buf, size, &p->nav, p->why, sizeof(p->why));
        if (st == ROVINS_STDBIN_BAD_CHECKSUM) {
            if (real) {
                p->checksum_errors++;
                if (on_reject)
                    on_reject(user, st, p->why);
                p->quiet_until = size;
            }
            discard(p, 1, &in_run);
            continue;
        }
        in_run = 0;
        if (st == ROVINS_STDBIN_ANSWER) {
            p->answers++;
            consume(p, size);
            continue;
        }
        if (st == ROVINS_STDBIN_OK || st == ROVINS_STDBIN_PARTIAL) {
            p->frames++;
            if (st == ROVINS_STDBIN_PARTIAL) {
                p->partial++;
                if (on_reject)
                    on_reject(user, st, p->why);
            }
            size_t end = data_pos - (p->len - size);
            consume(p, size);
            p->quiet_until = 0;
            if (on_frame)
                on_frame(user, &p->nav, st, end);
            continue;
        }
        /* checksum good but the content is inconsistent: the frame is whole, so skip it all */
        p->size_errors++;
        if (on_reject)
            on_reject(user, st, p->why);
        consume(p, size);
    }
}

void rovins_stdbin_parser_push(rovins_stdbin_parser_t *p, const uint8_t *data, size_t len,
                               rovins_stdbin_frame_cb on_frame, rovins_stdbin_reject_cb on_reject, void *user)
{
    size_t pos = 0;
    while (pos < len) {
        size_t space = sizeof(p->buf) - p->len;
        size_t n = len - pos < space ? len - pos : space;
        memcpy(p->buf + p->len, data + pos, n);
        p->len += n;
        pos += n;
        process(p, pos, on_frame, on_reject, user);
    }
}
