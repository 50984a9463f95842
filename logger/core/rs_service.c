/* rs_service: the service's life (start-up, reconnects with back-off, the loop, shutdown) and stamping. */
#include "rs_app.h"
#include "rs_input.h"
#include "rs_lcm_guard.h"
#include "rs_log.h"
#include "rs_serial.h"
#include "rs_service_priv.h"
#include "rs_time.h"

#include "rigsync_pps_t.h"

#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

lcm_t *rs_service_lcm(rs_service_t *svc) { return svc->lcm; }
const char *rs_service_channel(const rs_service_t *svc) { return svc->channel; }
int rs_service_baud(const rs_service_t *svc) { return svc->spec.baud; }
int rs_service_input_kind(const rs_service_t *svc) { return svc->spec.kind; }
rs_counters_t *rs_service_counters(rs_service_t *svc) { return &svc->counters; }
rs_clock_t *rs_service_clock(rs_service_t *svc) { return svc->clock; }
rs_timebase_t *rs_service_timebase(rs_service_t *svc) { return svc->timebase; }

int64_t rs_service_next_seq(rs_service_t *svc)
{
    return svc->seq++;
}

static void fill_time(rs_service_t *svc, int64_t t_sample_host_ns, rigsync_header_t *hdr)
{
    int64_t t_ns;
    double sigma = 0.0;
    int sync = rs_timebase_map(svc->timebase, t_sample_host_ns, &t_ns, &sigma);
    hdr->t_ns = t_ns;
    hdr->sync = (int8_t)sync;
    hdr->t_sigma_ns = (float)sigma;
    if (sync != svc->last_sync) {
        static const char *names[] = {"FREE", "LOCKED", "HOLDOVER"};
        rs_log_info("time base now %s", names[sync < 0 || sync > 2 ? 0 : sync]);
        svc->last_sync = sync;
    }
}

static void rate_restart(rs_service_t *svc)
{
    svc->rate_n = 0;
    svc->rate_head = 0;
}

/*
 * Checks the device's counter against host time; returns 1 while the device counts at a rate it cannot have
 * (then its time must not reach the clock model). When the fault ends the clock is re-learnt from scratch.
 */
static int rate_check(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns)
{
    int64_t tick = svc->drv->tick_ns;
    if (svc->rate_n == 0 || t_host_ns - svc->rate_host_ns[(svc->rate_head + svc->rate_n - 1) % RS_RATE_ANCHORS] >=
                                RS_RATE_ANCHOR_NS) {
        if (svc->rate_n == RS_RATE_ANCHORS) {
            svc->rate_head = (svc->rate_head + 1) % RS_RATE_ANCHORS;
            svc->rate_n--;
        }
        int i = (svc->rate_head + svc->rate_n) % RS_RATE_ANCHORS;
        svc->rate_host_ns[i] = t_host_ns;
        svc->rate_dev[i] = t_dev;
        svc->rate_n++;
    }
    int64_t offset = t_host_ns - t_dev * tick;
    int64_t ref_min = INT64_MAX;
    int nref = 0, span = -1;
    for (int k = 0; k < svc->rate_n; k++) {
        int i = (svc->rate_head + k) % RS_RATE_ANCHORS;
        int64_t age = t_host_ns - svc->rate_host_ns[i];
        if (age < RS_RATE_REF_AGE_NS)
            continue;
        int64_t o = svc->rate_host_ns[i] - svc->rate_dev[i] * tick;
        if (o < ref_min)
            ref_min = o;
        nref++;
        if (age >= RS_RATE_SPAN_NS)
            span = i;
    }
    if (span >= 0)
        svc->rate_x = (double)(t_dev - svc->rate_dev[span]) * (double)tick / (double)(t_host_ns - svc->rate_host_ns[span]);
    if (nref < RS_RATE_REF_MIN)
        return svc->rate_fault;
    int64_t ahead = ref_min - offset;
    if (!svc->rate_fault && ahead > RS_RATE_AHEAD_NS) {
        svc->rate_fault = 1;
        svc->rate_faults++;
        svc->rate_clear_since_ns = -1;
        rs_log_warn("device clock %.1f ms ahead of host time: it counts faster than it can (rate fault %lld); "
                    "its time is not believed, samples are stamped on arrival until its rate is back",
                    ahead / 1e6, (long long)svc->rate_faults);
    } else if (svc->rate_fault) {
        if (ahead > RS_RATE_AHEAD_NS / 2)
            svc->rate_clear_since_ns = -1;
        else if (svc->rate_clear_since_ns < 0)
            svc->rate_clear_since_ns = t_host_ns;
        else if (t_host_ns - svc->rate_clear_since_ns >= RS_RATE_CLEAR_NS) {
            svc->rate_fault = 0;
            rs_log_warn("device clock in step with host time again for %.0f s: re-learning its clock", RS_RATE_CLEAR_NS / 1e9);
            rs_clock_reset(svc->clock);
            svc->clock_gen++;
        }
    }
    if (ahead > 0)
        svc->rate_ahead_ns = ahead;
    return svc->rate_fault;
}

