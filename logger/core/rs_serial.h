/* rs_serial: serial ports through libserialport, with host read times and reopening after a vanish. */
#ifndef RS_SERIAL_H
#define RS_SERIAL_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct rs_serial rs_serial_t;

/* Opens PATH (a udev symlink is resolved first: libserialport wants the /dev node) at baud, 8N1, no flow control. */
rs_serial_t *rs_serial_open(const char *path, int baud, char *err, size_t errlen);
/* 1 when path exists and is not a serial port (a directory, a regular file, a character device that is not a
 * terminal): a configuration error, not an unplugged device; 0 when it is missing or is a terminal */
int rs_serial_not_a_port(const char *path);
void rs_serial_close(rs_serial_t *s);
int  rs_serial_fd(const rs_serial_t *s);       /* for poll() */
const char *rs_serial_device(const rs_serial_t *s); /* the resolved /dev node */

/*
 * Reads what is waiting without blocking. Returns bytes read (0: nothing),
 * or -1 when the device has gone (unplugged, pty closed); *t_host_ns gets
 * CLOCK_MONOTONIC right after the read returned.
 */
ssize_t rs_serial_read(rs_serial_t *s, uint8_t *buf, size_t len, int64_t *t_host_ns);

/* nominal time on the wire of nbytes at baud with 8N1 framing (10 bits a byte), ns */
int64_t rs_serial_wire_ns(size_t nbytes, int baud);

#ifdef __cplusplus
}
#endif
#endif
