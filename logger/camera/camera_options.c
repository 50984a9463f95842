/* camera_options: rigsync-camera's own options for the core's command line: defaults, table, each value checked. */
#include "camera_service.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void cam_config_defaults(cam_config_t *cfg)
{
    *cfg = (cam_config_t){.exposure_us = -1,
                          .gain_db = NAN,
                          .encoding = RIGSYNC_IMAGE_T_ENCODING_RAW,
                          .png_level = 1,
                          .bandwidth_bytes_s = 115000000,
                          .n_buffers = 16,
                          .trigger_tolerance_ns = 5000000,
                          .trigger_wait_ns = 50000000,
                          .trigger_hold_ns = 4000000000LL,
                          .ptp_mode = CAM_PTP_AUTO,
                          .ptp_timescale = CAMERA_PTP_TAI,
                          .ptp_poll_ns = 100000000,
                          .ptp_guard_ns = 100000000};
}

/* the camera's options, after the core's (--lcm, --channel, ...) in --help */
const rs_option_t cam_options[] = {
    {"camera", "ID", "Aravis device id (e.g. Aravis-Fake-RS01, an IP address); default: first found"},
    {"pixel-format", "NAME", "Mono8, Mono12, Mono12Packed, ... (default: the camera's)"},
    {"roi", "X,Y,W,H", "region of interest, pixels (default: the full sensor)"},
    {"exposure-us", "N|auto", "exposure time in us, or continuous auto exposure"},
    {"gain", "DB", "analog gain, dB"},
    {"fps", "F", "free-running frame rate, Hz"},
    {"trigger", "LINE", "hardware trigger on LINE (FrameStart, rising edge), e.g. Line1"},
    {"encoding", "raw|png",
     "raw (default, lossless) or PNG (lossless; a full Manta frame of a tag scene\n"
     "costs ~70 ms of one core at level 1 and keeps ~53 % of the bytes)"},
    {"png-level", "N", "zlib level for PNG, 0..9 (default 1)"},
    {"packet-size", "N", "GVSP packet size, bytes (default: negotiated with the camera)"},
    {"bandwidth", "B", "StreamBytesPerSecond where the camera has it (default 115000000)"},
    {"buffers", "N", "frame buffers in the pool (default 16)"},
    {"trigger-tolerance-us", "N", "max distance frame <-> TRIGGER report for matching (default 5000)"},
    {"trigger-wait-ms", "N", "how long a frame waits for its TRIGGER report while reports come (default 50)"},
    {"trigger-hold-ms", "N",
     "while the trigger match is acquiring, how long a frame without its trigger is held\n"
     "for a later frame to tie it back (default 4000; 0: never held)"},
    {"packet-socket", NULL, "use Aravis' packet-socket receiver (root; less CPU, system timestamps ms late)"},
    {"ptp", "off|auto|require",
     "IEEE 1588: auto (default) turns PTP on where the camera has it (slave) and\n"
     "times frames by the camera's PTP clock while it is a slave; require: exit when\n"
     "the camera has no PTP; off: never. Needs a master on the rig time base\n"
     "(ptp4l + phc2sys on the PPS-disciplined host clock: logger/camera/README.md)"},
    {"ptp-timescale", "tai|gps",
     "the master's timescale: tai (default, PTP's own: GPS = TAI - 19 s, from the\n"
     "GPS epoch) or gps (an ARB timescale set to GPS time)"},
    {"ptp-poll-ms", "N",
     "PTP status poll period (default 100); a frame waits for the poll after it (taken\n"
     "right away, polls 20 ms apart at least) before it takes its PTP time"},
    {NULL, NULL, NULL}};

