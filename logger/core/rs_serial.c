/* rs_serial: libserialport wrapper; the only place that talks to serial devices. */
#include "rs_serial.h"
#include "rs_time.h"

#include <errno.h>
#include <fcntl.h>
#include <libserialport.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

struct rs_serial {
    struct sp_port *port;
    int fd;
    char device[PATH_MAX];
};

static void sp_err(char *err, size_t errlen, const char *what, const char *path)
{
    char *msg = sp_last_error_message();
    snprintf(err, errlen, "%s %s: %s", what, path, msg ? msg : "unknown error");
    if (msg)
        sp_free_error_message(msg);
}

/* What is wrong with a path that should be a serial port, or NULL when it is a terminal device (then the
 * failure is libserialport's to describe). Asked only after a failure: opening a port has side effects. */
static const char *not_a_port(const char *path)
{
    struct stat st;
    if (stat(path, &st) != 0)
        return strerror(errno);
    if (S_ISDIR(st.st_mode))
        return "a directory, not a serial port";
    if (S_ISREG(st.st_mode))
        return "a regular file, not a serial port";
    if (!S_ISCHR(st.st_mode))
        return "not a character device, so not a serial port";
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0)
        return NULL;
    const int tty = isatty(fd);
    close(fd);
    return tty ? NULL : "a character device that is not a terminal, so not a serial port";
}

int rs_serial_not_a_port(const char *path)
{
    struct stat st;
    char real[PATH_MAX];
    if (!realpath(path, real) || stat(real, &st) != 0)
        return 0; /* missing: a device that may yet be plugged in */
    return not_a_port(real) != NULL;
}

rs_serial_t *rs_serial_open(const char *path, int baud, char *err, size_t errlen)
{
    char real[PATH_MAX];
    if (!realpath(path, real)) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return NULL;
    }
    const char *why = NULL;
    struct sp_port *port = NULL;
    if (sp_get_port_by_name(real, &port) != SP_OK) {
        if ((why = not_a_port(real)) != NULL)
            snprintf(err, errlen, "%s: %s", path, why);
        else
            sp_err(err, errlen, "cannot find serial port", real);
        return NULL;
    }
    if (sp_open(port, SP_MODE_READ_WRITE) != SP_OK) {
        if ((why = not_a_port(real)) != NULL)
            snprintf(err, errlen, "%s: %s", path, why);
        else
            sp_err(err, errlen, "cannot open", real);
        sp_free_port(port);
        return NULL;
    }
    struct sp_port_config *cfg = NULL;
    int ok = sp_new_config(&cfg) == SP_OK &&
             sp_set_config_baudrate(cfg, baud) == SP_OK &&
             sp_set_config_bits(cfg, 8) == SP_OK &&
             sp_set_config_parity(cfg, SP_PARITY_NONE) == SP_OK &&
             sp_set_config_stopbits(cfg, 1) == SP_OK &&
             sp_set_config_flowcontrol(cfg, SP_FLOWCONTROL_NONE) == SP_OK &&
             sp_set_config(port, cfg) == SP_OK;
    if (cfg)
        sp_free_config(cfg);
    if (!ok) {
        if ((why = not_a_port(real)) != NULL)
            snprintf(err, errlen, "%s: %s", path, why);
        else
            sp_err(err, errlen, "cannot configure", real);
        sp_close(port);
        sp_free_port(port);
        return NULL;
    }
    rs_serial_t *s = calloc(1, sizeof(*s));
    if (!s) {
        sp_close(port);
        sp_free_port(port);
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    s->port = port;
    if (sp_get_port_handle(port, &s->fd) != SP_OK)
        s->fd = -1;
    snprintf(s->device, sizeof(s->device), "%s", real);
    return s;
}

void rs_serial_close(rs_serial_t *s)
{
    if (!s)
        return;
    sp_close(s->port);
    sp_free_port(s->port);
    free(s);
}

int rs_serial_fd(const rs_serial_t *s)
{
    return s->fd;
}

const char *rs_serial_device(const rs_serial_t *s)
{
    return s->device;
}

ssize_t rs_serial_read(rs_serial_t *s, uint8_t *buf, size_t len, int64_t *t_host_ns)
{
    /* poll() said readable: a read of 0 bytes then means hang-up, so read the fd directly */
    ssize_t n = read(s->fd, buf, len);
    *t_host_ns = rs_time_monotonic_ns();
    if (n > 0)
        return n;
    if (n < 0 && (errno == EAGAIN || errno == EINTR))
        return 0;
    return -1;
}

int64_t rs_serial_wire_ns(size_t nbytes, int baud)
{
    if (baud <= 0)
        return 0;
    return (int64_t)((nbytes * 10ULL * 1000000000ULL) / (uint64_t)baud);
}
