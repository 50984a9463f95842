/* dmu11_driver: rigsync-dmu11, DMU-11 frames from a serial port to imu_t on IMU. */
#include "dmu11_parser.h"
#include "rs_serial.h"
#include "rs_service.h"

#include "rigsync_imu_t.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define DMU11_G_M_S2 9.80665
#define DEG2RAD (M_PI / 180.0)

typedef struct dmu11_state {
    dmu11_parser_t parser;
    rs_service_t *svc;
    int64_t t_host_ns;
    int64_t wire_ns;
    uint64_t last_checksum_errors, last_resyncs;
    /* the samples of one read, stamped together (rs_service_stamp_read) */
    dmu11_sample_t pending[RS_STAMP_READ_MAX];
    uint64_t counters[RS_STAMP_READ_MAX];
    rigsync_header_t hdrs[RS_STAMP_READ_MAX];
    int64_t steps[RS_STAMP_READ_MAX];
    size_t npending;
} dmu11_state_t;

static void publish(dmu11_state_t *st, const dmu11_sample_t *s, const rigsync_header_t *hdr, int64_t step)
{
    rs_service_t *svc = st->svc;
    rigsync_imu_t m;
    memset(&m, 0, sizeof(m));
    m.header = *hdr;
    if (step > 1)
        rs_service_counters(svc)->dropped += step - 1;
    for (int i = 0; i < 3; i++) {
        m.gyro_rad_s[i] = s->rate_dps[i] * DEG2RAD;
        m.accel_m_s2[i] = s->accel_g[i] * DMU11_G_M_S2;
        m.dtheta_rad[i] = s->dtheta_deg[i] * DEG2RAD;
        m.dvel_m_s[i] = s->dvel_m_s[i];
    }
    m.temperature_c = s->temperature_c;
    m.aux_voltage_v = s->aux_voltage_v;
    m.counter = s->counter;
    m.startup_flags = s->startup_flags;
    m.operation_flags = s->operation_flags;
    m.bit_flags = s->bit_flags;
    rigsync_imu_t_publish(rs_service_lcm(svc), rs_service_channel(svc), &m);
    rs_service_counters(svc)->samples++;
}

/* stamps the samples of the read together, then publishes them in order */
static void flush(dmu11_state_t *st)
{
    size_t n = st->npending;
    if (!n)
        return;
    rs_service_stamp_read(st->svc, n, st->counters, st->t_host_ns, st->wire_ns, st->hdrs, st->steps);
    for (size_t i = 0; i < n; i++)
        publish(st, &st->pending[i], &st->hdrs[i], st->steps[i]);
    st->npending = 0;
}

static void on_sample(void *user, const dmu11_sample_t *s, size_t end_offset)
{
    dmu11_state_t *st = user;
    (void)end_offset;
    if (st->npending == RS_STAMP_READ_MAX)
        flush(st);
    st->pending[st->npending] = *s;
    st->counters[st->npending] = s->counter;
    st->npending++;
}

static int dmu11_init(rs_service_t *svc, void *state)
{
    dmu11_state_t *st = state;
    dmu11_parser_init(&st->parser);
    st->svc = svc;
    st->wire_ns = rs_serial_wire_ns(DMU11_FRAME_BYTES, rs_service_baud(svc));
    return 0;
}

static void dmu11_input(rs_service_t *svc, void *state, const uint8_t *buf, size_t len, int64_t t_host_ns)
{
    dmu11_state_t *st = state;
    st->t_host_ns = t_host_ns;
    dmu11_parser_push(&st->parser, buf, len, on_sample, st);
    flush(st);
    rs_counters_t *c = rs_service_counters(svc);
    c->checksum_errors += (int64_t)(st->parser.checksum_errors - st->last_checksum_errors);
    c->resyncs += (int64_t)(st->parser.resyncs - st->last_resyncs);
    st->last_checksum_errors = st->parser.checksum_errors;
    st->last_resyncs = st->parser.resyncs;
}

static void dmu11_reopened(rs_service_t *svc, void *state)
{
    dmu11_state_t *st = state;
    /* a partial frame from before the unplug must not join bytes from after it */
    st->parser.len = 0;
    st->parser.synced = 0;
}

static void dmu11_health(rs_service_t *svc, void *state, char *status, size_t len)
{
    dmu11_state_t *st = state;
    snprintf(status, len, "%llu frames, skew %.2f ppm", (unsigned long long)st->parser.frames,
             rs_clock_skew_ppm(rs_service_clock(svc)));
}

const rs_driver_t dmu11_driver = {
    .name = "dmu11",
    .summary = "Silicon Sensing DMU-11 IMU (68-byte frames, 200 Hz) to rigsync imu_t messages.",
    .default_channel = "IMU",
    .default_baud = 460800,
    .tick_ns = 5000000,       /* the message counter runs at the 200 Hz output rate */
    .counter_bits = 16,
    .fixed_rate = 1,          /* one count per message: a faster count is a fault, not a skew */
    .inputs = RS_INPUT_SERIAL,
    .state_size = sizeof(dmu11_state_t),
    .init = dmu11_init,
    .input = dmu11_input,
    .reopened = dmu11_reopened,
    .health = dmu11_health,
};
