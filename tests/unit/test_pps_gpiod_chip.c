/* Test of the gpiod edge source on a real GPIO chip (gpio-sim or hardware); skips (77) when there is none. */
#include "pps_edge.h"

#include <glob.h>
#include <stdio.h>
#include <string.h>

int main(void)
{
    glob_t g;
    if (glob("/dev/gpiochip*", 0, NULL, &g) != 0 || g.gl_pathc == 0) {
        printf("skip: no /dev/gpiochip* here (this kernel has no GPIO support; use a KVM guest with gpio-sim)\n");
        return 77;
    }
    char spec[300], err[512];
    snprintf(spec, sizeof(spec), "%s:0", g.gl_pathv[0]);
    globfree(&g);
    pps_edge_t *e = pps_edge_gpiod_open(spec, err, sizeof(err));
    if (!e) {
        printf("FAIL: %s\n", err);
        return 1;
    }
    printf("ok   opened %s (fd %d)\n1 passed, 0 failed\n", pps_edge_describe(e), pps_edge_fd(e));
    pps_edge_close(e);
    return 0;
}
