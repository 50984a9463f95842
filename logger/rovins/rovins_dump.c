/* rovins_dump: decodes a capture (Std Bin or PHINS ASCII) with the service's parsers and prints every field as text (golden tests). */
#include "rovins_ascii.h"
#include "rovins_stdbin.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct dump {
    FILE *out;
    int frames;
    long long base;   /* file offset of the chunk being fed */
} dump_t;

#define F "%.9g"
#define D "%.17g"

static void print_nav(FILE *o, const rovins_nav_t *n)
{
    uint64_t h = n->have;
    fprintf(o, "  blocks:");
    for (int i = 0; i < n->nblocks; i++)
        fprintf(o, " %s", n->blocks[i]);
    fprintf(o, "\n");
    if (h & ROVINS_HAVE_HEADING) fprintf(o, "  heading_deg " F "\n", n->heading_deg);
    if (h & ROVINS_HAVE_ROLL_PITCH) fprintf(o, "  roll_deg " F " pitch_deg " F "\n", n->roll_deg, n->pitch_deg);
    if (h & ROVINS_HAVE_ATT_SD)
        fprintf(o, "  sd heading_deg " F " roll_deg " F " pitch_deg " F "\n", n->heading_sd_deg, n->roll_sd_deg, n->pitch_sd_deg);
    if (h & ROVINS_HAVE_RT_HEAVE)
        fprintf(o, "  rt heave_no_lever_m " F " heave_m " F " surge_m " F " sway_m " F "\n", n->rt_heave_no_lever_m,
                n->rt_heave_m, n->rt_surge_m, n->rt_sway_m);
    if (h & ROVINS_HAVE_SMART_HEAVE)
        fprintf(o, "  smart_heave validity %u heave_m " F "\n", n->smart_heave_validity_100us, n->smart_heave_m);
    if (h & ROVINS_HAVE_HPR_RATE)
        fprintf(o, "  hpr_rate_dps " F " " F " " F "\n", n->heading_rate_dps, n->roll_rate_dps, n->pitch_rate_dps);
    if (h & ROVINS_HAVE_ROT_RATE)
        fprintf(o, "  rot_rate_dps " F " " F " " F "\n", n->rot_rate_dps[0], n->rot_rate_dps[1], n->rot_rate_dps[2]);
    if (h & ROVINS_HAVE_ACCEL)
        fprintf(o, "  accel_m_s2 " F " " F " " F "\n", n->accel_m_s2[0], n->accel_m_s2[1], n->accel_m_s2[2]);
    if (h & ROVINS_HAVE_POSITION)
        fprintf(o, "  lat_deg " D " lon_deg " D " alt_ref %u alt_m " F "\n", n->lat_deg, n->lon_deg, n->alt_ref, n->alt_m);
    if (h & ROVINS_HAVE_POS_SD)
        fprintf(o, "  pos_sd north_m " F " east_m " F " corr " F " alt_m " F "\n", n->north_sd_m, n->east_sd_m,
                n->north_east_corr, n->alt_sd_m);
    if (h & ROVINS_HAVE_SPEED_GEO)
        fprintf(o, "  v north " F " east " F " up " F "\n", n->v_north_m_s, n->v_east_m_s, n->v_up_m_s);
    if (h & ROVINS_HAVE_SPEED_GEO_SD)
        fprintf(o, "  v_sd north " F " east " F " up " F "\n", n->v_north_sd_m_s, n->v_east_sd_m_s, n->v_up_sd_m_s);
    if (h & ROVINS_HAVE_CURRENT)
        fprintf(o, "  current north " F " east " F "\n", n->current_north_m_s, n->current_east_m_s);
    if (h & ROVINS_HAVE_CURRENT_SD)
        fprintf(o, "  current_sd north " F " east " F "\n", n->current_north_sd_m_s, n->current_east_sd_m_s);
    if (h & ROVINS_HAVE_DATE) fprintf(o, "  date %u/%u/%u\n", n->day, n->month, n->year);
    if (h & ROVINS_HAVE_SENSOR_STATUS) fprintf(o, "  sensor_status %08x %08x\n", n->sensor_status[0], n->sensor_status[1]);
    if (h & ROVINS_HAVE_ALGO_STATUS)
        fprintf(o, "  algo_status %08x %08x %08x %08x\n", n->algo_status[0], n->algo_status[1], n->algo_status[2], n->algo_status[3]);
    if (h & ROVINS_HAVE_SYSTEM_STATUS)
        fprintf(o, "  system_status %08x %08x %08x\n", n->system_status[0], n->system_status[1], n->system_status[2]);
    if (h & ROVINS_HAVE_USER_STATUS) fprintf(o, "  user_status %08x\n", n->user_status);
    if (h & ROVINS_HAVE_AHRS_STATUS)
        fprintf(o, "  ahrs algo %08x system %08x %08x %08x user %08x\n", n->ahrs_algo_status, n->ahrs_system_status[0],
                n->ahrs_system_status[1], n->ahrs_system_status[2], n->ahrs_user_status);
    if (h & ROVINS_HAVE_HSS_SPEED)
        fprintf(o, "  hss_speed heave " F " surge " F " sway " F "\n", n->heave_speed_m_s, n->surge_speed_m_s, n->sway_speed_m_s);
    if (h & ROVINS_HAVE_SPEED_BODY)
        fprintf(o, "  v_body " F " " F " " F "\n", n->v_body_m_s[0], n->v_body_m_s[1], n->v_body_m_s[2]);
    if (h & ROVINS_HAVE_ACCEL_GEO)
        fprintf(o, "  accel_geo north " F " east " F " up " F "\n", n->accel_north_m_s2, n->accel_east_m_s2, n->accel_up_m_s2);
    if (h & ROVINS_HAVE_COG_SOG) fprintf(o, "  cog_deg " F " sog_m_s " F "\n", n->cog_deg, n->sog_m_s);
    if (h & ROVINS_HAVE_TEMPERATURES)
        fprintf(o, "  temp_c fog " F " acc " F " board " F "\n", n->temp_fog_c, n->temp_acc_c, n->temp_board_c);
    if (h & ROVINS_HAVE_QUATERNION)
        fprintf(o, "  quat " F " " F " " F " " F "\n", n->quat[0], n->quat[1], n->quat[2], n->quat[3]);
    if (h & ROVINS_HAVE_QUAT_SD) fprintf(o, "  quat_sd " F " " F " " F "\n", n->quat_sd[0], n->quat_sd[1], n->quat_sd[2]);
    if (h & ROVINS_HAVE_RAW_ACCEL)
        fprintf(o, "  raw_accel " F " " F " " F "\n", n->raw_accel_m_s2[0], n->raw_accel_m_s2[1], n->raw_accel_m_s2[2]);
    if (h & ROVINS_HAVE_ACCEL_SD)
        fprintf(o, "  accel_sd " F " " F " " F "\n", n->accel_sd_m_s2[0], n->accel_sd_m_s2[1], n->accel_sd_m_s2[2]);
    if (h & ROVINS_HAVE_ROT_RATE_SD)
        fprintf(o, "  rot_rate_sd " F " " F " " F "\n", n->rot_rate_sd_dps[0], n->rot_rate_sd_dps[1], n->rot_rate_sd_dps[2]);
    if (h & ROVINS_HAVE_ROT_ACCEL)
        fprintf(o, "  rot_accel " F " " F " " F "\n", n->rot_accel_dps2[0], n->rot_accel_dps2[1], n->rot_accel_dps2[2]);
    if (h & ROVINS_HAVE_ROT_ACCEL_SD)
        fprintf(o, "  rot_accel_sd " F " " F " " F "\n", n->rot_accel_sd_dps2[0], n->rot_accel_sd_dps2[1], n->rot_accel_sd_dps2[2]);
    if (h & ROVINS_HAVE_RAW_ROT_RATE)
        fprintf(o, "  raw_rot_rate " F " " F " " F "\n", n->raw_rot_rate_dps[0], n->raw_rot_rate_dps[1], n->raw_rot_rate_dps[2]);
    if (h & ROVINS_HAVE_VEHICLE_ATT)
        fprintf(o, "  vehicle heading " F " roll " F " pitch " F "\n", n->veh_heading_deg, n->veh_roll_deg, n->veh_pitch_deg);
    if (h & ROVINS_HAVE_VEHICLE_ATT_SD)
        fprintf(o, "  vehicle_sd heading " F " roll " F " pitch " F "\n", n->veh_heading_sd_deg, n->veh_roll_sd_deg, n->veh_pitch_sd_deg);
    if (h & ROVINS_HAVE_VEHICLE_POS)
        fprintf(o, "  vehicle lat " D " lon " D " alt_ref %u alt " F "\n", n->veh_lat_deg, n->veh_lon_deg, n->veh_alt_ref, n->veh_alt_m);
    if (h & ROVINS_HAVE_VEHICLE_POS_SD)
        fprintf(o, "  vehicle_pos_sd " F " " F " " F " " F "\n", n->veh_north_sd_m, n->veh_east_sd_m, n->veh_north_east_corr, n->veh_alt_sd_m);
    const rovins_ext_t *e = &n->ext;
    uint32_t x = n->ext_sensor_have;
    if (x & (1u << 0)) fprintf(o, "  utc validity %u source %u\n", e->utc.validity_100us, e->utc.source);
    for (int i = 0; i < 3; i++)
        if (x & (1u << (1 + i))) {
            const rovins_gnss_t *g = &e->gnss[i];
            fprintf(o, "  gnss%d validity %u id %u quality %u lat " D " lon " D " alt " F " sd " F " " F " " F " cov " F " geoid " F "\n",
                    i + 1, g->validity_100us, g->id, g->quality, g->lat_deg, g->lon_deg, g->alt_m, g->lat_sd_m, g->lon_sd_m,
                    g->alt_sd_m, g->lat_lon_cov_m2, g->geoid_sep_m);
        }
    for (int i = 0; i < 2; i++)
        if (x & (1u << (4 + i)))
            fprintf(o, "  emlog%d validity %u id %u speed " F " sd " F "\n", i + 1, e->emlog[i].validity_100us, e->emlog[i].id,
                    e->emlog[i].speed_m_s, e->emlog[i].sd_m_s);
    for (int i = 0; i < 3; i++)
        if (x & (1u << (6 + i))) {
            const rovins_usbl_t *u = &e->usbl[i];
            fprintf(o, "  usbl%d validity %u id %u beacon '%s' lat " D " lon " D " alt " F " sd " F " " F " cov " F " alt_sd " F "\n",
                    i + 1, u->validity_100us, u->id, u->beacon, u->lat_deg, u->lon_deg, u->alt_m, u->north_sd_m, u->east_sd_m,
                    u->lat_lon_cov_m2, u->alt_sd_m);
        }
    if (x & (1u << 9)) fprintf(o, "  depth validity %u depth " F " sd " F "\n", e->depth.validity_100us, e->depth.depth_m, e->depth.sd_m);
    for (int i = 0; i < 2; i++) {
        static const int gbit[2] = {10, 21}, wbit[2] = {11, 22};
        if (x & (1u << gbit[i])) {
            const rovins_dvl_t *d = &e->dvl_ground[i];
            fprintf(o, "  dvl_ground%d validity %u id %u v " F " " F " " F " sos " F " altitude " F " sd " F " " F " " F "\n", i + 1,
                    d->validity_100us, d->id, d->v_m_s[0], d->v_m_s[1], d->v_m_s[2], d->sound_speed_m_s, d->altitude_m,
                    d->sd_m_s[0], d->sd_m_s[1], d->sd_m_s[2]);
        }
        if (x & (1u << wbit[i])) {
            const rovins_dvl_t *d = &e->dvl_water[i];
            fprintf(o, "  dvl_water%d validity %u id %u v " F " " F " " F " sos " F " sd " F " " F " " F "\n", i + 1,
                    d->validity_100us, d->id, d->v_m_s[0], d->v_m_s[1], d->v_m_s[2], d->sound_speed_m_s,
                    d->sd_m_s[0], d->sd_m_s[1], d->sd_m_s[2]);
        }
    }
    if (x & (1u << 12)) fprintf(o, "  sound_velocity validity %u speed " F "\n", e->sound_velocity.validity_100us, e->sound_velocity.speed_m_s);
    if (x & (1u << 13)) fprintf(o, "  dmi validity %u pulses %d\n", e->dmi.validity_100us, e->dmi.pulses);
    for (int i = 0; i < 4; i++)
        if (x & (1u << (14 + i))) {
            const rovins_lbl_t *l = &e->lbl[i];
            fprintf(o, "  lbl%d validity %u rfu %u beacon '%s' lat " D " lon " D " alt " F " range " F " sd " F "\n", i + 1,
                    l->validity_100us, l->rfu, l->beacon, l->lat_deg, l->lon_deg, l->alt_m, l->range_m, l->range_sd_m);
        }
    for (int i = 0; i < 3; i++)
        if (x & (1u << (18 + i)))
            fprintf(o, "  event_%c validity %u id %u count %u\n", 'a' + i, e->event[i].validity_100us, e->event[i].id, e->event[i].count);
    if (x & (1u << 24))
        fprintf(o, "  turret validity %u heading " F " roll " F " elevation " F "\n", e->turret.validity_100us,
                e->turret.heading_deg, e->turret.roll_deg, e->turret.elevation_deg);
    for (int i = 0; i < 2; i++)
        if (x & (1u << (25 + i)))
            fprintf(o, "  vtg%d validity %u id %u true " F " magnetic " F " sog " F "\n", i + 1, e->vtg[i].validity_100us,
                    e->vtg[i].id, e->vtg[i].true_course_deg, e->vtg[i].magnetic_course_deg, e->vtg[i].sog_m_s);
    if (x & (1u << 27))
        fprintf(o, "  logbook validity %u id %u text '%s'\n", e->logbook.validity_100us, e->logbook.id, e->logbook.text);
    if (h & ROVINS_HAVE_UTC && n->protocol == ROVINS_PROTO_ASCII)
        fprintf(o, "  time_of_day_s %.6f\n", n->utc_time_of_day_s);
    if (h & ROVINS_HAVE_UTM)
        fprintf(o, "  utm %c %d east " D " north " D " alt " D "\n", n->utm_letter, n->utm_zone, n->utm_east_m, n->utm_north_m, n->utm_alt_m);
    if (h & ROVINS_HAVE_HT_STATUS) fprintf(o, "  ht_status %08x\n", n->ht_status);
    if ((h & ROVINS_HAVE_DEPTH) && n->protocol == ROVINS_PROTO_ASCII)
        fprintf(o, "  depth_m " D " at %.6f\n", n->depth_m, n->depth_time_of_day_s);
    rovins_flags_t fl;
    rovins_nav_flags(n, &fl);
    fprintf(o, "  flags navigation %d alignment %d fine_alignment %d pps %d utc %d internal_time %d degraded %d failure %d\n",
            fl.navigation, fl.alignment, fl.fine_alignment, fl.pps_detected, fl.utc_detected, fl.internal_time,
            fl.degraded, fl.failure);
}

