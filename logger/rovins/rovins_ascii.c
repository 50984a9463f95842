/* rovins_ascii: PHINS-standard ASCII sentence decoding and burst assembly. */
#include "rovins_ascii.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum {
    K_HEHDT, K_ATITUD, K_POSITI, K_SPEED, K_UTMWGS, K_HEAVE, K_TIME, K_STDHRP, K_STDPOS, K_STDSPD,
    K_ALGSTS, K_STATUS, K_HT_STS, K_DEPIN, K_COUNT
};

static const char *kind_names[K_COUNT] = {
    "HEHDT", "ATITUD", "POSITI", "SPEED_", "UTMWGS", "HEAVE_", "TIME__", "STDHRP", "STDPOS", "STDSPD",
    "ALGSTS", "STATUS", "HT_STS", "DEPIN_",
};

uint8_t rovins_ascii_checksum(const char *body, size_t len)
{
    uint8_t x = 0;
    for (size_t i = 0; i < len; i++)
        x ^= (uint8_t)body[i];
    return x;
}

#define MAX_FIELDS 16

typedef struct fields {
    char buf[ROVINS_ASCII_MAX_LINE + 1];
    char *f[MAX_FIELDS];
    int n;
} fields_t;

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

/* checks '$' ... '*hh' and splits the body at commas; returns 0 or a ROVINS_ASCII_* error */
static int split(const char *line, size_t len, fields_t *fs, char *why, size_t whylen)
{
    while (len > 0 && (line[len - 1] == '\r' || line[len - 1] == '\n'))
        len--;
    if (len < 4 || line[0] != '$') {
        snprintf(why, whylen, "sentence does not start with '$'");
        return ROVINS_ASCII_BAD_FORMAT;
    }
    if (len > ROVINS_ASCII_MAX_LINE) {
        snprintf(why, whylen, "sentence of %zu characters is too long", len);
        return ROVINS_ASCII_BAD_FORMAT;
    }
    if (len < 4 || line[len - 3] != '*') {
        snprintf(why, whylen, "no '*hh' checksum at the end");
        return ROVINS_ASCII_BAD_FORMAT;
    }
    int h = hexval(line[len - 2]), l = hexval(line[len - 1]);
    if (h < 0 || l < 0) {
        snprintf(why, whylen, "checksum '%c%c' is not hex", line[len - 2], line[len - 1]);
        return ROVINS_ASCII_BAD_FORMAT;
    }
    size_t body_len = len - 4;
    uint8_t said = (uint8_t)(h * 16 + l), sum = rovins_ascii_checksum(line + 1, body_len);
    for (size_t i = 1; i < 1 + body_len; i++) {
        unsigned char c = (unsigned char)line[i];
        if (c < 0x20 || c > 0x7e || c == '$' || c == '*') {
            snprintf(why, whylen, "byte 0x%02x at column %zu inside a sentence", c, i);
            return ROVINS_ASCII_BAD_FORMAT;
        }
    }
    if (said != sum) {
        snprintf(why, whylen, "checksum: computed 0x%02X, sentence says 0x%02X", sum, said);
        return ROVINS_ASCII_BAD_CHECKSUM;
    }
    memcpy(fs->buf, line + 1, body_len);
    fs->buf[body_len] = '\0';
    fs->n = 0;
    char *s = fs->buf;
    for (;;) {
        if (fs->n == MAX_FIELDS) {
            snprintf(why, whylen, "more than %d fields", MAX_FIELDS);
            return ROVINS_ASCII_BAD_FORMAT;
        }
        fs->f[fs->n++] = s;
        char *c = strchr(s, ',');
        if (!c)
            break;
        *c = '\0';
        s = c + 1;
    }
    return 0;
}

/* kind index of a split sentence, -1 when not one we decode */
static int kind_of(const fields_t *fs)
{
    if (strcmp(fs->f[0], "HEHDT") == 0)
        return K_HEHDT;
    if (strcmp(fs->f[0], "PIXSE") != 0 || fs->n < 2)
        return -1;
    for (int k = K_ATITUD; k < K_COUNT; k++)
        if (strcmp(fs->f[1], kind_names[k]) == 0)
            return k;
    return -1;
}

static int num(const char *s, double *out)
{
    if (!*s)
        return 0;
    char *end;
    double v = strtod(s, &end);
    if (*end || !isfinite(v))
        return -1;
    *out = v;
    return 1;
}

