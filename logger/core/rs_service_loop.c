/* rs_service_loop: the core's one poll loop: the fds and timers drivers register, and the core's own input. */
#define _GNU_SOURCE   /* ppoll */
#include "rs_log.h"
#include "rs_service_priv.h"
#include "rs_time.h"

#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <string.h>
#include <time.h>

int rs_service_add_fd(rs_service_t *svc, int fd, rs_fd_cb cb, void *user)
{
    if (fd < 0 || !cb)
        return -1;
    int free_slot = -1;
    for (int i = 0; i < RS_MAX_FDS; i++) {
        if (svc->fds[i].fd == fd)
            return -1;
        if (svc->fds[i].fd < 0 && free_slot < 0)
            free_slot = i;
    }
    if (free_slot < 0) {
        rs_log_error("fd table full (%d): fd %d not watched", RS_MAX_FDS, fd);
        return -1;
    }
    svc->fds[free_slot] = (rs_fd_entry_t){.fd = fd, .cb = cb, .user = user};
    return 0;
}

void rs_service_remove_fd(rs_service_t *svc, int fd)
{
    for (int i = 0; i < RS_MAX_FDS; i++)
        if (svc->fds[i].fd == fd && fd >= 0)
            svc->fds[i] = (rs_fd_entry_t){.fd = -1};
}

int rs_service_add_timer(rs_service_t *svc, int64_t period_ns, rs_timer_cb cb, void *user)
{
    if (period_ns <= 0 || !cb)
        return -1;
    for (int i = 0; i < RS_MAX_TIMERS; i++) {
        if (!svc->timers[i].cb) {
            svc->timers[i] = (rs_timer_entry_t){.cb = cb, .user = user, .period_ns = period_ns,
                                                .next_ns = rs_time_monotonic_ns() + period_ns};
            return i;
        }
    }
    rs_log_error("timer table full (%d)", RS_MAX_TIMERS);
    return -1;
}

void rs_service_remove_timer(rs_service_t *svc, int id)
{
    if (id >= 0 && id < RS_MAX_TIMERS)
        svc->timers[id] = (rs_timer_entry_t){.cb = NULL};
}

int64_t rs_service_next_timer_ns(const rs_service_t *svc)
{
    int64_t next = INT64_MAX;
    for (int i = 0; i < RS_MAX_TIMERS; i++)
        if (svc->timers[i].cb && svc->timers[i].next_ns < next)
            next = svc->timers[i].next_ns;
    return next;
}

static void read_input(rs_service_t *svc)
{
    uint8_t buf[65536];
    int64_t t_host_ns;
    ssize_t n = rs_input_read(svc->input, buf, sizeof(buf), &t_host_ns);
    if (n > 0) {
        svc->counters.bytes += n;
        if (svc->drv->input)
            svc->drv->input(svc, svc->state, buf, (size_t)n, t_host_ns);
    } else if (n < 0) {
        rs_log_warn("%s vanished; waiting for it to come back", rs_input_describe(&svc->spec));
        rs_input_close(svc->input);
        svc->input = NULL;
        svc->in.open = 0;
        svc->in.retry_ns = rs_time_monotonic_ns() + RS_RETRY_FIRST_NS;
        svc->in.backoff_ns = RS_RETRY_FIRST_NS;
    }
}

static void run_timers(rs_service_t *svc)
{
    int64_t now = rs_time_monotonic_ns();
    for (int i = 0; i < RS_MAX_TIMERS; i++) {
        rs_timer_entry_t *t = &svc->timers[i];
        if (!t->cb || now < t->next_ns)
            continue;
        t->next_ns += t->period_ns;
        if (t->next_ns <= now)
            t->next_ns = now + t->period_ns;   /* after a stall: on from now, no burst */
        t->cb(svc, now, t->user);
    }
}

/*
 * One round: waits for an fd, the earliest timer or deadline_ns, whichever comes first, with the stop
 * signals unblocked only inside the wait (sigmask), so that a signal can never slip in between the
 * caller's stop check and the wait. Driver fds are served in registration slots, the core's input after
 * them (rigsync-pps: an edge before the NMEA sentence that labels it), the timers last.
 */
int rs_service_loop_once(rs_service_t *svc, int64_t deadline_ns, const void *sigmask)
{
    struct pollfd pfd[RS_MAX_FDS + 1];
    int slot[RS_MAX_FDS + 1];
    int n = 0;
    for (int i = 0; i < RS_MAX_FDS; i++) {
        if (svc->fds[i].fd < 0)
            continue;
        slot[n] = i;
        pfd[n++] = (struct pollfd){.fd = svc->fds[i].fd, .events = POLLIN};
    }
    int in_idx = -1;
    if (svc->input) {
        in_idx = n;
        pfd[n++] = (struct pollfd){.fd = rs_input_fd(svc->input), .events = POLLIN};
    }
    int64_t next = rs_service_next_timer_ns(svc);
    if (deadline_ns < next)
        next = deadline_ns;
    int64_t wait_ns = next - rs_time_monotonic_ns();
    if (wait_ns < 0)
        wait_ns = 0;
    if (wait_ns > 1000000000LL)
        wait_ns = 1000000000LL;
    struct timespec ts = {.tv_sec = (time_t)(wait_ns / 1000000000LL), .tv_nsec = (long)(wait_ns % 1000000000LL)};
    int pr = ppoll(pfd, (nfds_t)n, &ts, sigmask);
    if (pr < 0) {
        if (errno == EINTR)
            return 0;
        rs_log_error("poll: %s", strerror(errno));
        return -1;
    }
    for (int k = 0; pr > 0 && k < n; k++) {
        if (k == in_idx || !pfd[k].revents)
            continue;
        rs_fd_entry_t e = svc->fds[slot[k]];
        if (e.fd != pfd[k].fd)
            continue;   /* removed by an earlier callback of this round */
        if (pfd[k].revents & POLLNVAL) {
            rs_log_error("fd %d was closed but not removed (rs_service_remove_fd): no longer watched", e.fd);
            svc->fds[slot[k]] = (rs_fd_entry_t){.fd = -1};
            continue;
        }
        e.cb(svc, e.fd, pfd[k].revents, e.user);
    }
    if (in_idx >= 0 && svc->input && (pfd[in_idx].revents & (POLLIN | POLLHUP | POLLERR)))
        read_input(svc);
    run_timers(svc);
    return 0;
}
