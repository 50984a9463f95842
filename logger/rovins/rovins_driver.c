/* rovins_driver: rigsync-rovins, iXblue Rovins/PHINS Std Bin or PHINS ASCII (serial, UDP, TCP) to ins_t on INS. */
#include "rovins_ascii.h"
#include "rovins_enu.h"
#include "rovins_stdbin.h"
#include "rovins_time.h"
#include "rs_log.h"
#include "rs_serial.h"
#include "rs_service.h"

#include "rigsync_ins_t.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define DEG2RAD (M_PI / 180.0)
#define ROVINS_TICK_NS 100000            /* validity time: 100 us */
#define ROVINS_TICK_SIGMA_NS 28868.0f    /* 100 us quantisation, 1 sigma (100 / sqrt 12) */

enum { MODE_AUTO = 0, MODE_STDBIN = 1, MODE_ASCII = 2 };

typedef struct rovins_state {
    rs_service_t *svc;
    int mode;                    /* what --protocol asked for */
    int active;                  /* MODE_STDBIN / MODE_ASCII once known (auto locks on the first good frame) */
    int leap_s;
    int leap_set;                /* --leap-s given */
    int have_origin;
    double origin[3];
    rovins_enu_t *enu;
    rovins_stdbin_parser_t stdbin;
    rovins_ascii_parser_t ascii;
    int64_t t_host_ns;
    uint64_t last_sb_checksum, last_sb_resyncs, last_sb_size, last_asc_checksum, last_asc_format;
    int64_t ins_time_samples;
    int64_t last_offset_ns;      /* last t_ins_minus_pps_ns */
    int last_version;
    int have_counter;
    uint32_t last_counter;       /* Std Bin telegram counter, for drops */
} rovins_state_t;

static const rs_option_t rovins_options[] = {
    {"protocol", "stdbin|ascii|auto", "output protocol of the INS (default auto: the first good frame decides)"},
    {"origin", "LAT,LON,ALT", "origin of the local ENU frame (deg, deg, m) for p_local_enu_m"},
    {"leap-s", "N", "GPS - UTC leap seconds for the INS's own UTC time (default 18)"},
    {NULL, NULL, NULL},
};

static int rovins_option(rs_service_t *svc, void *state, const char *name, const char *value)
{
    rovins_state_t *st = state;
    (void)svc;
    if (strcmp(name, "protocol") == 0) {
        if (strcmp(value, "stdbin") == 0)
            st->mode = MODE_STDBIN;
        else if (strcmp(value, "ascii") == 0)
            st->mode = MODE_ASCII;
        else if (strcmp(value, "auto") == 0)
            st->mode = MODE_AUTO;
        else {
            fprintf(stderr, "rigsync-rovins: --protocol: '%s' is not stdbin, ascii or auto\n", value);
            return -1;
        }
        return 0;
    }
    if (strcmp(name, "origin") == 0) {
        double v[3];
        const int rc = rovins_parse_origin(value, v);
        if (rc == -1) {
            fprintf(stderr, "rigsync-rovins: --origin: '%s' is not LAT,LON,ALT (deg,deg,m)\n", value);
            return -1;
        }
        if (rc == -2) {
            fprintf(stderr, "rigsync-rovins: --origin: latitude %g is outside -90..90\n", v[0]);
            return -1;
        }
        memcpy(st->origin, v, sizeof(v));
        st->have_origin = 1;
        return 0;
    }
    if (strcmp(name, "leap-s") == 0) {
        char *end;
        long n = strtol(value, &end, 10);
        if (!*value || *end || n < 0 || n > 100) {
            fprintf(stderr, "rigsync-rovins: --leap-s: '%s' is not a number of leap seconds (0..100)\n", value);
            return -1;
        }
        st->leap_s = (int)n;
        st->leap_set = 1;
        return 0;
    }
    return -1;
}

static int rovins_init(rs_service_t *svc, void *state)
{
    rovins_state_t *st = state;
    st->svc = svc;
    if (!st->leap_set)
        st->leap_s = ROVINS_GPS_MINUS_UTC_S;
    rovins_stdbin_parser_init(&st->stdbin);
    rovins_ascii_parser_init(&st->ascii);
    st->active = st->mode;
    if (st->have_origin) {
        st->enu = rovins_enu_new(st->origin[0], st->origin[1], st->origin[2]);
        if (!st->enu) {
            rs_log_error("--origin %g,%g,%g: GeographicLib refused it", st->origin[0], st->origin[1], st->origin[2]);
            return -1;
        }
    }
    return 0;
}

