/* pps_leap: the leap-seconds.list table and GPS - UTC at a UTC second. */
#include "pps_leap.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int pps_leap_parse(pps_leap_t *l, const char *text, const char *name, char *err, size_t errlen)
{
    memset(l, 0, sizeof(*l));
    int lineno = 0;
    const char *p = text;
    while (*p) {
        const char *eol = strchr(p, '\n');
        size_t len = eol ? (size_t)(eol - p) : strlen(p);
        char line[256];
        lineno++;
        if (len >= sizeof(line)) {
            snprintf(err, errlen, "%s:%d: line too long for a leap-second list", name, lineno);
            return -1;
        }
        memcpy(line, p, len);
        line[len] = 0;
        p += len + (eol ? 1 : 0);
        char *s = line;
        while (*s == ' ' || *s == '\t' || *s == '\r')
            s++;
        if (!*s)
            continue;
        if (s[0] == '#') {
            if (s[1] == '@') {
                char *end;
                long long v = strtoll(s + 2, &end, 10);
                if (end != s + 2 && v > PPS_NTP_MINUS_UNIX_S)
                    l->expires_utc_s = v - PPS_NTP_MINUS_UNIX_S;
            }
            continue;
        }
        char *end1, *end2;
        errno = 0;
        long long ntp = strtoll(s, &end1, 10);
        long tai = strtol(end1, &end2, 10);
        while (*end2 == ' ' || *end2 == '\t' || *end2 == '\r')
            end2++;
        if (errno || end1 == s || end2 == end1 || (*end2 && *end2 != '#') || ntp <= PPS_NTP_MINUS_UNIX_S ||
            tai < 10 || tai > 100) {
            snprintf(err, errlen, "%s:%d: not \"NTP-SECONDS TAI-UTC\": '%s'", name, lineno, s);
            return -1;
        }
        int64_t from = ntp - PPS_NTP_MINUS_UNIX_S;
        if (l->n && from <= l->from_utc_s[l->n - 1]) {
            snprintf(err, errlen, "%s:%d: entries out of order", name, lineno);
            return -1;
        }
        if (l->n == PPS_LEAP_MAX) {
            snprintf(err, errlen, "%s:%d: more than %d entries", name, lineno, PPS_LEAP_MAX);
            return -1;
        }
        l->from_utc_s[l->n] = from;
        l->tai_utc_s[l->n] = (int)tai;
        l->n++;
    }
    if (!l->n) {
        snprintf(err, errlen, "%s: no leap-second entries (\"NTP-SECONDS TAI-UTC\" lines)", name);
        return -1;
    }
    return 0;
}

int pps_leap_load(pps_leap_t *l, const char *path, char *err, size_t errlen)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, errlen, "cannot read the leap-second file %s: %s", path, strerror(errno));
        return -1;
    }
    char *buf = malloc(65536);
    size_t n = buf ? fread(buf, 1, 65535, f) : 0;
    int bad = ferror(f) || !buf;
    fclose(f);
    if (bad) {
        snprintf(err, errlen, "cannot read the leap-second file %s", path);
        free(buf);
        return -1;
    }
    buf[n] = 0;
    int r = pps_leap_parse(l, buf, path, err, errlen);
    free(buf);
    return r;
}

int pps_leap_gps_utc(const pps_leap_t *l, int64_t utc_s)
{
    int v = -1;
    for (int i = 0; i < l->n && l->from_utc_s[i] <= utc_s; i++)
        v = l->tai_utc_s[i] - PPS_TAI_MINUS_GPS_S;
    return v;
}
