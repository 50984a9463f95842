/* rovins_stdbin_blocks: the Std Bin block table (names and sizes per mask bit) and the decoders of each block's fields. */
#include "rovins_stdbin_priv.h"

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

void rovins_stdbin_decode_block(int mask_kind, int bit, rd_t *r, rovins_nav_t *n)
{
    if (mask_kind == ROVINS_MASK_NAV)
        decode_nav_block(bit, r, n);
    else if (mask_kind == ROVINS_MASK_EXT_NAV)
        decode_ext_nav_block(bit, r, n);
    else
        decode_ext_sensor_block(bit, r, n);
}
