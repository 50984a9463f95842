/* rs_service_health: the HEALTH message every service publishes at 1 Hz: the core's counters and the driver's extras. */
#include "rs_input.h"
#include "rs_log.h"
#include "rs_service_priv.h"
#include "rs_time.h"

#include "rigsync_health_t.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

void rs_service_health_extra(rs_service_t *svc, const char *name, int64_t value)
{
    if (!name || !*name)
        return;
    for (int i = 0; i < svc->nextra; i++) {
        if (strncmp(svc->extras[i].name, name, sizeof(svc->extras[i].name) - 1) == 0) {
            svc->extras[i].value = value;
            return;
        }
    }
    if (svc->nextra >= RS_MAX_EXTRA) {
        static int warned;
        if (!warned++)
            rs_log_warn("HEALTH extra '%s' left out: more than %d extras", name, RS_MAX_EXTRA);
        return;
    }
    rs_extra_t *e = &svc->extras[svc->nextra++];
    snprintf(e->name, sizeof(e->name), "%s", name);
    e->value = value;
}

void rs_service_set_device(rs_service_t *svc, const char *device)
{
    snprintf(svc->device, sizeof(svc->device), "%s", device ? device : "");
}

int rs_service_input_connected(const rs_service_t *svc)
{
    return svc->input != NULL;
}

void rs_service_publish_health(rs_service_t *svc)
{
    const rs_driver_t *d = svc->drv;
    rigsync_health_t h;
    memset(&h, 0, sizeof(h));
    int64_t now = rs_time_monotonic_ns();
    int64_t seq = svc->seq;
    rs_service_stamp_host(svc, now, now, now, &h.header);
    svc->seq = seq;          /* health does not consume the data channel's sequence */
    h.header.seq = svc->health_seq++;

    char status[256] = "";
    if (d->health)
        d->health(svc, svc->state, status, sizeof(status));
    if (svc->rate_faults || svc->rate_fault) {
        rs_service_health_extra(svc, "rate_faults", svc->rate_faults);
        rs_service_health_extra(svc, "rate_fault_now", svc->rate_fault);
        rs_service_health_extra(svc, "rate_x1000", (int64_t)llround(svc->rate_x * 1000.0));
        rs_service_health_extra(svc, "rate_ahead_us", svc->rate_ahead_ns / 1000);
    }
    if (d->tick_ns > 0) {
        /* the delivery floor taken off the stamps, its 1-sigma, and whether it was calibrated (--latency-us) */
        rs_service_health_extra(svc, "latency_ns", svc->latency_ns);
        rs_service_health_extra(svc, "latency_sigma_ns", svc->latency_sigma_ns);
        rs_service_health_extra(svc, "latency_calibrated", svc->latency_given);
        rs_service_health_extra(svc, "envelope_sigma_ns", (int64_t)llround(rs_clock_sigma_ns(svc->clock)));
    }
    int64_t rx_dropped = 0;
    for (int i = 0; i < svc->nrx; i++) {
        char name[64];
        snprintf(name, sizeof(name), "rx_%s", svc->rx[i].channel);
        rs_service_health_extra(svc, name, svc->rx[i].received);
        snprintf(name, sizeof(name), "rx_dropped_%s", svc->rx[i].channel);
        rs_service_health_extra(svc, name, svc->rx[i].dropped);
        rx_dropped += svc->rx[i].dropped;
    }
    if (svc->nrx)
        rs_service_health_extra(svc, "rx_dropped", rx_dropped);
    if (svc->malformed)
        rs_service_health_extra(svc, "malformed", svc->malformed);
    int connected = (!d->inputs || svc->input) && (!d->open || svc->dev.open);
    if (!status[0])
        snprintf(status, sizeof(status), "%s", connected ? "ok" : "device not connected");
    h.service = svc->name;
    h.channel = (char *)svc->channel;
    h.device = svc->device[0] ? svc->device : (char *)(svc->spec.path ? rs_input_describe(&svc->spec) : "");
    h.connected = connected;
    h.samples = svc->counters.samples;
    h.bytes = svc->counters.bytes;
    h.checksum_errors = svc->counters.checksum_errors;
    h.resyncs = svc->counters.resyncs;
    h.dropped = svc->counters.dropped;
    h.reconnects = svc->counters.reconnects;
    h.errors = svc->counters.errors;
    h.skipped = svc->counters.skipped;
    h.sync = (int8_t)svc->last_sync;
    if (d->timebase_source) {
        h.clock_skew_ppm = rs_timebase_rate_error_ppm(svc->timebase);
        h.clock_residual_ns = rs_timebase_last_residual_ns(svc->timebase);
    } else {
        h.clock_skew_ppm = rs_clock_skew_ppm(svc->clock);
        h.clock_residual_ns = rs_clock_residual_ns(svc->clock);
    }
    h.status = status;

    char *names[RS_MAX_EXTRA];
    int64_t values[RS_MAX_EXTRA];
    for (int i = 0; i < svc->nextra; i++) {
        names[i] = svc->extras[i].name;
        values[i] = svc->extras[i].value;
    }
    h.nextra = svc->nextra;
    h.extra_names = names;
    h.extra_values = values;
    rigsync_health_t_publish(svc->lcm, "HEALTH", &h);
    svc->nextra = 0;
}