static void rovins_fini(rs_service_t *svc, void *state)
{
    rovins_state_t *st = state;
    (void)svc;
    rovins_enu_free(st->enu);
    st->enu = NULL;
}

static int64_t wire_ns(rovins_state_t *st, size_t bytes)
{
    if (rs_service_input_kind(st->svc) != RS_INPUT_SERIAL)
        return 0;
    return rs_serial_wire_ns(bytes, rs_service_baud(st->svc));
}

/*
 * The INS's own time when it says it has PPS and UTC: the validity time is
 * then the UTC time of day; with the system date it is absolute, without it
 * the day comes from the PPS-base stamp. Returns -1 when not usable.
 */
static int64_t ins_gps_ns(const rovins_state_t *st, const rovins_nav_t *n, const rovins_flags_t *fl,
                          const rigsync_header_t *hdr)
{
    if (!fl->pps_detected || !fl->utc_detected)
        return -1;
    int64_t tod_ns;
    if (n->protocol == ROVINS_PROTO_ASCII) {
        if (!(n->have & ROVINS_HAVE_UTC))
            return -1;
        tod_ns = llround(n->utc_time_of_day_s * 1e9);
    } else {
        tod_ns = (int64_t)n->validity_100us * ROVINS_TICK_NS;
    }
    if (tod_ns < 0 || tod_ns >= ROVINS_DAY_NS + 1000000000LL)
        return -1;
    if (n->have & ROVINS_HAVE_DATE)
        return rovins_utc_to_gps_ns(n->year, n->month, n->day, tod_ns, st->leap_s);
    if (hdr->sync != RS_SYNC_FREE)
        return rovins_tod_near_gps_ns(tod_ns, hdr->t_ns, st->leap_s);
    return -1;
}

/* which of ins_t's field groups the INS sent (a rejected sentence sent nothing) */
static int32_t valid_bits(uint64_t have)
{
    int32_t v = 0;
    if ((have & ROVINS_HAVE_HEADING) && (have & ROVINS_HAVE_ROLL_PITCH))
        v |= RIGSYNC_INS_T_VALID_ATTITUDE;
    if (have & ROVINS_HAVE_ATT_SD)
        v |= RIGSYNC_INS_T_VALID_ATTITUDE_SIGMA;
    if (have & ROVINS_HAVE_POSITION)
        v |= RIGSYNC_INS_T_VALID_POSITION;
    if (have & ROVINS_HAVE_POS_SD)
        v |= RIGSYNC_INS_T_VALID_POSITION_SIGMA;
    if (have & ROVINS_HAVE_SPEED_GEO)
        v |= RIGSYNC_INS_T_VALID_VELOCITY;
    if (have & ROVINS_HAVE_SPEED_GEO_SD)
        v |= RIGSYNC_INS_T_VALID_VELOCITY_SIGMA;
    if (have & ROVINS_HAVE_ROT_RATE)
        v |= RIGSYNC_INS_T_VALID_RATE;
    if (have & ROVINS_HAVE_ACCEL)
        v |= RIGSYNC_INS_T_VALID_ACCEL;
    if (have & ROVINS_HAVE_RT_HEAVE)
        v |= RIGSYNC_INS_T_VALID_HEAVE;
    return v;
}

/* the doubles of a group not sent are NaN, never a zero that reads as a value */
static void set_missing_nan(rigsync_ins_t *m)
{
    if (!(m->valid & RIGSYNC_INS_T_VALID_ATTITUDE))
        m->heading_deg = m->roll_deg = m->pitch_deg = NAN;
    if (!(m->valid & RIGSYNC_INS_T_VALID_ATTITUDE_SIGMA))
        m->heading_sigma_deg = m->roll_sigma_deg = m->pitch_sigma_deg = NAN;
    if (!(m->valid & RIGSYNC_INS_T_VALID_POSITION))
        m->lat_deg = m->lon_deg = m->alt_m = NAN;
    for (int i = 0; i < 3; i++) {
        if (!(m->valid & RIGSYNC_INS_T_VALID_POSITION_SIGMA))
            m->pos_sigma_m[i] = NAN;
        if (!(m->valid & RIGSYNC_INS_T_VALID_VELOCITY))
            m->v_enu_m_s[i] = NAN;
        if (!(m->valid & RIGSYNC_INS_T_VALID_VELOCITY_SIGMA))
            m->v_sigma_m_s[i] = NAN;
        if (!(m->valid & RIGSYNC_INS_T_VALID_RATE))
            m->rate_rad_s[i] = NAN;
        if (!(m->valid & RIGSYNC_INS_T_VALID_ACCEL))
            m->accel_m_s2[i] = NAN;
        if (!(m->valid & RIGSYNC_INS_T_VALID_HEAVE))
            m->heave_surge_sway_m[i] = NAN;
    }
}