static int parse_double(const char *opt, const char *s, double lo, double hi, double *out)
{
    char *end = NULL;
    double v = strtod(s, &end);
    if (!*s || *end || !(v >= lo && v <= hi)) {
        fprintf(stderr, "rigsync-camera: %s: '%s' is not a number in %g..%g\n", opt, s, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

/* picks value from a list of words; -1 (said) when it is none of them */
static int parse_word(const char *opt, const char *s, const char *const *words, const int *values, int n,
                      const char *expected, int *out)
{
    for (int i = 0; i < n; i++)
        if (strcmp(s, words[i]) == 0) {
            *out = values[i];
            return 0;
        }
    fprintf(stderr, "rigsync-camera: --%s: '%s' is not %s\n", opt, s, expected);
    return -1;
}

int cam_config_option(cam_config_t *cfg, const char *name, const char *value)
{
    double v;
    if (strcmp(name, "camera") == 0) {
        cfg->camera_id = value;
    } else if (strcmp(name, "pixel-format") == 0) {
        cfg->pixel_format = value;
    } else if (strcmp(name, "roi") == 0) {
        if (sscanf(value, "%d,%d,%d,%d", &cfg->roi[0], &cfg->roi[1], &cfg->roi[2], &cfg->roi[3]) != 4 ||
            cfg->roi[0] < 0 || cfg->roi[1] < 0 || cfg->roi[2] <= 0 || cfg->roi[3] <= 0) {
            fprintf(stderr, "rigsync-camera: --roi: '%s' is not X,Y,W,H (pixels, W and H > 0)\n", value);
            return -1;
        }
    } else if (strcmp(name, "exposure-us") == 0) {
        if (strcmp(value, "auto") == 0)
            cfg->exposure_auto = 1;
        else if (parse_double("--exposure-us", value, 1, 60e6, &cfg->exposure_us))
            return -1;
    } else if (strcmp(name, "gain") == 0) {
        return parse_double("--gain", value, -100, 100, &cfg->gain_db);
    } else if (strcmp(name, "fps") == 0) {
        return parse_double("--fps", value, 0.01, 10000, &cfg->fps);
    } else if (strcmp(name, "trigger") == 0) {
        cfg->trigger = value;
    } else if (strcmp(name, "encoding") == 0) {
        static const char *const w[] = {"raw", "png"};
        static const int x[] = {RIGSYNC_IMAGE_T_ENCODING_RAW, RIGSYNC_IMAGE_T_ENCODING_PNG};
        return parse_word(name, value, w, x, 2, "raw or png", &cfg->encoding);
    } else if (strcmp(name, "png-level") == 0) {
        if (parse_double("--png-level", value, 0, 9, &v))
            return -1;
        cfg->png_level = (int)v;
    } else if (strcmp(name, "packet-size") == 0) {
        if (parse_double("--packet-size", value, 576, 65500, &v))
            return -1;
        cfg->packet_size = (int)v;
    } else if (strcmp(name, "bandwidth") == 0) {
        if (parse_double("--bandwidth", value, 0, 1e10, &v))
            return -1;
        cfg->bandwidth_bytes_s = (int64_t)v;
    } else if (strcmp(name, "buffers") == 0) {
        if (parse_double("--buffers", value, 2, 1000, &v))
            return -1;
        cfg->n_buffers = (int)v;
    } else if (strcmp(name, "trigger-tolerance-us") == 0) {
        if (parse_double("--trigger-tolerance-us", value, 0, 1e6, &v))
            return -1;
        cfg->trigger_tolerance_ns = (int64_t)(v * 1000);
    } else if (strcmp(name, "trigger-wait-ms") == 0) {
        if (parse_double("--trigger-wait-ms", value, 0, 1000, &v))
            return -1;
        cfg->trigger_wait_ns = (int64_t)(v * 1e6);
    } else if (strcmp(name, "trigger-hold-ms") == 0) {
        if (parse_double("--trigger-hold-ms", value, 0, 10000, &v))
            return -1;
        cfg->trigger_hold_ns = (int64_t)(v * 1e6);
    } else if (strcmp(name, "packet-socket") == 0) {
        cfg->packet_socket = 1;
    } else if (strcmp(name, "ptp") == 0) {
        static const char *const w[] = {"off", "auto", "require"};
        static const int x[] = {CAM_PTP_OFF, CAM_PTP_AUTO, CAM_PTP_REQUIRE};
        return parse_word(name, value, w, x, 3, "off, auto or require", &cfg->ptp_mode);
    } else if (strcmp(name, "ptp-timescale") == 0) {
        static const char *const w[] = {"tai", "gps"};
        static const int x[] = {CAMERA_PTP_TAI, CAMERA_PTP_GPS};
        return parse_word(name, value, w, x, 2, "tai or gps", &cfg->ptp_timescale);
    } else if (strcmp(name, "ptp-poll-ms") == 0) {
        if (parse_double("--ptp-poll-ms", value, 10, 10000, &v))
            return -1;
        cfg->ptp_poll_ns = (int64_t)(v * 1e6);
    } else {
        fprintf(stderr, "rigsync-camera: unknown option '--%s' (see --help)\n", name);
        return -1;
    }
    return 0;
}

int cam_config_check(const cam_config_t *cfg)
{
    if (cfg->fps > 0 && cfg->trigger) {
        fprintf(stderr, "rigsync-camera: give --fps or --trigger, not both\n");
        return -1;
    }
    return 0;
}
