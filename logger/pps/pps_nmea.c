/* pps_nmea: ZDA/RMC time sentences from bytes: framing, checksum, field checks, UTC seconds. */
#include "pps_nmea.h"

#include <string.h>

int64_t pps_days_from_civil(int year, int month, int day)
{
    /* the era/day-of-era method: exact for any Gregorian date */
    int64_t y = (int64_t)year - (month <= 2);
    int64_t era = (y >= 0 ? y : y - 399) / 400;
    int64_t yoe = y - era * 400;
    int64_t mp = (month + 9) % 12;
    int64_t doy = (153 * mp + 2) / 5 + day - 1;
    int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    return era * 146097 + doe - 719468;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    if (c >= 'a' && c <= 'f')
        return c - 'a' + 10;
    return -1;
}

/* digits of s[0..n) as a number, -1 when not all digits */
static int digits(const char *s, size_t n)
{
    int v = 0;
    for (size_t i = 0; i < n; i++) {
        if (s[i] < '0' || s[i] > '9')
            return -1;
        v = v * 10 + (s[i] - '0');
    }
    return v;
}

/* splits the body (after the address) at commas; returns the field count */
static int split(const char *s, size_t len, const char **f, size_t *fl, int max)
{
    int n = 0;
    size_t start = 0;
    for (size_t i = 0; i <= len && n < max; i++) {
        if (i == len || s[i] == ',') {
            f[n] = s + start;
            fl[n] = i - start;
            n++;
            start = i + 1;
        }
    }
    return n;
}

/* hhmmss[.sss...] -> seconds of day and fraction; 0 when malformed */
static int parse_hms(const char *s, size_t n, int *sod, int32_t *frac_ns, int *leap)
{
    if (n < 6)
        return 0;
    int hh = digits(s, 2), mm = digits(s + 2, 2), ss = digits(s + 4, 2);
    if (hh < 0 || mm < 0 || ss < 0 || hh > 23 || mm > 59 || ss > 60)
        return 0;
    int32_t frac = 0;
    if (n > 6) {
        if (s[6] != '.' || n > 16)
            return 0;
        int32_t scale = 100000000;
        for (size_t i = 7; i < n; i++) {
            if (s[i] < '0' || s[i] > '9')
                return 0;
            frac += (s[i] - '0') * scale;
            scale /= 10;
        }
    }
    *sod = hh * 3600 + mm * 60 + ss;
    if (leap)
        *leap = ss == 60;
    *frac_ns = frac;
    return 1;
}

/* u-blox PUBX,04 fields after "$PUBX,04,": time, ddmmyy, utcTow, utcWk, leapSec[D], clkBias, clkDrift, tpGran */
static int parse_pubx04(const char *body, size_t len, pps_nmea_time_t *out)
{
    const char *f[12];
    size_t fl[12];
    int nf = split(body, len, f, fl, 12);
    pps_nmea_time_t t;
    memset(&t, 0, sizeof(t));
    memcpy(t.talker, "PU", 2);
    memcpy(t.kind, "P04", 3);
    int sod;
    if (nf < 5 || !parse_hms(f[0], fl[0], &sod, &t.frac_ns, &t.leap_second) || fl[1] != 6)
        return -2;
    int day = digits(f[1], 2), month = digits(f[1] + 2, 2), year = digits(f[1] + 4, 2);
    if (day < 1 || day > 31 || month < 1 || month > 12 || year < 0)
        return -2;
    size_t nl = fl[4];
    int dflt = nl > 0 && f[4][nl - 1] == 'D';
    if (dflt)
        nl--;
    int leap = nl >= 1 && nl <= 3 ? digits(f[4], nl) : -1;
    if (leap < 0)
        return -2;
    t.gps_utc_s = leap;
    t.gps_utc_known = !dflt;
    t.valid = 1;
    t.utc_s = pps_days_from_civil(2000 + year, month, day) * 86400 + sod;
    *out = t;
    return 1;
}