static void publish(rovins_state_t *st, const rovins_nav_t *n, int complete, int64_t t_host_ns, int64_t t_first_host_ns,
                    int64_t wire)
{
    rs_service_t *svc = st->svc;
    rigsync_ins_t m;
    memset(&m, 0, sizeof(m));
    rovins_flags_t fl;
    rovins_nav_flags(n, &fl);

    int stdbin = n->protocol == ROVINS_PROTO_STDBIN;
    if (stdbin || (n->have & ROVINS_HAVE_UTC)) {
        int64_t step = rs_service_stamp(svc, n->validity_100us, stdbin ? t_host_ns : t_first_host_ns, wire, &m.header);
        /* the Std Bin counter counts telegrams; the validity step would count output periods only at a known rate */
        (void)step;
    } else {
        rs_service_stamp_host(svc, 0, t_host_ns, t_first_host_ns - wire, &m.header);
    }
    int64_t ins_ns = ins_gps_ns(st, n, &fl, &m.header);
    if (ins_ns >= 0) {
        m.t_ins_minus_pps_ns = m.header.sync != RS_SYNC_FREE ? ins_ns - m.header.t_ns : 0;
        m.header.t_ns = ins_ns;
        m.header.sync = RS_SYNC_LOCKED;
        m.header.t_sigma_ns = ROVINS_TICK_SIGMA_NS;
        m.ins_time = 1;
        st->ins_time_samples++;
        st->last_offset_ns = m.t_ins_minus_pps_ns;
    }

    m.protocol = (int8_t)n->protocol;
    m.protocol_version = (int8_t)n->version;
    m.counter = n->counter;
    m.heading_deg = n->heading_deg;
    m.roll_deg = n->roll_deg;
    m.pitch_deg = n->pitch_deg;
    if (n->have & ROVINS_HAVE_QUATERNION)
        for (int i = 0; i < 4; i++)
            m.q_nav_from_body[i] = n->quat[i];
    m.heading_sigma_deg = n->heading_sd_deg;
    m.roll_sigma_deg = n->roll_sd_deg;
    m.pitch_sigma_deg = n->pitch_sd_deg;
    for (int i = 0; i < 3; i++) {
        m.rate_rad_s[i] = n->rot_rate_dps[i] * DEG2RAD;
        m.accel_m_s2[i] = n->accel_m_s2[i];
        m.v_body_m_s[i] = n->v_body_m_s[i];
    }
    m.heave_surge_sway_m[0] = n->rt_surge_m;
    m.heave_surge_sway_m[1] = n->rt_sway_m;
    m.heave_surge_sway_m[2] = n->rt_heave_m;
    m.lat_deg = n->lat_deg;
    m.lon_deg = n->lon_deg;
    m.alt_m = n->alt_m;
    m.alt_ref = (int8_t)n->alt_ref;
    m.pos_sigma_m[0] = n->north_sd_m;
    m.pos_sigma_m[1] = n->east_sd_m;
    m.pos_sigma_m[2] = n->alt_sd_m;
    m.v_enu_m_s[0] = n->v_east_m_s;
    m.v_enu_m_s[1] = n->v_north_m_s;
    m.v_enu_m_s[2] = n->v_up_m_s;
    m.v_sigma_m_s[0] = n->v_east_sd_m_s;
    m.v_sigma_m_s[1] = n->v_north_sd_m_s;
    m.v_sigma_m_s[2] = n->v_up_sd_m_s;
    if (st->enu && (n->have & ROVINS_HAVE_POSITION)) {
        rovins_enu_forward(st->enu, n->lat_deg, n->lon_deg, n->alt_m, m.p_local_enu_m);
        m.has_local = isfinite(m.p_local_enu_m[0]) ? 1 : 0;
        if (!m.has_local)
            memset(m.p_local_enu_m, 0, sizeof(m.p_local_enu_m));
    }
    m.utc_date = (n->have & ROVINS_HAVE_DATE) ? n->year * 10000 + n->month * 100 + n->day : 0;
    if (!stdbin)
        m.utc_time_of_day_s = (n->have & ROVINS_HAVE_UTC) ? n->utc_time_of_day_s : -1.0;
    else
        m.utc_time_of_day_s = fl.utc_detected ? n->validity_100us * 1e-4 : -1.0;
    for (int i = 0; i < 2; i++)
        m.sensor_status[i] = (int32_t)n->sensor_status[i];
    for (int i = 0; i < 4; i++)
        m.algo_status[i] = (int32_t)n->algo_status[i];
    for (int i = 0; i < 3; i++)
        m.system_status[i] = (int32_t)n->system_status[i];
    m.user_status = (int32_t)n->user_status;
    m.navigation = fl.navigation;
    m.alignment = fl.alignment;
    m.fine_alignment = fl.fine_alignment;
    m.pps_detected = fl.pps_detected;
    m.utc_detected = fl.utc_detected;
    m.internal_time = fl.internal_time;
    m.degraded = fl.degraded;
    m.failure = fl.failure;
    m.nblocks = n->nblocks;
    m.blocks = (char **)n->blocks;
    m.nav_mask = (int32_t)n->nav_mask;
    m.ext_nav_mask = (int32_t)n->ext_nav_mask;
    m.ext_sensor_mask = (int32_t)n->ext_sensor_mask;
    m.complete = complete;
    if (n->have & ROVINS_HAVE_TEMPERATURES) {
        m.temperatures_c[0] = n->temp_fog_c;
        m.temperatures_c[1] = n->temp_acc_c;
        m.temperatures_c[2] = n->temp_board_c;
    }
    m.ht_status = (int32_t)n->ht_status;
    m.validity_100us = (n->have & ROVINS_HAVE_UTC) || stdbin ? (int64_t)n->validity_100us : -1;
    m.gnss_quality = (n->ext_sensor_have & (1u << 1)) ? (int8_t)n->ext.gnss[0].quality : -1;
    m.valid = valid_bits(n->have);
    set_missing_nan(&m);
    rigsync_ins_t_publish(rs_service_lcm(svc), rs_service_channel(svc), &m);
    rs_service_counters(svc)->samples++;
    st->last_version = n->version;
}

