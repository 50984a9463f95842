/* Test of the PPS API edge source on a real /dev/pps0 (pps-gpio, pps-ldisc); skips (77) when there is none. */
#include "pps_edge.h"

#include <stdio.h>
#include <unistd.h>

int main(void)
{
    if (access("/dev/pps0", F_OK) != 0) {
        printf("skip: no /dev/pps0 on this machine (no PPS driver loaded)\n");
        return 77;
    }
    char err[512];
    pps_edge_t *e = pps_edge_open("pps:/dev/pps0", err, sizeof(err));
    if (!e) {
        printf("FAIL: %s\n", err);
        return 1;
    }
    printf("ok   opened %s\n1 passed, 0 failed\n", pps_edge_describe(e));
    pps_edge_close(e);
    return 0;
}
