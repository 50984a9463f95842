/* rs_main: the main() of every sensor service; RS_DRIVER names the driver table it runs. */
#include "rs_service.h"

extern const rs_driver_t RS_DRIVER;

int main(int argc, char **argv)
{
    return rs_service_main(&RS_DRIVER, argc, argv);
}