static void on_stdbin(void *user, const rovins_nav_t *n, int status, size_t end)
{
    dump_t *d = user;
    d->frames++;
    fprintf(d->out, "frame %d end %lld %s V%d size %u nav %08x ext_nav %08x ext_sensor %08x nav_data %u validity %u counter %u\n",
            d->frames, d->base + (long long)end, status == ROVINS_STDBIN_OK ? "ok" : "partial", n->version, n->telegram_size,
            n->nav_mask, n->ext_nav_mask, n->ext_sensor_mask, n->nav_data_size, n->validity_100us, n->counter);
    print_nav(d->out, n);
}

static void on_reject(void *user, int status, const char *why)
{
    dump_t *d = user;
    fprintf(d->out, "reject %d: %s\n", status, why);
}

static void on_burst(void *user, const rovins_nav_t *n, int64_t t)
{
    dump_t *d = user;
    (void)t;
    d->frames++;
    fprintf(d->out, "burst %d sentences %d\n", d->frames, n->nblocks);
    print_nav(d->out, n);
}

int main(int argc, char **argv)
{
    const char *proto = "stdbin", *path = NULL;
    size_t chunk = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--protocol") == 0 && i + 1 < argc)
            proto = argv[++i];
        else if (strcmp(argv[i], "--chunk") == 0 && i + 1 < argc)
            chunk = (size_t)strtoul(argv[++i], NULL, 10);
        else if (argv[i][0] != '-' && !path)
            path = argv[i];
        else {
            fprintf(stderr, "usage: rovins_dump [--protocol stdbin|ascii] [--chunk N] FILE\n");
            return 2;
        }
    }
    if (!path || (strcmp(proto, "stdbin") != 0 && strcmp(proto, "ascii") != 0)) {
        fprintf(stderr, "usage: rovins_dump [--protocol stdbin|ascii] [--chunk N] FILE\n");
        return 2;
    }
    FILE *f = fopen(path, "rb");
    if (!f) {
        perror(path);
        return 1;
    }
    static uint8_t data[1 << 22];
    size_t n = fread(data, 1, sizeof(data), f);
    fclose(f);
    if (!chunk || chunk > n)
        chunk = n ? n : 1;
    dump_t d = {stdout, 0, 0};
    if (strcmp(proto, "stdbin") == 0) {
        static rovins_stdbin_parser_t p;
        rovins_stdbin_parser_init(&p);
        for (size_t off = 0; off < n; off += chunk) {
            d.base = (long long)off;
            size_t m = n - off < chunk ? n - off : chunk;
            rovins_stdbin_parser_push(&p, data + off, m, on_stdbin, on_reject, &d);
        }
        printf("end frames %llu partial %llu answers %llu checksum_errors %llu size_errors %llu resyncs %llu discarded %llu\n",
               (unsigned long long)p.frames, (unsigned long long)p.partial, (unsigned long long)p.answers,
               (unsigned long long)p.checksum_errors, (unsigned long long)p.size_errors, (unsigned long long)p.resyncs,
               (unsigned long long)p.bytes_discarded);
    } else {
        static rovins_ascii_parser_t p;
        rovins_ascii_parser_init(&p);
        p.gap_ns = 0;
        for (size_t off = 0; off < n; off += chunk) {
            size_t m = n - off < chunk ? n - off : chunk;
            rovins_ascii_parser_push(&p, data + off, m, 0, on_burst, on_reject, &d);
        }
        rovins_ascii_parser_flush(&p, on_burst, &d);
        printf("end bursts %llu sentences %llu unknown %llu checksum_errors %llu format_errors %llu\n",
               (unsigned long long)p.bursts, (unsigned long long)p.sentences, (unsigned long long)p.unknown,
               (unsigned long long)p.checksum_errors, (unsigned long long)p.format_errors);
    }
    return 0;
}