static void on_stdbin_frame(void *user, const rovins_nav_t *n, int status, size_t end)
{
    rovins_state_t *st = user;
    (void)end;
    /* telegrams the INS sent that never arrived whole: gaps in its counter (a big jump is a restart) */
    uint32_t gap = n->counter - st->last_counter;
    if (st->have_counter && gap > 1 && gap < 100000)
        rs_service_counters(st->svc)->dropped += gap - 1;
    st->last_counter = n->counter;
    st->have_counter = 1;
    if (st->active == MODE_AUTO) {
        st->active = MODE_STDBIN;
        rs_log_info("protocol: Std Bin V%d", n->version);
    }
    publish(st, n, status == ROVINS_STDBIN_OK, st->t_host_ns, st->t_host_ns, wire_ns(st, n->telegram_size));
}

static void on_stdbin_reject(void *user, int status, const char *why)
{
    rovins_state_t *st = user;
    if (st->active == MODE_STDBIN)
        rs_log_warn("Std Bin frame %s: %s", status == ROVINS_STDBIN_PARTIAL ? "partly decoded" : "rejected", why);
}

static void on_ascii_burst(void *user, const rovins_nav_t *n, int64_t t_first_host_ns)
{
    rovins_state_t *st = user;
    if (st->active == MODE_AUTO) {
        st->active = MODE_ASCII;
        rs_log_info("protocol: PHINS ASCII");
    }
    publish(st, n, 1, st->t_host_ns, t_first_host_ns, wire_ns(st, st->ascii.first_sentence_bytes));
}

static void on_ascii_reject(void *user, int status, const char *why)
{
    rovins_state_t *st = user;
    (void)status;
    if (st->active == MODE_ASCII)
        rs_log_warn("PHINS sentence rejected: %s", why);
}

