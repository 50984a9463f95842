/* libFuzzer target: the command-line specs the services parse: gpiod:CHIP:LINE[:falling], [HOST:]PORT (--tcp,
 * --udp), --origin LAT,LON,ALT, and the kernel release the gpiod source checks. Each must take any string. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "pps_edge.h"
#include "rovins_nav.h"
#include "rs_input.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *s = malloc(size + 1);
    if (!s)
        return 0;
    memcpy(s, data, size);
    s[size] = 0; /* a string ends at its first NUL, as argv does */
    char chip[64], err[256], host[256], port[16];
    unsigned line = 0;
    int falling = -1;
    if (pps_gpiod_parse_spec(s, chip, sizeof(chip), &line, &falling, err, sizeof(err))) {
        if (strlen(chip) >= sizeof(chip) || (falling != 0 && falling != 1))
            __builtin_trap();
    } else if (!memchr(err, 0, sizeof(err))) {
        __builtin_trap();
    }
    if (rs_input_split_host_port(s, host, sizeof(host), port, sizeof(port)) == 0) {
        long p = strtol(port, NULL, 10);
        if (p <= 0 || p > 65535 || strlen(host) >= sizeof(host))
            __builtin_trap();
    }
    double v[3];
    int rc = rovins_parse_origin(s, v);
    if (rc == 0 && (!isfinite(v[0]) || !isfinite(v[1]) || !isfinite(v[2]) || fabs(v[0]) > 90.0))
        __builtin_trap();
    (void)pps_gpiod_kernel_stamps_monotonic(s);
    free(s);
    return 0;
}