/* one pair into the clock: unwraps, checks the rate, updates the model; t_end_host_ns is the online estimate */
static int64_t stamp_feed(rs_service_t *svc, uint64_t raw_counter, int64_t t_host_ns, int64_t *t_dev_out,
                          int64_t *t_end_host_ns, int *rate_fault_out)
{
    int64_t t_dev;
    int64_t step = 0;
    if (svc->drv->counter_bits > 0 && svc->drv->counter_bits < 64) {
        int reset = rs_unwrap_update(&svc->unwrap, raw_counter, t_host_ns, &t_dev);
        if (reset) {
            rs_log_warn("device counter jumped (device reset?): re-learning its clock");
            rs_clock_reset(svc->clock);
            svc->clock_gen++;
            svc->have_last = 0;
            rate_restart(svc);
        }
    } else {
        t_dev = (int64_t)raw_counter;
    }
    if (svc->have_last)
        step = t_dev - svc->last_unwrapped;
    svc->last_unwrapped = t_dev;
    svc->have_last = 1;

    int rate_fault = svc->drv->fixed_rate && svc->drv->tick_ns > 0 && rate_check(svc, t_dev, t_host_ns);
    if (rate_fault)
        *t_end_host_ns = t_host_ns;   /* a device clock at an impossible rate: on arrival, the model left alone */
    else
        *t_end_host_ns = rs_clock_update(svc->clock, t_dev, t_host_ns);
    if (rs_clock_resets(svc->clock) && step < 0)
        step = 0;
    *t_dev_out = t_dev;
    *rate_fault_out = rate_fault;
    return step;
}

static void stamp_fill(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns, int64_t t_end_host_ns, int64_t wire_ns,
                       int rate_fault, rigsync_header_t *hdr)
{
    hdr->t_host_ns = t_host_ns;
    hdr->t_dev = t_dev;
    hdr->seq = rs_service_next_seq(svc);
    fill_time(svc, t_end_host_ns - wire_ns - svc->latency_ns, hdr);
    /* the stated uncertainty covers the whole path: the time base's, the envelope's and the delivery floor's */
    double env = rs_clock_sigma_ns(svc->clock), lat = (double)svc->latency_sigma_ns, tb = hdr->t_sigma_ns;
    hdr->t_sigma_ns = (float)sqrt(tb * tb + env * env + lat * lat);
    if (rate_fault && hdr->t_sigma_ns < RS_RATE_FAULT_SIGMA_NS)
        hdr->t_sigma_ns = RS_RATE_FAULT_SIGMA_NS;   /* on arrival: the host's delivery delay is in it */
}

