/* rs_pty_shim: test-only LD_PRELOAD that lets libserialport open /dev/pts/N (sysfs link and modem-line ioctls). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <termios.h>
#include <unistd.h>

#define PTS_SYS "/sys/class/tty/pts"

static int is_pts_sys(const char *path)
{
    return path && strncmp(path, PTS_SYS, strlen(PTS_SYS)) == 0;
}

/* libserialport 0.1.1 was built against the old stat ABI */
int __lxstat(int ver, const char *path, struct stat *buf)
{
    static int (*real)(int, const char *, struct stat *);
    if (is_pts_sys(path)) {
        memset(buf, 0, sizeof(*buf));
        buf->st_mode = S_IFLNK | 0777;
        return 0;
    }
    if (!real)
        real = (int (*)(int, const char *, struct stat *))dlsym(RTLD_NEXT, "__lxstat");
    return real(ver, path, buf);
}

int lstat(const char *path, struct stat *buf)
{
    static int (*real)(const char *, struct stat *);
    if (is_pts_sys(path)) {
        memset(buf, 0, sizeof(*buf));
        buf->st_mode = S_IFLNK | 0777;
        return 0;
    }
    if (!real)
        real = (int (*)(const char *, struct stat *))dlsym(RTLD_NEXT, "lstat");
    return real(path, buf);
}

ssize_t readlink(const char *path, char *buf, size_t len)
{
    static ssize_t (*real)(const char *, char *, size_t);
    if (is_pts_sys(path)) {
        const char *target = "../../devices/virtual/tty/pts";
        size_t n = strlen(target);
        if (n > len)
            n = len;
        memcpy(buf, target, n);
        return (ssize_t)n;
    }
    if (!real)
        real = (ssize_t (*)(const char *, char *, size_t))dlsym(RTLD_NEXT, "readlink");
    return real(path, buf, len);
}

static int fd_is_pts(int fd)
{
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISCHR(st.st_mode))
        return 0;
    unsigned maj = major(st.st_rdev);
    return maj >= 136 && maj <= 143;   /* Unix98 pty slaves */
}

int ioctl(int fd, unsigned long req, ...)
{
    static int (*real)(int, unsigned long, ...);
    va_list ap;
    va_start(ap, req);
    void *arg = va_arg(ap, void *);
    va_end(ap);
    if (!real)
        real = (int (*)(int, unsigned long, ...))dlsym(RTLD_NEXT, "ioctl");
    if ((req == TIOCMGET || req == TIOCMSET || req == TIOCMBIS || req == TIOCMBIC) && fd_is_pts(fd)) {
        int r = real(fd, req, arg);
        if (r == 0)
            return 0;
        if (req == TIOCMGET && arg)
            *(int *)arg = TIOCM_DTR | TIOCM_RTS | TIOCM_CTS | TIOCM_DSR | TIOCM_CD;
        errno = 0;
        return 0;
    }
    return real(fd, req, arg);
}