static int hex32(const char *s, uint32_t *out)
{
    if (!*s || strlen(s) > 8)
        return -1;
    uint32_t v = 0;
    for (; *s; s++) {
        int d = hexval(*s);
        if (d < 0)
            return -1;
        v = (v << 4) | (uint32_t)d;
    }
    *out = v;
    return 1;
}

/* hhmmss.ssssss -> seconds of the day */
static int tod(const char *s, double *out)
{
    if (strlen(s) < 6)
        return -1;
    for (int i = 0; i < 6; i++)
        if (s[i] < '0' || s[i] > '9')
            return -1;
    int hh = (s[0] - '0') * 10 + (s[1] - '0');
    int mm = (s[2] - '0') * 10 + (s[3] - '0');
    double ss;
    if (num(s + 4, &ss) != 1)
        return -1;
    if (hh > 23 || mm > 59 || ss < 0 || ss >= 61)
        return -1;
    *out = hh * 3600.0 + mm * 60.0 + ss;
    return 1;
}

/* reads nwant numbers from fields[first..]; returns 1 when all present, 0 when some empty, -1 on junk */
static int nums(const fields_t *fs, int first, int nwant, double *v, char *why, size_t whylen, const char *kind)
{
    if (fs->n < first + nwant) {
        snprintf(why, whylen, "%s: %d fields, want %d", kind, fs->n - first, nwant);
        return -1;
    }
    int all = 1;
    for (int i = 0; i < nwant; i++) {
        int r = num(fs->f[first + i], &v[i]);
        if (r < 0) {
            snprintf(why, whylen, "%s: field %d '%s' is not a number", kind, i + 1, fs->f[first + i]);
            return -1;
        }
        if (r == 0)
            all = 0;
    }
    return all;
}