int64_t rs_service_stamp(rs_service_t *svc, uint64_t raw_counter, int64_t t_host_ns,
                         int64_t wire_ns, rigsync_header_t *hdr)
{
    int64_t t_dev, t_end;
    int fault;
    int64_t step = stamp_feed(svc, raw_counter, t_host_ns, &t_dev, &t_end, &fault);
    stamp_fill(svc, t_dev, t_host_ns, t_end, wire_ns, fault, hdr);
    return step;
}

void rs_service_stamp_read(rs_service_t *svc, size_t n, const uint64_t *raw_counters, int64_t t_host_ns,
                           int64_t wire_ns, rigsync_header_t *hdrs, int64_t *steps)
{
    int64_t t_dev[RS_STAMP_READ_MAX], t_end[RS_STAMP_READ_MAX], gen[RS_STAMP_READ_MAX];
    int fault[RS_STAMP_READ_MAX];
    while (n > RS_STAMP_READ_MAX) {
        rs_service_stamp_read(svc, RS_STAMP_READ_MAX, raw_counters, t_host_ns, wire_ns, hdrs, steps);
        raw_counters += RS_STAMP_READ_MAX;
        hdrs += RS_STAMP_READ_MAX;
        steps += RS_STAMP_READ_MAX;
        n -= RS_STAMP_READ_MAX;
    }
    for (size_t i = 0; i < n; i++) {
        steps[i] = stamp_feed(svc, raw_counters[i], t_host_ns, &t_dev[i], &t_end[i], &fault[i]);
        gen[i] = svc->clock_gen + rs_clock_resets(svc->clock);
    }
    /* every frame of the read under the model that has seen them all (the later ones bound the earlier: frames
       that waited in a buffer arrive together, the last of them nearest its instant), unless it restarted since */
    int64_t gen_end = svc->clock_gen + rs_clock_resets(svc->clock);
    for (size_t i = 0; i < n; i++) {
        if (!fault[i] && gen[i] == gen_end) {
            int64_t m = rs_clock_map(svc->clock, t_dev[i]);
            if (m < t_end[i])
                t_end[i] = m;
        }
        stamp_fill(svc, t_dev[i], t_host_ns, t_end[i], wire_ns, fault[i], &hdrs[i]);
    }
}

void rs_service_stamp_host(rs_service_t *svc, int64_t t_dev, int64_t t_host_ns,
                           int64_t t_sample_host_ns, rigsync_header_t *hdr)
{
    hdr->t_host_ns = t_host_ns;
    hdr->t_dev = t_dev;
    hdr->seq = rs_service_next_seq(svc);
    fill_time(svc, t_sample_host_ns, hdr);
}

void rs_service_rx(rs_service_t *svc, const char *channel, int64_t seq)
{
    rs_rx_t *r = NULL;
    for (int i = 0; i < svc->nrx && !r; i++)
        if (strcmp(svc->rx[i].channel, channel) == 0)
            r = &svc->rx[i];
    if (!r) {
        if (svc->nrx == RS_RX_MAX)
            return;
        r = &svc->rx[svc->nrx++];
        snprintf(r->channel, sizeof(r->channel), "%s", channel);
        r->last_seq = seq - 1;
    }
    r->received++;
    if (seq > r->last_seq + 1) {
        if (r->dropped == 0)
            rs_log_warn("%lld %s messages lost before this one (seq %lld after %lld): counted in HEALTH "
                        "rx_dropped_%s",
                        (long long)(seq - r->last_seq - 1), channel, (long long)seq, (long long)r->last_seq, channel);
        r->dropped += seq - r->last_seq - 1;
    }
    r->last_seq = seq; /* one that goes back: the sender restarted, counting starts again from it */
}

static void on_pps(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    rs_service_t *svc = user;
    rigsync_pps_t msg;
    if (rs_pps_decode_guarded(rbuf->data, (int)rbuf->data_size, &msg) != 0) {
        if (svc->malformed++ == 0)
            rs_log_warn("malformed message on %s (%u bytes): not pps_t; counted in HEALTH malformed", channel,
                        (unsigned)rbuf->data_size);
        return;
    }
    rs_service_rx(svc, channel, msg.header.seq);
    rs_timebase_add_edge(svc->timebase, msg.edge_host_ns, msg.gps_s);
    rigsync_pps_t_decode_cleanup(&msg);
}

