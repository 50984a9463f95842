/* pps_chrony: feeds chrony's SOCK refclock, so that the appliance's system clock follows the same pulse. */
#ifndef PPS_CHRONY_H
#define PPS_CHRONY_H

#include <stddef.h>
#include <stdint.h>
#include <sys/time.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PPS_CHRONY_MAGIC 0x534f434b

/* the datagram chrony's SOCK refclock reads (chrony.conf: refclock SOCK /run/chrony.rigsync.sock) */
typedef struct pps_chrony_sample {
    struct timeval tv;   /* system time (CLOCK_REALTIME) of the measurement */
    double offset;       /* true time minus system time at tv, s */
    int pulse;           /* 0: the offset is whole (we know the second), not just its fraction */
    int leap;            /* 0 normal, 1 insert, 2 delete */
    int _pad;
    int magic;           /* PPS_CHRONY_MAGIC */
} pps_chrony_sample_t;

/* the sample of one labelled edge: its CLOCK_REALTIME stamp and the true UTC of that edge, ns */
pps_chrony_sample_t pps_chrony_sample(int64_t edge_realtime_ns, int64_t edge_utc_ns);

typedef struct pps_chrony {
    int fd;
    char path[108];
    uint64_t sent, failed;
} pps_chrony_t;

/* 0 on success; err says what failed */
int  pps_chrony_open(pps_chrony_t *c, const char *path, char *err, size_t errlen);
/* 1 sent, 0 when chrony is not listening (counted, not an error) */
int  pps_chrony_send(pps_chrony_t *c, const pps_chrony_sample_t *s);
void pps_chrony_close(pps_chrony_t *c);

#ifdef __cplusplus
}
#endif
#endif
