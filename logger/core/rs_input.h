/* rs_input: one byte source for a service: a serial port, a UDP port or a TCP stream. */
#ifndef RS_INPUT_H
#define RS_INPUT_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct rs_input_spec {
    int kind;            /* RS_INPUT_SERIAL, RS_INPUT_UDP, RS_INPUT_TCP */
    const char *path;    /* serial path, [ADDR:]PORT or HOST:PORT */
    int baud;
} rs_input_spec_t;

typedef struct rs_input rs_input_t;

rs_input_t *rs_input_open(const rs_input_spec_t *spec, char *err, size_t errlen);
void rs_input_close(rs_input_t *in);
int rs_input_fd(const rs_input_t *in);
/* bytes read (0: nothing yet), -1 when the source has gone; *t_host_ns = CLOCK_MONOTONIC after the read */
ssize_t rs_input_read(rs_input_t *in, uint8_t *buf, size_t len, int64_t *t_host_ns);
/* "[HOST:]PORT" -> host ("" when absent) and port (1..65535): 0, or -1 when it is not that */
int rs_input_split_host_port(const char *s, char *host, size_t hostlen, char *port, size_t portlen);
/* "serial /dev/ttyUSB0 at 460800", "udp 0.0.0.0:8110", ... */
const char *rs_input_describe(const rs_input_spec_t *spec);

#ifdef __cplusplus
}
#endif
#endif