static void on_lcm(rs_service_t *svc, int fd, short revents, void *user)
{
    (void)fd;
    (void)revents;
    (void)user;
    lcm_handle_timeout(svc->lcm, 0);
}

static void on_health_tick(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)now_ns;
    (void)user;
    rs_service_publish_health(svc);
}

static void on_watchdog_tick(rs_service_t *svc, int64_t now_ns, void *user)
{
    (void)svc;
    (void)now_ns;
    (void)user;
    rs_app_notify("WATCHDOG=1");
}

/* ---- reopening with back-off: the core's input and the driver's own device alike ---- */

static void reopen_failed(rs_reopen_t *r, const char *err)
{
    if (!r->warned)
        rs_log_warn("%s; retrying with back-off (up to %.0f s)", err, RS_RETRY_MAX_NS / 1e9);
    r->warned = 1;
    r->retry_ns = rs_time_monotonic_ns() + r->backoff_ns;
    r->backoff_ns = r->backoff_ns * 2 > RS_RETRY_MAX_NS ? RS_RETRY_MAX_NS : r->backoff_ns * 2;
}

static void reopen_ok(rs_service_t *svc, rs_reopen_t *r, const char *what)
{
    if (r->ever_opened) {
        svc->counters.reconnects++;
        rs_log_info("%s is back (reconnect %lld)", what, (long long)svc->counters.reconnects);
    }
    r->open = 1;
    r->ever_opened = 1;
    r->warned = 0;
    r->backoff_ns = RS_RETRY_FIRST_NS;
}

/* returns RS_OPEN_FATAL at start-up when the input's path exists and is no serial port (a configuration error,
 * never fixed by waiting: the service exits 1 with the reason), else RS_OPEN_OK or RS_OPEN_RETRY */
static int input_try_open(rs_service_t *svc, int at_start)
{
    char err[512] = "";
    svc->input = rs_input_open(&svc->spec, err, sizeof(err));
    if (!svc->input) {
        if (at_start && svc->spec.kind == RS_INPUT_SERIAL && rs_serial_not_a_port(svc->spec.path)) {
            rs_log_error("%s", err);
            return RS_OPEN_FATAL;
        }
        reopen_failed(&svc->in, err);
        return RS_OPEN_RETRY;
    }
    int again = svc->in.ever_opened;
    reopen_ok(svc, &svc->in, rs_input_describe(&svc->spec));
    if (again && svc->drv->reopened)
        svc->drv->reopened(svc, svc->state);
    if (!again)
        rs_log_info("reading %s", rs_input_describe(&svc->spec));
    return RS_OPEN_OK;
}

static const char *device_name(const rs_service_t *svc)
{
    return svc->device[0] ? svc->device : svc->drv->name;
}

/* returns the driver's open result; RS_OPEN_FATAL only counts at start-up */
static int device_try_open(rs_service_t *svc, int at_start)
{
    char err[512] = "";
    int r = svc->drv->open(svc, svc->state, err, sizeof(err));
    if (r != RS_OPEN_OK) {
        if (svc->drv->close)
            svc->drv->close(svc, svc->state);
        if (r == RS_OPEN_FATAL && at_start) {
            rs_log_error("%s", err[0] ? err : "cannot open the device");
            return r;
        }
        reopen_failed(&svc->dev, err[0] ? err : "cannot open the device");
        return r;
    }
    reopen_ok(svc, &svc->dev, device_name(svc));
    return r;
}

void rs_service_device_lost(rs_service_t *svc, const char *why)
{
    if (svc->dev_lost || !svc->dev.open)
        return;
    svc->dev_lost = 1;
    snprintf(svc->dev_lost_why, sizeof(svc->dev_lost_why), "%s", why && *why ? why : "device lost");
}