int pps_nmea_parse(const char *s, size_t len, pps_nmea_time_t *out)
{
    if (len < 9 || s[0] != '$')
        return -2;
    /* checksum: XOR of everything between '$' and '*', two hex digits after '*' */
    size_t star = len;
    for (size_t i = 1; i < len; i++)
        if (s[i] == '*') {
            star = i;
            break;
        }
    if (star == len || star + 3 != len)
        return -1;
    int h1 = hexval(s[star + 1]), h2 = hexval(s[star + 2]);
    if (h1 < 0 || h2 < 0)
        return -1;
    uint8_t x = 0;
    for (size_t i = 1; i < star; i++)
        x ^= (uint8_t)s[i];
    if (x != (uint8_t)(h1 * 16 + h2))
        return -1;
    if (star >= 9 && memcmp(s, "$PUBX,04,", 9) == 0)
        return parse_pubx04(s + 9, star - 9, out);
    /* address: two-letter talker and a three-letter type ("P..." proprietary ones are other sentences) */
    if (star < 7 || s[6] != ',')
        return s[1] == 'P' ? 0 : -2;
    for (int i = 1; i < 6; i++)
        if (!((s[i] >= 'A' && s[i] <= 'Z') || (s[i] >= '0' && s[i] <= '9')))
            return -2;
    int is_zda = memcmp(s + 3, "ZDA", 3) == 0, is_rmc = memcmp(s + 3, "RMC", 3) == 0;
    if (!is_zda && !is_rmc)
        return 0;
    const char *f[20];
    size_t fl[20];
    int nf = split(s + 7, star - 7, f, fl, 20);
    pps_nmea_time_t t;
    memset(&t, 0, sizeof(t));
    t.talker[0] = s[1];
    t.talker[1] = s[2];
    memcpy(t.kind, s + 3, 3);
    int sod, year, month, day;
    if (is_zda) {
        /* time, day, month, year, local zone hours, minutes */
        if (nf < 4 || !parse_hms(f[0], fl[0], &sod, &t.frac_ns, &t.leap_second) || fl[1] != 2 || fl[2] != 2 ||
            fl[3] != 4)
            return -2;
        day = digits(f[1], 2);
        month = digits(f[2], 2);
        year = digits(f[3], 4);
        t.valid = 1;
    } else {
        /* time, status, lat, N/S, lon, E/W, speed, course, ddmmyy, ... */
        if (nf < 9 || !parse_hms(f[0], fl[0], &sod, &t.frac_ns, &t.leap_second) || fl[1] != 1 || fl[8] != 6)
            return -2;
        if (f[1][0] != 'A' && f[1][0] != 'V')
            return -2;
        t.valid = f[1][0] == 'A';
        day = digits(f[8], 2);
        month = digits(f[8] + 2, 2);
        year = digits(f[8] + 4, 2);
        if (year >= 0)
            year += year < 80 ? 2000 : 1900;
    }
    if (day < 1 || day > 31 || month < 1 || month > 12 || year < 1980 || year > 2200)
        return -2;
    t.utc_s = pps_days_from_civil(year, month, day) * 86400 + sod;
    *out = t;
    return 1;
}

void pps_nmea_init(pps_nmea_t *p)
{
    memset(p, 0, sizeof(*p));
}

void pps_nmea_push(pps_nmea_t *p, const uint8_t *buf, size_t len, pps_nmea_cb cb, void *user)
{
    for (size_t i = 0; i < len; i++) {
        uint8_t c = buf[i];
        if (c == '$') {
            if (p->in_sentence && p->len > 1)
                p->malformed++; /* a sentence cut short by the next one */
            p->in_sentence = 1;
            p->buf[0] = '$';
            p->len = 1;
            continue;
        }
        if (!p->in_sentence)
            continue;
        if (c == '\r' || c == '\n') {
            pps_nmea_time_t t;
            p->buf[p->len] = 0;
            int r = pps_nmea_parse(p->buf, p->len, &t);
            if (r == -1)
                p->checksum_errors++;
            else if (r == -2)
                p->malformed++;
            else {
                p->sentences++;
                if (r == 1) {
                    p->times++;
                    if (cb)
                        cb(user, &t);
                }
            }
            p->in_sentence = 0;
            p->len = 0;
            continue;
        }
        if (c < 0x20 || c > 0x7e || p->len >= PPS_NMEA_MAX_LEN) {
            p->malformed++;
            p->in_sentence = 0;
            p->len = 0;
            continue;
        }
        p->buf[p->len++] = (char)c;
    }
}
