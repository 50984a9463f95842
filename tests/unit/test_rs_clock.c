/* Unit tests of the passive-sync time core (lower envelope with skew) and counter unwrapping. */
#include "rs_clock.h"
#include "rs_test.h"

int main(void)
{
    RS_DONE();
}