/* after the loop round in which the driver said so: close now, reopen later */
static void device_close_lost(rs_service_t *svc)
{
    rs_log_warn("%s; waiting for it to come back", svc->dev_lost_why);
    if (svc->drv->close)
        svc->drv->close(svc, svc->state);
    svc->dev.open = 0;
    svc->dev_lost = 0;
    svc->dev.warned = 1;   /* the loss was the warning; quiet retries */
    svc->dev.backoff_ns = RS_RETRY_FIRST_NS;
    svc->dev.retry_ns = rs_time_monotonic_ns() + RS_RETRY_FIRST_NS;
}

static void teardown(rs_service_t *svc, const sigset_t *old_mask)
{
    if (svc->input)
        rs_input_close(svc->input);
    if (svc->lcm)
        lcm_destroy(svc->lcm);
    rs_clock_free(svc->clock);
    rs_timebase_free(svc->timebase);
    free(svc->state);
    rs_app_cpu_latency_release();
    sigprocmask(SIG_SETMASK, old_mask, NULL);
}

int rs_service_main(const rs_driver_t *driver, int argc, char **argv)
{
    rs_service_t svc_storage;
    rs_service_t *svc = &svc_storage;
    memset(svc, 0, sizeof(*svc));
    for (int i = 0; i < RS_MAX_FDS; i++)
        svc->fds[i].fd = -1;
    svc->drv = driver;
    snprintf(svc->name, sizeof(svc->name), "rigsync-%s", driver->name);
    rs_log_set_name(svc->name);
    svc->lcm_url = RS_DEFAULT_LCM;
    svc->channel = driver->default_channel;
    svc->spec.baud = driver->default_baud;
    svc->state = driver->state_size ? calloc(1, driver->state_size) : NULL;
    svc->cpu_latency_us = -1;
    svc->last_sync = RS_SYNC_FREE;
    svc->in.backoff_ns = svc->dev.backoff_ns = RS_RETRY_FIRST_NS;

    /* the stop signals stay blocked except inside the loop's wait (threads started from here on inherit it) */
    sigset_t stop_set, old_mask, wait_mask;
    rs_app_stop_signals(&stop_set);
    sigprocmask(SIG_BLOCK, &stop_set, &old_mask);
    wait_mask = old_mask;
    sigdelset(&wait_mask, SIGINT);
    sigdelset(&wait_mask, SIGTERM);
    sigdelset(&wait_mask, SIGHUP);
    rs_app_handle_signals();

    int rc = rs_service_parse_args(svc, argc, argv);
    if (rc) {
        teardown(svc, &old_mask);
        return rc == 1 ? 0 : 2;
    }
    if (svc->check_only) {
        rc = driver->check ? driver->check(svc, svc->state) : 0;
        lcm_t *probe = rc == 0 ? lcm_create(svc->lcm_url) : NULL;
        if (rc == 0 && !probe) {
            fprintf(stderr, "rigsync-%s: --lcm: cannot start LCM on '%s'\n", driver->name, svc->lcm_url);
            rc = -1;
        }
        if (probe)
            lcm_destroy(probe);
        if (rc == 0)
            printf("rigsync-%s: configuration ok\n", driver->name);
        teardown(svc, &old_mask);
        return rc == 0 ? 0 : 2;
    }
    if (svc->cpu_latency_us >= 0) {
        char qerr[256];
        if (rs_app_cpu_latency(NULL, svc->cpu_latency_us, qerr, sizeof(qerr)) == 0)
            rs_log_info("holding CPU wake-up latency at <= %d us (PM QoS)", (int)svc->cpu_latency_us);
        else
            rs_log_warn("%s; stamps carry the CPUs' idle wake-up time", qerr);
    }

    if (!svc->latency_sigma_given) {
        int64_t q = svc->latency_ns / 4;
        svc->latency_sigma_ns = !svc->latency_given ? RS_LATENCY_UNCAL_SIGMA_NS
                                                    : (q > RS_LATENCY_MIN_SIGMA_NS ? q : RS_LATENCY_MIN_SIGMA_NS);
    }
    if (driver->tick_ns > 0 && !svc->latency_given)
        rs_log_info("no --latency-us: the delivery floor is not taken off; t_sigma_ns states it as %.0f us "
                    "(`rigsync calibrate latency` measures it)",
                    svc->latency_sigma_ns / 1e3);
    rs_clock_config_t ccfg = rs_clock_config_default(driver->tick_ns);
    svc->clock = rs_clock_new(&ccfg);
    rs_unwrap_init(&svc->unwrap, driver->counter_bits > 0 ? driver->counter_bits : 63, driver->tick_ns);
    svc->timebase = rs_timebase_new();

    svc->lcm = lcm_create(svc->lcm_url);
    if (!svc->lcm) {
        rs_log_error("cannot start LCM on '%s' (is multicast routed? see systemd/README.md)", svc->lcm_url);
        teardown(svc, &old_mask);
        return 1;
    }
    if (!driver->timebase_source)
        lcm_subscription_set_queue_capacity(lcm_subscribe(svc->lcm, "PPS", on_pps, svc), RS_LCM_QUEUE);
    rs_service_add_fd(svc, lcm_get_fileno(svc->lcm), on_lcm, NULL);

    if (driver->init) {
        int irc = driver->init(svc, svc->state);
        if (irc != 0) {
            if (irc != 2)
                rs_log_error("driver start-up failed");
            teardown(svc, &old_mask);
            return irc == 2 ? 2 : 1;
        }
    }
    /* a device that can never work (a bad spec, the wrong kernel) is an error at start-up */
    if (driver->open && device_try_open(svc, 1) == RS_OPEN_FATAL) {
        if (driver->fini)
            driver->fini(svc, svc->state);
        teardown(svc, &old_mask);
        return 1;
    }
    if (driver->inputs && input_try_open(svc, 1) == RS_OPEN_FATAL) {
        if (driver->fini)
            driver->fini(svc, svc->state);
        teardown(svc, &old_mask);
        return 1;
    }

    rs_service_add_timer(svc, 1000000000LL, on_health_tick, NULL);
    int64_t watchdog_ns = rs_app_watchdog_ns();
    if (watchdog_ns > 0)
        rs_service_add_timer(svc, watchdog_ns / 2, on_watchdog_tick, NULL);
    rs_app_notify("READY=1");

    while (!rs_app_stopping()) {
        int64_t deadline = INT64_MAX;
        if (driver->inputs && !svc->input && svc->in.retry_ns < deadline)
            deadline = svc->in.retry_ns;
        if (driver->open && !svc->dev.open && svc->dev.retry_ns < deadline)
            deadline = svc->dev.retry_ns;
        if (rs_service_loop_once(svc, deadline, &wait_mask) < 0)
            break;
        if (svc->dev_lost)
            device_close_lost(svc);
        int64_t now = rs_time_monotonic_ns();
        if (driver->open && !svc->dev.open && now >= svc->dev.retry_ns)
            device_try_open(svc, 0);
        if (driver->inputs && !svc->input && now >= svc->in.retry_ns)
            input_try_open(svc, 0);
    }
    rs_app_notify("STOPPING=1");
    rs_log_info("stopping: %lld samples, %lld checksum errors, %lld dropped, %lld reconnects",
                (long long)svc->counters.samples, (long long)svc->counters.checksum_errors,
                (long long)svc->counters.dropped, (long long)svc->counters.reconnects);
    rs_service_publish_health(svc);
    if (driver->open && svc->dev.open && driver->close)
        driver->close(svc, svc->state);
    if (driver->fini)
        driver->fini(svc, svc->state);
    teardown(svc, &old_mask);
    return 0;
}