static void count(rovins_state_t *st)
{
    rs_counters_t *c = rs_service_counters(st->svc);
    if (st->active == MODE_STDBIN) {
        c->checksum_errors += (int64_t)(st->stdbin.checksum_errors - st->last_sb_checksum);
        c->resyncs += (int64_t)(st->stdbin.resyncs - st->last_sb_resyncs);
        c->errors += (int64_t)(st->stdbin.size_errors - st->last_sb_size);
    } else if (st->active == MODE_ASCII) {
        c->checksum_errors += (int64_t)(st->ascii.checksum_errors - st->last_asc_checksum);
        c->errors += (int64_t)(st->ascii.format_errors - st->last_asc_format);
    }
    st->last_sb_checksum = st->stdbin.checksum_errors;
    st->last_sb_resyncs = st->stdbin.resyncs;
    st->last_sb_size = st->stdbin.size_errors;
    st->last_asc_checksum = st->ascii.checksum_errors;
    st->last_asc_format = st->ascii.format_errors;
}

static void rovins_input(rs_service_t *svc, void *state, const uint8_t *buf, size_t len, int64_t t_host_ns)
{
    rovins_state_t *st = state;
    st->t_host_ns = t_host_ns;
    if (st->active != MODE_ASCII)
        rovins_stdbin_parser_push(&st->stdbin, buf, len, on_stdbin_frame, on_stdbin_reject, st);
    if (st->active != MODE_STDBIN) {
        rovins_ascii_parser_push(&st->ascii, buf, len, t_host_ns, on_ascii_burst, on_ascii_reject, st);
        /* a datagram is a burst: do not wait for the next one to close it */
        if (rs_service_input_kind(svc) == RS_INPUT_UDP)
            rovins_ascii_parser_flush(&st->ascii, on_ascii_burst, st);
    }
    if (rs_service_input_kind(svc) == RS_INPUT_UDP && st->active == MODE_STDBIN)
        rovins_stdbin_parser_reset(&st->stdbin);   /* a telegram never spans datagrams */
    count(st);
}

static void rovins_reopened(rs_service_t *svc, void *state)
{
    rovins_state_t *st = state;
    (void)svc;
    rovins_stdbin_parser_reset(&st->stdbin);
    rovins_ascii_parser_reset(&st->ascii);
    st->have_counter = 0;
}

static void rovins_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    rovins_state_t *st = state;
    const char *proto = st->active == MODE_STDBIN ? "stdbin" : st->active == MODE_ASCII ? "ascii" : "protocol unknown yet";
    if (st->active == MODE_STDBIN)
        snprintf(status, len, "%s V%d, %llu frames (%llu partial, %llu answers), %lld on INS time (last offset %lld ns), skew %.2f ppm",
                 proto, st->last_version, (unsigned long long)st->stdbin.frames, (unsigned long long)st->stdbin.partial,
                 (unsigned long long)st->stdbin.answers, (long long)st->ins_time_samples, (long long)st->last_offset_ns,
                 rs_clock_skew_ppm(rs_service_clock(svc)));
    else
        snprintf(status, len, "%s, %llu bursts (%llu sentences, %llu unknown), %lld on INS time, skew %.2f ppm", proto,
                 (unsigned long long)st->ascii.bursts, (unsigned long long)st->ascii.sentences,
                 (unsigned long long)st->ascii.unknown, (long long)st->ins_time_samples,
                 rs_clock_skew_ppm(rs_service_clock(svc)));
}

const rs_driver_t rovins_driver = {
    .name = "rovins",
    .summary = "iXblue Rovins / PHINS INS, Std Bin V2-V5 or PHINS-standard ASCII, to rigsync ins_t messages.",
    .default_channel = "INS",
    .default_baud = 115200,
    .tick_ns = ROVINS_TICK_NS,
    .counter_bits = 32,
    .inputs = RS_INPUT_SERIAL | RS_INPUT_UDP | RS_INPUT_TCP,
    .options = rovins_options,
    .state_size = sizeof(rovins_state_t),
    .option = rovins_option,
    .init = rovins_init,
    .fini = rovins_fini,
    .input = rovins_input,
    .reopened = rovins_reopened,
    .health = rovins_health,
};