static int decode_fields(const fields_t *fs, int k, rovins_nav_t *n, char *why, size_t whylen)
{
    double v[5];
    const char *name = kind_names[k];
    int r;
    switch (k) {
    case K_HEHDT:
        if ((r = nums(fs, 1, 1, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) { n->heading_deg = (float)v[0]; n->have |= ROVINS_HAVE_HEADING; }
        break;
    case K_ATITUD:
        if ((r = nums(fs, 2, 2, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) { n->roll_deg = (float)v[0]; n->pitch_deg = (float)v[1]; n->have |= ROVINS_HAVE_ROLL_PITCH; }
        break;
    case K_POSITI:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) { n->lat_deg = v[0]; n->lon_deg = v[1]; n->alt_m = (float)v[2]; n->have |= ROVINS_HAVE_POSITION; }
        break;
    case K_SPEED:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->v_east_m_s = (float)v[0]; n->v_north_m_s = (float)v[1]; n->v_up_m_s = (float)v[2];
            n->have |= ROVINS_HAVE_SPEED_GEO;
        }
        break;
    case K_UTMWGS: {
        if (fs->n < 7) {
            snprintf(why, whylen, "UTMWGS: %d fields, want 5", fs->n - 2);
            return ROVINS_ASCII_BAD_FORMAT;
        }
        const char *letter = fs->f[2];
        char *end;
        long zone = strtol(fs->f[3], &end, 10);
        if (strlen(letter) != 1 || letter[0] < 'A' || letter[0] > 'Z' || !*fs->f[3] || *end || zone < 1 || zone > 60) {
            snprintf(why, whylen, "UTMWGS: zone '%s' '%s' is not a UTM zone", letter, fs->f[3]);
            return ROVINS_ASCII_BAD_FORMAT;
        }
        if ((r = nums(fs, 4, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->utm_letter = letter[0]; n->utm_zone = (int)zone;
            n->utm_east_m = v[0]; n->utm_north_m = v[1]; n->utm_alt_m = v[2];
            n->have |= ROVINS_HAVE_UTM;
        }
        break;
    }
    case K_HEAVE:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->rt_surge_m = (float)v[0]; n->rt_sway_m = (float)v[1]; n->rt_heave_m = (float)v[2];
            n->have |= ROVINS_HAVE_RT_HEAVE;
        }
        break;
    case K_TIME: {
        double t;
        if (fs->n < 3 || tod(fs->f[2], &t) != 1) {
            snprintf(why, whylen, "TIME__: '%s' is not hhmmss.ssssss", fs->n >= 3 ? fs->f[2] : "");
            return ROVINS_ASCII_BAD_FORMAT;
        }
        n->utc_time_of_day_s = t;
        n->validity_100us = (uint32_t)llround(t * 1e4);
        n->have |= ROVINS_HAVE_UTC;
        break;
    }
    case K_STDHRP:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->heading_sd_deg = (float)v[0]; n->roll_sd_deg = (float)v[1]; n->pitch_sd_deg = (float)v[2];
            n->have |= ROVINS_HAVE_ATT_SD;
        }
        break;
    case K_STDPOS:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->north_sd_m = (float)v[0]; n->east_sd_m = (float)v[1]; n->alt_sd_m = (float)v[2];
            n->have |= ROVINS_HAVE_POS_SD;
        }
        break;
    case K_STDSPD:
        if ((r = nums(fs, 2, 3, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (r) {
            n->v_east_sd_m_s = (float)v[0]; n->v_north_sd_m_s = (float)v[1]; n->v_up_sd_m_s = (float)v[2];
            n->have |= ROVINS_HAVE_SPEED_GEO_SD;
        }
        break;
    case K_ALGSTS:
    case K_STATUS: {
        uint32_t lo, hi;
        if (fs->n < 4 || hex32(fs->f[2], &lo) != 1 || hex32(fs->f[3], &hi) != 1) {
            snprintf(why, whylen, "%s: want two 32-bit hex words", name);
            return ROVINS_ASCII_BAD_FORMAT;
        }
        if (k == K_ALGSTS) {
            n->algo_status[0] = lo; n->algo_status[1] = hi;
            n->have |= ROVINS_HAVE_ALGO_STATUS;
        } else {
            n->system_status[0] = lo; n->system_status[1] = hi;
            n->have |= ROVINS_HAVE_SYSTEM_STATUS;
        }
        break;
    }
    case K_HT_STS: {
        uint32_t w;
        if (fs->n < 3 || hex32(fs->f[2], &w) != 1) {
            snprintf(why, whylen, "HT_STS: want one 32-bit hex word");
            return ROVINS_ASCII_BAD_FORMAT;
        }
        n->ht_status = w;
        n->have |= ROVINS_HAVE_HT_STATUS;
        break;
    }
    case K_DEPIN: {
        double t;
        if ((r = nums(fs, 2, 1, v, why, whylen, name)) < 0) return ROVINS_ASCII_BAD_FORMAT;
        if (fs->n < 4 || tod(fs->f[3], &t) != 1) {
            snprintf(why, whylen, "DEPIN_: time '%s' is not hhmmss.ssssss", fs->n >= 4 ? fs->f[3] : "");
            return ROVINS_ASCII_BAD_FORMAT;
        }
        if (r) {
            n->depth_m = v[0]; n->depth_time_of_day_s = t;
            n->have |= ROVINS_HAVE_DEPTH;
        }
        break;
    }
    default:
        break;
    }
    return ROVINS_ASCII_OK;
}

static void nav_begin(rovins_nav_t *n)
{
    memset(n, 0, sizeof(*n));
    n->protocol = ROVINS_PROTO_ASCII;
    n->utc_time_of_day_s = -1.0;
    n->depth_time_of_day_s = -1.0;
}

int rovins_ascii_decode(const char *line, size_t len, rovins_nav_t *n, const char **kind, char *why, size_t whylen)
{
    char dummy[8];
    if (!why || !whylen) {
        why = dummy;
        whylen = sizeof(dummy);
    }
    why[0] = '\0';
    if (kind)
        *kind = NULL;
    fields_t fs;
    int rc = split(line, len, &fs, why, whylen);
    if (rc)
        return rc;
    int k = kind_of(&fs);
    if (k < 0) {
        snprintf(why, whylen, "sentence %s%s%s not decoded", fs.f[0], fs.n > 1 ? "," : "", fs.n > 1 ? fs.f[1] : "");
        return ROVINS_ASCII_UNKNOWN;
    }
    if (kind)
        *kind = kind_names[k];
    rc = decode_fields(&fs, k, n, why, whylen);
    if (rc == ROVINS_ASCII_OK && n->nblocks < ROVINS_MAX_BLOCKS)
        n->blocks[n->nblocks++] = kind_names[k];
    return rc;
}

void rovins_ascii_parser_init(rovins_ascii_parser_t *p)
{
    memset(p, 0, sizeof(*p));
    p->gap_ns = 0;   /* bursts are told apart by their sentences, never by the reader's timing */
    nav_begin(&p->nav);
}

void rovins_ascii_parser_reset(rovins_ascii_parser_t *p)
{
    p->len = 0;
    p->in_line = 0;
    p->seen = 0;
    nav_begin(&p->nav);
}

void rovins_ascii_parser_flush(rovins_ascii_parser_t *p, rovins_ascii_burst_cb on_burst, void *user)
{
    if (p->seen) {
        p->bursts++;
        if (on_burst)
            on_burst(user, &p->nav, p->t_first_host_ns);
    }
    p->seen = 0;
    nav_begin(&p->nav);
}

static void on_line(rovins_ascii_parser_t *p, int64_t t_host_ns, rovins_ascii_burst_cb on_burst,
                    rovins_ascii_reject_cb on_reject, void *user)
{
    fields_t fs;
    int rc = split(p->line, p->len, &fs, p->why, sizeof(p->why));
    if (rc == ROVINS_ASCII_BAD_CHECKSUM) {
        p->checksum_errors++;
        if (on_reject)
            on_reject(user, rc, p->why);
        return;
    }
    if (rc) {
        p->format_errors++;
        if (on_reject)
            on_reject(user, rc, p->why);
        return;
    }
    int k = kind_of(&fs);
    if (k < 0) {
        p->unknown++;
        return;
    }
    /* a repeated kind, or the heading that leads every burst, starts the next burst */
    if ((p->seen & (1ull << k)) || (k == K_HEHDT && p->seen))
        rovins_ascii_parser_flush(p, on_burst, user);
    /* decode into a copy so that a bad field leaves the burst as it was */
    rovins_nav_t *tmp = &p->nav;
    rovins_nav_t saved_head;
    memcpy(&saved_head, tmp, sizeof(saved_head));
    rc = decode_fields(&fs, k, tmp, p->why, sizeof(p->why));
    if (rc) {
        memcpy(tmp, &saved_head, sizeof(saved_head));
        p->format_errors++;
        if (on_reject)
            on_reject(user, rc, p->why);
        return;
    }
    if (!p->seen) {
        p->t_first_host_ns = t_host_ns;
        p->first_sentence_bytes = p->len + 2;
    }
    p->seen |= 1ull << k;
    p->sentences++;
    if (tmp->nblocks < ROVINS_MAX_BLOCKS)
        tmp->blocks[tmp->nblocks++] = kind_names[k];
}

void rovins_ascii_parser_push(rovins_ascii_parser_t *p, const uint8_t *data, size_t len, int64_t t_host_ns,
                              rovins_ascii_burst_cb on_burst, rovins_ascii_reject_cb on_reject, void *user)
{
    if (p->seen && p->gap_ns > 0 && t_host_ns - p->t_last_host_ns > p->gap_ns)
        rovins_ascii_parser_flush(p, on_burst, user);
    p->t_last_host_ns = t_host_ns;
    for (size_t i = 0; i < len; i++) {
        char c = (char)data[i];
        if (c == '$') {
            if (p->in_line && p->len > 0) {
                /* a new sentence before the end of the last: the last is cut short */
                p->format_errors++;
                if (on_reject)
                    on_reject(user, ROVINS_ASCII_BAD_FORMAT, "sentence cut short by the next '$'");
            }
            p->in_line = 1;
            p->len = 0;
            p->line[p->len++] = c;
            continue;
        }
        if (!p->in_line)
            continue;
        if (c == '\r' || c == '\n') {
            p->line[p->len] = '\0';
            on_line(p, t_host_ns, on_burst, on_reject, user);
            p->in_line = 0;
            p->len = 0;
            continue;
        }
        if (p->len >= ROVINS_ASCII_MAX_LINE) {
            p->overlong++;
            p->format_errors++;
            if (on_reject)
                on_reject(user, ROVINS_ASCII_BAD_FORMAT, "sentence longer than 200 characters");
            p->in_line = 0;
            p->len = 0;
            continue;
        }
        p->line[p->len++] = c;
    }
}
