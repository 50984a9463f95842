/* camera_latch: latches the camera's timestamp counter a few times a second and feeds the passive sync with it. */
#include "camera_service.h"

#include "rs_log.h"
#include "rs_time.h"

#include <math.h>

void cam_latch_find(cam_t *c)
{
    /* can the camera latch its timestamp counter for us? (feature names differ between models) */
    static const char *names[][2] = {{"GevTimestampControlLatch", "GevTimestampValue"},
                                     {"TimestampLatch", "TimestampLatchValue"}};
    cam_latch_t *l = &c->latch;
    l->cmd = l->value = NULL;
    for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++)
        if (arv_camera_is_feature_available(c->dev.camera, names[i][0], NULL) &&
            arv_camera_is_feature_available(c->dev.camera, names[i][1], NULL)) {
            l->cmd = names[i][0];
            l->value = names[i][1];
            break;
        }
    l->next_ns = 0;
    l->min_rtt_ns = 0;
    l->since_open = 0;
    l->pair_rtt_ns = 0;
}

/*
 * Latches the camera's counter and feeds (ticks in ns, host time of the latch) to the passive sync. The camera
 * latches somewhere between sending the command and its acknowledgement: the middle of the two is the host
 * time, and of two tries the one with the shorter round trip is kept (a slow acknowledgement only blurs).
 */
void cam_latch_take(cam_t *c)
{
    cam_latch_t *l = &c->latch;
    int64_t best_rtt = INT64_MAX, best_host = 0, best_dev = 0;
    for (int attempt = 0; attempt < 2; attempt++) {
        GError *err = NULL;
        int64_t t0 = rs_time_monotonic_ns();
        arv_camera_execute_command(c->dev.camera, l->cmd, &err);
        int64_t t1 = rs_time_monotonic_ns();
        gint64 ticks = err ? 0 : arv_camera_get_integer(c->dev.camera, l->value, &err);
        if (err) {
            if (l->errors++ == 0)
                rs_log_warn("camera %s: %s/%s: %s", c->dev.device_id, l->cmd, l->value, err->message);
            g_clear_error(&err);
            return;
        }
        if (t1 - t0 < best_rtt) {
            best_rtt = t1 - t0;
            best_host = t0 + (t1 - t0) / 2;
            best_dev = (int64_t)llround((double)ticks * (1e9 / c->dev.tick_hz));
        }
    }
    /* a round trip far above the best seen says the host was busy: the pair would only blur the fit */
    if (l->min_rtt_ns == 0 || best_rtt < l->min_rtt_ns)
        l->min_rtt_ns = best_rtt;
    if (best_rtt > 4 * l->min_rtt_ns + 200000) {
        l->rejected++;
        return;
    }
    rs_clock_update(c->clock, best_dev, best_host);
    l->latches++;
    if (l->pair_rtt_ns == 0 || best_rtt < l->pair_rtt_ns) {
        l->pair_dev_ns = best_dev;
        l->pair_host_ns = best_host;
        l->pair_rtt_ns = best_rtt > 0 ? best_rtt : 1;
    }
    l->since_open = 1;
}
